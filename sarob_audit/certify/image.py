"""Certified intervals of image policies: sound bounds over the box of reachable cells.

Within an ``l_inf`` ball of radius ``r`` (pixel units, strict: ``||s' - s||_inf < r``) a pixel
can only reach the cells whose region lies closer than ``r``. For a pixel ``x`` in cell ``k``
the distance to cell ``k + 1 + m`` is ``e_{k+1+m} - x`` and to cell ``k - 1 - m`` it is
``x - e_{k-m}`` (the region ``[.., e_{k-m})`` comes arbitrarily close). So the cells reachable at
``r`` form a box ``k in [k_lo(r), k_hi(r)]`` per pixel, and the layer's features over it form
a box too: lower-bound channels in ``[e_{k_lo}, e_{k_hi}]``, upper-bound channels in
``[e_{k_lo+1}, e_{k_hi+1}]`` (bounding lowers and uppers independently is a sound relaxation).

The box only changes at the *breakpoints* ``t``, the distances of pixels to cell edges. With
``t_1 < t_2 < ...`` the box is constant for ``r`` in ``(t_i, t_{i+1}]``; if the bounds of
:mod:`sarob_audit.bounds` prove the action on the box ``B_i = {cells at distance <= t_i}``, the
action holds for every ``r <= t_{i+1}``. Bisection over ``i`` (a proof on ``B_i`` covers every
smaller box, whichever relaxation gave it) yields the **lower bound**. Distances are computed
exactly (TwoSum) and rounded outward: down for the box, up for a witness.

The **upper bound** is a verified adversarial example: the cell attack moves the pixels that can
change cell within a larger box into their extreme reachable cell, in the direction the BPDA
gradient of the margin suggests, and keeps a frame only if the policy's action really changes.
Its ``l_inf`` distance (rounded up) bounds the certified radius from above. The interval is
called exact only when the two meet.

A **plain** image policy (a CNN on raw frames, no layer) has no cells: its interval comes from
:class:`~sarob_audit.certify.plain_certifier.PlainCertifier` with the ``l_inf`` norm and unit
weights, so radii are in pixel units too. The lower bound is the largest radius ``r`` (found by
bisection) whose box ``[s - r, s + r]`` the bounds prove, the upper bound the distance of a
verified adversarial frame (PGD on the pixels, then a line search towards the frame). Every pixel
can move at every budget, so :attr:`FrameCertificates.changeable` counts all of them. The bounds of
the Nature CNN's convolutions (:class:`~sarob_audit.bounds.network.Conv`) run ``conv2d`` and
``conv_transpose2d`` on the boxes, never their unfolded matrices.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from sarob_audit.bounds import Box, NetworkBounds, Relaxation, proves_argmax
from sarob_audit.core.image import ImageGrid
from sarob_audit.core.policy import AbstractPolicy, is_plain
from sarob_audit.errors import ConfigError

#: The paper's Atari budgets, in pixel units (``eps * 255`` on raw frames).
PIXEL_BUDGETS = (1.0, 3.0, 5.0)

#: Bisection steps of the cell attack's box schedule (boxes tried above the lower bound).
ATTACK_TRIES = 8


def _two_sum(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``s = fl(a + b)`` and the exact error ``a + b - s`` (Knuth's TwoSum, round to nearest)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def sub_down(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The largest float64 ``<= a - b`` (exact where the difference is)."""
    s, err = _two_sum(np.asarray(a, np.float64), -np.asarray(b, np.float64))
    return np.where(err < 0, np.nextafter(s, -np.inf), s)


