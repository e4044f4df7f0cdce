"""Sound bounds on a network's outputs over boxes of inputs or of grid cells.

The relaxations (:class:`Relaxation`: IBP and CROWN) live in :mod:`.propagate`, the activations'
lines in :mod:`.activations`, the float error model in :mod:`.rounding`, and the first-layer
folding over boxes of cells in :mod:`.cells`. Every bound is computed in float64, rounded
outward, and contains the outputs as the policy executes them in float32. The boxes are of inputs
*as the network receives them*: a caller holding float64 states must widen a box to the float32
numbers around it (:meth:`Box.float32_hull`) before bounding a float32 network over it.

>>> import numpy as np, torch
>>> from torch import nn
>>> net = nn.Sequential(nn.Linear(1, 1), nn.ReLU())
>>> with torch.no_grad():
...     _ = net[0].weight.fill_(2.0), net[0].bias.fill_(-1.0)
>>> lo, hi = output_bounds(net, Box(np.array([[0.0]]), np.array([[1.0]])), Relaxation.IBP)
>>> float(lo[0, 0]), round(float(hi[0, 0]), 6)
(0.0, 1.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from sarob_audit.bounds.cells import CellBox, PolicyBounds, cell_box, policy_box_bounds
from sarob_audit.bounds.network import LAYERS, Affine, check_supported, network_ops
from sarob_audit.bounds.propagate import Relaxation, output_interval, spec_lower_bounds
from sarob_audit.bounds.specs import (
    margin_spec,
    proves_argmax,
    proves_same_action,
    squash_bounds,
)
from sarob_audit.core.policy import ActionSpec
from sarob_audit.errors import StateError

__all__ = [
    "LAYERS",
    "Box",
    "NetworkBounds",
    "CellBox",
    "PolicyBounds",
    "Relaxation",
    "action_bounds",
    "cell_box",
    "check_supported",
    "margin_bounds",
    "margin_lower_bound",
    "output_bounds",
    "policy_box_bounds",
    "proves_argmax",
    "proves_same_action",
]


@dataclass(frozen=True)
class Box:
    """A batch of axis-aligned input boxes ``[lower, upper]``."""

    lower: np.ndarray
    """``(B, n)`` float64 lower corners."""
    upper: np.ndarray
    """``(B, n)`` float64 upper corners."""

    def __post_init__(self) -> None:
        lo = np.atleast_2d(np.asarray(self.lower, dtype=np.float64))
        hi = np.atleast_2d(np.asarray(self.upper, dtype=np.float64))
        if lo.shape != hi.shape or lo.ndim != 2:
            raise StateError(f"a box needs (B, n) corners of one shape, got {lo.shape}, {hi.shape}")
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise StateError("box corners must be finite")
        if (lo > hi).any():
            raise StateError("box corners must satisfy lower <= upper")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def float32_hull(self) -> Box:
        """The smallest box of float32 corners containing this one.

        A float32 network sees ``float32(x)``, which may lie one float32 step outside a box of
        float64 numbers; every such rounding lands inside the hull.
        """
        lo32, hi32 = self.lower.astype(np.float32), self.upper.astype(np.float32)
        lo32 = np.where(lo32 > self.lower, np.nextafter(lo32, np.float32(-np.inf)), lo32)
        hi32 = np.where(hi32 < self.upper, np.nextafter(hi32, np.float32(np.inf)), hi32)
        return Box(lo32.astype(np.float64), hi32.astype(np.float64))

    def tensors(self) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.as_tensor(self.lower), torch.as_tensor(self.upper)


class NetworkBounds:
    """A network lowered once (weights in float64) to bound many batches of input boxes.

    Raises :class:`~sarob_audit.errors.BoundsError` for a network the bounds do not support.
    """

    def __init__(self, net: nn.Module) -> None:
        self.ops = network_ops(net)
        self.n_outputs = [op for op in self.ops if isinstance(op, Affine)][-1].weight.shape[0]

    def output_bounds(self, box: Box, relaxation: Relaxation = Relaxation.CROWN):
        """Sound ``(lo, hi)`` ``(B, m)`` of the outputs for every input in each box."""
        lo, hi = output_interval(self.ops, *box.tensors(), relaxation)
        return lo.numpy(), hi.numpy()

    def margin_bounds(self, box: Box, actions, relaxation: Relaxation = Relaxation.CROWN):
        """Lower bounds ``(B, m)`` of ``out_a - out_j`` over each box (``+inf`` at ``j = a``)."""
        acts = torch.as_tensor(np.asarray(actions, dtype=np.int64)).reshape(-1)
        spec = margin_spec(acts, self.n_outputs)
        lows = spec_lower_bounds(self.ops, *box.tensors(), spec, relaxation).numpy()
        lows[np.arange(len(lows)), acts.numpy()] = np.inf
        return lows

    def action_bounds(self, box: Box, spec: ActionSpec, relaxation=Relaxation.CROWN):
        """Sound ``(lo, hi)`` ``(B, m)`` of the executed continuous actions over each box."""
        lo, hi = output_interval(self.ops, *box.tensors(), relaxation)
        alo, ahi = squash_bounds(spec, lo, hi)
        return alo.numpy(), ahi.numpy()


def output_bounds(
    net: nn.Module, box: Box, relaxation: Relaxation = Relaxation.CROWN
) -> tuple[np.ndarray, np.ndarray]:
    """Sound ``(lo, hi)`` ``(B, m)`` of ``net(x)`` for every ``x`` in each box."""
    return NetworkBounds(net).output_bounds(box, relaxation)


def margin_bounds(
    net: nn.Module, box: Box, actions, relaxation: Relaxation = Relaxation.CROWN
) -> np.ndarray:
    """Lower bounds ``(B, m)`` of ``out_a - out_j`` over each box (``+inf`` in column ``a``)."""
    return NetworkBounds(net).margin_bounds(box, actions, relaxation)


def margin_lower_bound(
    net: nn.Module, box: Box, actions, relaxation: Relaxation = Relaxation.CROWN
) -> np.ndarray:
    """``(B,)`` sound lower bound of ``min_{j != a} (out_a - out_j)`` over each box.

    Positive proves ``argmax == a`` on the whole box; zero proves it only if every ``j`` with a
    zero bound is above ``a`` (ties go to the lowest index): use :func:`proves_argmax` on
    :func:`margin_bounds` for the exact rule.
    """
    return margin_bounds(net, box, actions, relaxation).min(axis=1)


def action_bounds(
    net: nn.Module, box: Box, spec: ActionSpec, relaxation: Relaxation = Relaxation.CROWN
) -> tuple[np.ndarray, np.ndarray]:
    """Sound ``(lo, hi)`` ``(B, m)`` of the executed continuous actions over each box."""
    return NetworkBounds(net).action_bounds(box, spec, relaxation)
