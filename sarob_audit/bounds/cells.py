"""Bounds over boxes of grid cells for a policy with an abstraction layer.

A box of cells is ``k_i in [j_lo_i, j_hi_i]`` per dimension. The network sees the layer's
``2n`` features of a cell ``k``: the lowers ``f_i = float32(e_{i,k_i})`` and the uppers
``float32(e_{i,k_i+1}) = f_i + d_{i,k_i}``, where ``e`` are the grid's float64 edges and
``d_{i,k} = float32(e_{i,k+1}) - float32(e_{i,k})`` is ``g_i`` up to float32 rounding. So the first
layer ``z = W_lo f + W_hi (f + d) + b`` depends on ``n`` free values, not ``2n``:

    z = (W_lo + W_hi) x + W_hi d + b,    x in [f(j_lo), f(j_hi)],  d in [d_min, d_max]

The lowers of the box's cells are a finite set of grid points inside the ``x`` box, so bounding
over the continuous box is a sound relaxation; ``d_min``, ``d_max`` are the extreme gaps of
each dimension (a box only ``float32`` rounding wide). Treating the ``2n`` features as
independent would let lower and upper move apart and is far looser.

>>> from sarob_audit.core.grid import Grid
>>> from sarob_audit.core.policy import AbstractPolicy
>>> pol = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.25), hidden=(8,), n_actions=2, seed=0)
>>> lo, hi = policy_box_bounds(pol, [[0, 0]], [[3, 3]])
>>> bool((lo <= hi).all())
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sarob_audit.bounds.network import Affine, Op, network_ops
from sarob_audit.bounds.propagate import (
    Relaxation,
    output_interval,
    spec_bounds_and_slopes,
    spec_lower_bounds,
)
from sarob_audit.bounds.specs import margin_spec, proves_argmax, proves_same_action, squash_bounds
from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.errors import StateError


@dataclass(frozen=True)
class CellBox:
    """Boxes of cells as the folded first layer sees them: ``y = (x, d)``, ``(B, 2n)`` each."""

    lower: np.ndarray
    """``(B, 2n)``: the lowest lower feature of each dimension, then ``d_min``."""
    upper: np.ndarray
    """``(B, 2n)``: the highest lower feature of each dimension, then ``d_max``."""


def _check_indices(grid: Grid, lo_idx, hi_idx) -> tuple[np.ndarray, np.ndarray]:
    lo = np.atleast_2d(np.asarray(lo_idx, dtype=np.int64))
    hi = np.atleast_2d(np.asarray(hi_idx, dtype=np.int64))
    shape = np.asarray(grid.shape)
    if lo.shape != hi.shape or lo.ndim != 2 or lo.shape[1] != grid.n:
        raise StateError(
            f"cell boxes need (B, {grid.n}) lower and upper indices, got {lo.shape} and {hi.shape}"
        )
    if (lo < 0).any() or (hi >= shape).any() or (lo > hi).any():
        raise StateError(f"cell boxes must satisfy 0 <= lo <= hi < {tuple(grid.shape)}")
    return lo, hi


def _features(grid: Grid) -> list[np.ndarray]:
    """Per dimension the executed features ``float32(e_j)`` as float64, ``j = 0 .. K``."""
    return [e.astype(np.float32).astype(np.float64) for e in grid.edges]


def cell_box(grid: Grid, lo_idx, hi_idx) -> CellBox:
    """The folded input box of cell boxes ``k in [lo_idx, hi_idx]`` (``(B, n)`` int each)."""
    lo, hi = _check_indices(grid, lo_idx, hi_idx)
    feats = _features(grid)
    x_lo = np.stack([f[lo[:, i]] for i, f in enumerate(feats)], axis=1)  # (B, n)
    x_hi = np.stack([f[hi[:, i]] for i, f in enumerate(feats)], axis=1)
    gaps = [np.diff(f) for f in feats]
    d_min = np.nextafter([g.min() for g in gaps], -np.inf)  # (n,)
    d_max = np.nextafter([g.max() for g in gaps], np.inf)
    batch = lo.shape[0]
    return CellBox(
        np.concatenate([x_lo, np.broadcast_to(d_min, (batch, grid.n))], axis=1),
        np.concatenate([x_hi, np.broadcast_to(d_max, (batch, grid.n))], axis=1),
    )


def fold_first_layer(ops: list[Op], n: int) -> list[Op]:
    """Replace the first affine map on ``(lowers, uppers)`` by one on ``(x, d)``.

    The sum ``W_lo + W_hi`` is rounded in float64 (relative error ``2^-53``), which the slack of
    the affine step covers: that slack is a multiple of ``|W| |x|`` far above ``2^-53``.
    """
    first = ops[0]
    assert isinstance(first, Affine)
    w = first.weight
    if w.shape[1] != 2 * n:
        raise StateError(f"the network takes {w.shape[1]} inputs but the layer gives {2 * n}")
    w_lo, w_hi = w[:, :n], w[:, n:]
    eye, zero = torch.eye(n, dtype=torch.float64), torch.zeros(n, n, dtype=torch.float64)
    feature_of = torch.cat([torch.cat([eye, zero], 1), torch.cat([eye, eye], 1)])  # (2n, 2n)
    folded = Affine(
        weight=torch.cat([w_lo + w_hi, w_hi], dim=1),
        bias=first.bias,
        exec_weight_abs=first.exec_weight_abs,
        exec_bias_abs=first.exec_bias_abs,
        exec_input=feature_of,
        unit=first.unit,
        tiny=first.tiny,
    )
    return [folded, *ops[1:]]


@dataclass(frozen=True)
class Proof:
    """What bounding a batch of boxes of cells established."""

    proved: np.ndarray
    """``(B,)`` every cell of the box provably has the reference action."""
    cost: np.ndarray
    """``(B, n)`` per dimension, how much its width loosens the bounds of the rows not yet
    proved (CROWN: ``sum_rows |A_i| width_i``; IBP: the width): the dimension to split."""
    upper_corner: np.ndarray | None
    """``(B, n)`` discrete actions with CROWN: where the linear lower bound of the weakest margin
    is smallest, per dimension whether at the box's upper index (its slope is negative) or its
    lower one: the box's corner most likely to take another action. ``None`` otherwise."""