def sub_up(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest float64 ``>= a - b``."""
    s, err = _two_sum(np.asarray(a, np.float64), -np.asarray(b, np.float64))
    return np.where(err > 0, np.nextafter(s, np.inf), s)


@dataclass(frozen=True)
class FrameDistances:
    """Per pixel the distances (rounded down) to the cells below and above, ``M`` levels deep."""

    cells: np.ndarray
    """``(C, H, W)`` cell index of each pixel."""
    down: np.ndarray
    """``(M, C, H, W)``: distance to cell ``k - 1 - m``; ``inf`` where there is no such cell."""
    up: np.ndarray
    """``(M, C, H, W)``: distance to cell ``k + 1 + m``; ``inf`` where there is none."""

    def box(self, r: float, inclusive: bool) -> tuple[np.ndarray, np.ndarray]:
        """Cell range ``(k_lo, k_hi)`` of the cells at distance ``< r`` (``<= r`` if inclusive)."""
        near = (lambda d: d <= r) if inclusive else (lambda d: d < r)
        return self.cells - near(self.down).sum(0), self.cells + near(self.up).sum(0)

    def reachable(self, eps: float) -> np.ndarray:
        """``(C, H, W)``: pixels that a perturbation of at most ``eps`` moves into another cell.
        Upwards the next cell starts at its edge (distance ``<= eps`` reaches it); downwards the
        cell below ends just short of the pixel's own lower edge (distance ``< eps``)."""
        return (self.up[0] <= eps) | (self.down[0] < eps)

    def breakpoints(self, r_max: float) -> np.ndarray:
        """Sorted distinct distances in ``[0, r_max)``."""
        both = np.concatenate([self.down.ravel(), self.up.ravel()])
        return np.unique(both[both < r_max])


def frame_distances(grid: ImageGrid, frame: np.ndarray, r_max: float) -> FrameDistances:
    """Distances of one ``(C, H, W)`` frame's pixels to the cells within ``r_max``."""
    idx = grid.cell_index(frame)[0]
    depth = int(np.ceil(r_max / min(grid.granularity))) + 1
    down = np.full((depth, *idx.shape), np.inf)
    up = np.full((depth, *idx.shape), np.inf)
    for c, e in enumerate(grid.channel_edges):
        k, x, top = idx[c], frame[c].astype(np.float64), len(e) - 2
        for m in range(depth):
            lo_cell, hi_cell = k - 1 - m, k + 1 + m
            ok = lo_cell >= 0
            down[m, c][ok] = sub_down(x[ok], e[(k - m)[ok]])
            ok = hi_cell <= top
            up[m, c][ok] = sub_down(e[hi_cell[ok]], x[ok])
    return FrameDistances(idx, np.maximum(down, 0.0), np.maximum(up, 0.0))


def box_features(grid: ImageGrid, k_lo: np.ndarray, k_hi: np.ndarray) -> Box:
    """The float32 hull of the layer's features over cell boxes ``(B, C, H, W)``, flattened
    in the order the network reads ``(B, 2C, H, W)``."""
    lo_lo, lo_hi = grid.cell_box(k_lo)
    hi_lo, hi_hi = grid.cell_box(k_hi)
    lower = np.concatenate([lo_lo, lo_hi], axis=1).reshape(len(k_lo), -1)
    upper = np.concatenate([hi_lo, hi_hi], axis=1).reshape(len(k_lo), -1)
    return Box(lower, upper).float32_hull()


@dataclass(frozen=True)
class FrameCertificates:
    """Certified intervals of a batch of frames, in pixel units."""

    frames: np.ndarray
    """``(B, C, H, W)`` the certified frames."""
    actions: np.ndarray
    """``(B,)`` each frame's action."""
    lower: np.ndarray
    """``(B,)`` sound lower bound of the certified radius (strict ``l_inf`` ball)."""
    upper: np.ndarray
    """``(B,)`` distance of a verified adversarial frame (``inf`` where none was found)."""
    witness: np.ndarray
    """``(B, C, H, W)`` that adversarial frame (NaN where none)."""
    witness_action: np.ndarray
    """``(B,)`` the action at the witness (-1 where none)."""
    budgets: tuple[float, ...]
    """The budgets of :attr:`changeable` and :attr:`certified`."""
    changeable: np.ndarray
    """``(B, len(budgets))`` pixels that can change cell within each budget."""
    r_max: float
    """The largest radius examined: a lower bound equal to it means "at least r_max"."""
    relaxation: Relaxation
    """The bound relaxation used."""
    seconds: float
    """Wall time."""

    @property
    def exact(self) -> np.ndarray:
        """``(B,)`` where the interval is a single point (proved from both sides)."""
        return self.lower == self.upper

    @property
    def certified(self) -> np.ndarray:
        """``(B, len(budgets))``: the lower bound exceeds the budget, so no perturbation with
        ``||delta||_inf <= eps`` (an attack's budget, reached included) changes the action.
        A lower bound equal to the budget certifies only the open ball."""
        return self.lower[:, None] > np.asarray(self.budgets)[None, :]

    def acr(self, budget: float) -> float:
        """Certified action rate ACR@eps (SA-DQN, RADIAL-RL): the share of frames whose lower
        bound exceeds ``budget``."""
        return float(np.mean(self.lower > budget)) if len(self.lower) else float("nan")

    def mean_radius(self, budget: float) -> float:
        """Mean certified lower bound truncated at ``budget``: ``mean(min(lower, budget))``."""
        return float(np.minimum(self.lower, budget).mean()) if len(self.lower) else float("nan")

    def summary(self) -> dict:
        """JSON-safe per-budget numbers: ACR (certified share), truncated mean radius,
        changeable pixels."""
        return {
            "frames": len(self.lower),
            "relaxation": self.relaxation.value,
            "mean_radius": self.mean_radius(self.r_max) if len(self.lower) else None,
            "budgets": [
                {
                    "eps_pixels": b,
                    "eps": b / 255,
                    "certified": self.acr(b),
                    "mean_radius": self.mean_radius(b),
                    "changeable_mean": float(self.changeable[:, i].mean()),
                }
                for i, b in enumerate(self.budgets)
            ],
        }


#: Networks below this many parameters run single-threaded: on small CNNs torch's thread pool
#: costs more than the convolution (16 ms against under 1 ms per call measured on 2 cores).
SINGLE_THREAD_PARAMS = 1_000_000


@contextlib.contextmanager
def _few_threads(module: torch.nn.Module) -> Iterator[None]:
    before = torch.get_num_threads()
    if sum(p.numel() for p in module.parameters()) < SINGLE_THREAD_PARAMS:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _check_policy(policy) -> None:
    if not getattr(policy.observation, "is_image", False):
        raise ConfigError(
            "image certificates need an image model (an ImageGrid, or a plain CNN on frames)"
        )
    if not policy.action.is_discrete:
        raise ConfigError("image certificates cover discrete actions only")


def _margin_grad(policy: AbstractPolicy, x: np.ndarray, action: int) -> np.ndarray:
    """BPDA gradient of ``out_a - max_{j != a} out_j`` at frames ``x`` ``(B, C, H, W)``."""
    t = torch.as_tensor(x, dtype=torch.float64).requires_grad_(True)
    out = policy(t, straight_through=True)
    others = out.clone()
    others[:, action] = -torch.inf
    margin = out[:, action] - others.max(dim=1).values
    (grad,) = torch.autograd.grad(margin.sum(), t)
    return grad.numpy()


def cell_attack(
    policy: AbstractPolicy, frame: np.ndarray, action: int, k_lo, k_hi, steps: int = 3
) -> np.ndarray | None:
    """A frame whose cells lie in ``[k_lo, k_hi]`` and whose action differs, or ``None``.

    Each pixel goes to the extreme reachable cell against the margin's BPDA gradient (the
    lowest value of cell ``k_lo``'s region, just below its upper edge, or the lower edge of
    cell ``k_hi``), or stays; ``steps`` rounds re-read the gradient at the moved frame.
    """
    grid: ImageGrid = policy.grid
    k = grid.cell_index(frame)[0]
    _, lo_top = grid.cell_box(k_lo[None])
    hi_edge, _ = grid.cell_box(k_hi[None])
    down_val = np.nextafter(lo_top[0], -np.inf)  # inside cell k_lo, as high as it goes
    up_val = hi_edge[0]  # inside cell k_hi, as low as it goes
    x = frame.astype(np.float64).copy()
    for _ in range(steps):
        g = _margin_grad(policy, x[None], action)[0]
        x = np.where((g < 0) & (k_hi > k), up_val, np.where((g > 0) & (k_lo < k), down_val, frame))
        if int(policy.act(x[None])[0]) != action:
            return x
    return None


def certify_frames(
    policy: AbstractPolicy,
    frames,
    *,
    budgets=PIXEL_BUDGETS,
    r_max: float | None = None,
    relaxation: Relaxation = Relaxation.CROWN,
    attack: bool = True,
) -> FrameCertificates:
    """Certified intervals of ``frames`` ``(B, C, H, W)`` (or one frame) in pixel units.

    ``r_max`` (default two cells) caps the radii examined; ``attack=False`` skips the upper
    bound. A plain policy (no layer) is certified by :func:`certify_plain_frames`.
    """
    _check_policy(policy)
    if is_plain(policy):
        return certify_plain_frames(policy, frames, budgets=budgets, relaxation=relaxation)
    with _few_threads(policy.net):
        return _certify_frames(policy, frames, budgets, r_max, relaxation, attack)


def certify_plain_frames(
    policy, frames, *, budgets=PIXEL_BUDGETS, relaxation: Relaxation = Relaxation.CROWN
) -> FrameCertificates:
    """Certified intervals of a plain CNN's frames ``(B, C, H, W)`` in pixel units (l_inf).

    The lower bound is proved over the box ``[s - r, s + r]`` of every pixel (values outside the
    observation's range included, a superset of the valid frames), the upper bound is the
    distance of a verified adversarial frame (``inf`` where none was found).
    """
    from sarob_audit.backends import LocalExecutor
    from sarob_audit.certify.plain_certifier import MAX_RADIUS, PlainCertifier
    from sarob_audit.core.threat import Norm, ThreatModel
    from sarob_audit.progress import null_progress

    start = time.perf_counter()
    frames = policy.observation.check_states(frames)
    budgets = tuple(float(b) for b in budgets)
    threat = ThreatModel.for_policy(policy, Norm.INF, "unit")
    certifier = PlainCertifier(policy, threat, relaxation=relaxation)
    certs = certifier.certify(frames, executor=LocalExecutor(), progress=null_progress())
    n_pixels = int(np.prod(frames.shape[1:]))
    return FrameCertificates(
        frames=frames,
        actions=np.asarray(certs.actions),
        lower=np.asarray(certs.radius, dtype=np.float64),
        upper=np.asarray(certs.upper, dtype=np.float64),
        witness=np.asarray(certs.witness, dtype=np.float64),
        witness_action=np.asarray(certs.witness_action),
        budgets=budgets,
        changeable=np.full((len(frames), len(budgets)), n_pixels, dtype=np.int64),
        r_max=MAX_RADIUS,
        relaxation=relaxation,
        seconds=time.perf_counter() - start,
    )


def _certify_frames(policy, frames, budgets, r_max, relaxation, attack) -> FrameCertificates:
    start = time.perf_counter()
    grid: ImageGrid = policy.grid
    frames = grid.check_states(frames)
    budgets = tuple(float(b) for b in budgets)
    r_max = float(r_max if r_max is not None else 2 * max(grid.granularity))
    bounds = NetworkBounds(policy.net)
    actions = policy.act(frames)
    dists = [frame_distances(grid, f, r_max) for f in frames]
    cuts = [d.breakpoints(r_max) for d in dists]

    def proves(which: list[int], level: list[int]) -> np.ndarray:
        boxes = [dists[b].box(cuts[b][i], inclusive=True) for b, i in zip(which, level)]
        k_lo = np.stack([b[0] for b in boxes])
        k_hi = np.stack([b[1] for b in boxes])
        margins = bounds.margin_bounds(box_features(grid, k_lo, k_hi), actions[which], relaxation)
        return proves_argmax(margins, actions[which])

    # Bisection per frame over the breakpoint index: lo proved (-1: nothing yet), hi not proved
    # (len(cuts): beyond r_max). Frames are bisected together, one bound call per round.
    lo = np.full(len(frames), -1)
    hi = np.array([len(c) for c in cuts])
    while True:
        open_ = [b for b in range(len(frames)) if hi[b] - lo[b] > 1]
        if not open_:
            break
        mid = [(lo[b] + hi[b]) // 2 for b in open_]
        ok = proves(open_, mid)
        for b, m, good in zip(open_, mid, ok):
            if good:
                lo[b] = m
            else:
                hi[b] = m
    lower = np.array(
        [cuts[b][lo[b] + 1] if lo[b] + 1 < len(cuts[b]) else r_max for b in range(len(frames))]
    )
    # lo == -1 means not even the box at the smallest breakpoint t_0 was proved: the radius
    # is certified only up to t_0 (0 when a pixel sits on an edge of its cell's lower side).
    lower = np.where(lo < 0, [c[0] if len(c) else r_max for c in cuts], lower)

    upper = np.full(len(frames), np.inf)
    witness = np.full(frames.shape, np.nan)
    witness_action = np.full(len(frames), -1)
    if attack:
        for b, f in enumerate(frames):
            n = len(cuts[b])
            tries = sorted({min(n - 1, hi[b] + (2**j) - 1) for j in range(ATTACK_TRIES)})
            for level in tries if hi[b] < n else []:
                k_lo, k_hi = dists[b].box(cuts[b][level], inclusive=True)
                x = cell_attack(policy, f, int(actions[b]), k_lo, k_hi)
                if x is not None:
                    upper[b] = float(np.max(np.maximum(sub_up(x, f), sub_up(f, x))))
                    witness[b] = x
                    witness_action[b] = int(policy.act(x[None])[0])
                    break
    changeable = np.array(
        [[int(d.reachable(e).sum()) for e in budgets] for d in dists], dtype=np.int64
    ).reshape(len(frames), len(budgets))
    return FrameCertificates(
        frames=frames,
        actions=actions,
        lower=lower,
        upper=upper,
        witness=witness,
        witness_action=witness_action,
        budgets=budgets,
        changeable=changeable,
        r_max=r_max,
        relaxation=relaxation,
        seconds=time.perf_counter() - start,
    )