class PolicyBounds:
    """A policy's network lowered and folded once, to bound many boxes of cells.

    Raises :class:`~sarob_audit.errors.BoundsError` for a network the bounds do not support.
    """

    def __init__(self, policy: AbstractPolicy) -> None:
        self.policy = policy
        self.grid = policy.grid
        self.ops = fold_first_layer(network_ops(policy.net), policy.grid.n)

    def _box(self, lo_idx, hi_idx) -> tuple[torch.Tensor, torch.Tensor]:
        box = cell_box(self.grid, lo_idx, hi_idx)
        return torch.as_tensor(box.lower), torch.as_tensor(box.upper)

    def output_bounds(self, lo_idx, hi_idx, relaxation=Relaxation.CROWN):
        """Sound ``(lo, hi)`` ``(B, m)`` of the network outputs over each box of cells."""
        lo, hi = output_interval(self.ops, *self._box(lo_idx, hi_idx), relaxation)
        return lo.numpy(), hi.numpy()

    def margin_bounds(self, lo_idx, hi_idx, actions, relaxation=Relaxation.CROWN) -> np.ndarray:
        """Lower bounds ``(B, m)`` of ``out_a - out_j`` over each box (``+inf`` at ``j = a``)."""
        acts = torch.as_tensor(np.array(actions, dtype=np.int64))
        m = self.policy.action.size
        lows = spec_lower_bounds(
            self.ops, *self._box(lo_idx, hi_idx), margin_spec(acts, m), relaxation
        ).numpy()
        lows[np.arange(len(lows)), acts.numpy()] = np.inf
        return lows

    def proves(self, lo_idx, hi_idx, reference, relaxation=Relaxation.CROWN) -> np.ndarray:
        """``(B,)`` bool: every cell of each box provably has the reference action.

        ``reference`` is ``(B,)`` discrete actions or ``(B, m)`` continuous ones; continuous
        actions count as the same within the policy's ``tau``.
        """
        return self.proof(lo_idx, hi_idx, reference, relaxation).proved

    def proof(self, lo_idx, hi_idx, reference, relaxation=Relaxation.CROWN) -> Proof:
        """Which boxes are proved, and per dimension how much its width costs the proof."""
        spec = self.policy.action
        y_lo, y_hi = self._box(lo_idx, hi_idx)
        n = self.grid.n
        if spec.is_discrete:
            acts = torch.as_tensor(np.array(reference, dtype=np.int64))
            rows = margin_spec(acts, spec.size)
            lows, a = spec_bounds_and_slopes(self.ops, y_lo, y_hi, rows, relaxation)
            lows = lows.numpy()
            lows[np.arange(len(lows)), acts.numpy()] = np.inf
            proved = proves_argmax(lows, acts.numpy())
            failing = torch.as_tensor(~np.isinf(lows) & (lows <= 0))  # (B, S) rows still open
            worst = lows.argmin(axis=1)
        else:
            rows = torch.cat([torch.eye(spec.size), -torch.eye(spec.size)]).to(torch.float64)
            rows = rows.expand(len(y_lo), *rows.shape)
            lows, a = spec_bounds_and_slopes(self.ops, y_lo, y_hi, rows, relaxation)
            m = spec.size
            alo, ahi = squash_bounds(spec, lows[:, :m], -lows[:, m:])
            proved = proves_same_action(alo.numpy(), ahi.numpy(), reference, spec.tau)
            failing = torch.ones(lows.shape, dtype=torch.bool)
            worst = None
        width = (y_hi - y_lo)[:, :n]  # (B, n) widths of the free lower features
        if a is None:
            return Proof(proved, width.numpy(), None)
        cost = ((a[:, :, :n].abs() * width.unsqueeze(1)) * failing.unsqueeze(-1)).sum(1)
        if worst is None:
            return Proof(proved, cost.numpy(), None)
        slope = a[torch.arange(len(a)), torch.as_tensor(worst), :n]  # (B, n) of the worst row
        return Proof(proved, cost.numpy(), (slope < 0).numpy())


def policy_box_bounds(policy: AbstractPolicy, lo_idx, hi_idx, relaxation=Relaxation.CROWN):
    """Sound ``(lo, hi)`` ``(B, m)`` of ``policy.net`` over boxes of cells ``[lo_idx, hi_idx]``."""
    return PolicyBounds(policy).output_bounds(lo_idx, hi_idx, relaxation)
