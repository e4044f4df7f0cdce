"""Whole-grid views of a swept policy: the certificate map and same-action regions.

**Certificate map.** For every cell ``x`` the certificate of its centre ``c_x``: the distance to
the nearest cell whose action differs. Between a centre and a cell ``y`` the per-dimension gap
depends only on ``m_i = |x_i - y_i|``:

    f_i(m) = max(0, m - 1/2) * g_i / w_i

(edge cells reach to infinity outwards, but a centre lies inside the bounds, so the nearest point
of any cell is on its finite side). The map is therefore a distance transform with the separable
cost ``||(f_i(m_i))_i||_p``, computed one axis at a time, one transform per action:

    E_1(x) = min_{y_1} f_1(|x_1 - y_1|)^p  over cells of the other actions on x's axis-1 line
    E_i(x) = min_{y_i} E_{i-1}(..., y_i, ...) (+) f_i(|x_i - y_i|)^p

with ``(+)`` = ``+`` for l_1 / l_2 (powers ``p``) and ``max`` for l_inf. The first pass needs
only the nearest such cell on each line (two cumulative scans); later passes are min-plus
convolutions that stop as soon as the kernel exceeds every current value. Cells whose action is
the only one present get ``+inf``.

**Same-action regions.** Connected components (face adjacency) of cells with equal discrete
action, via :func:`scipy.ndimage.label`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.threat import Norm, ThreatModel
from sarob_audit.errors import ConfigError


def _kernel(k: int, g: float, w: float, norm: Norm) -> np.ndarray:
    """``f(m)`` in power space for ``m = 0 .. k - 1``, then ``inf`` (no cell that far)."""
    m = np.arange(k, dtype=np.float64)
    f = norm.power(np.maximum(0.0, m - 0.5) * g / w)
    return np.append(f, np.inf)


def _first_pass(mask: np.ndarray, axis: int, kern: np.ndarray) -> np.ndarray:
    """Power-space distance along ``axis`` to the nearest ``True`` cell of the same line."""
    k = mask.shape[axis]
    shape = [1] * mask.ndim
    shape[axis] = k
    pos = np.arange(k, dtype=np.int32).reshape(shape)  # int32 halves the memory traffic
    big = np.int32(2 * k + 1)
    before = np.maximum.accumulate(np.where(mask, pos, -big), axis=axis)
    after = np.flip(np.minimum.accumulate(np.flip(np.where(mask, pos, big), axis), axis=axis), axis)
    gap = np.minimum(pos - before, after - pos)  # k or more where the line has no such cell
    return kern[np.minimum(gap, k)]


#: ``_pass`` looks at the largest current value only every this many shifts (it is a full
#: reduction; a few extra shifts past the point where no value can fall change nothing).
_MAX_EVERY = 4


def _pass(values: np.ndarray, axis: int, kern: np.ndarray, norm: Norm, cap: float) -> np.ndarray:
    """Min-convolution of ``values`` with the kernel along ``axis``.

    Stops at the first shift whose kernel value exceeds ``cap`` (no candidate from there on can
    be a value the caller needs) or reaches every current value. The work is done with ``axis``
    moved to the front of a contiguous copy, so every shifted slice is one contiguous block and
    each elementwise operation runs at full speed; the result is returned in that layout
    (``axis`` first).
    """
    front = np.ascontiguousarray(np.moveaxis(values, axis, 0))
    out = front.copy()
    k = front.shape[0]
    scratch = np.empty_like(front)
    combine = np.maximum if norm is Norm.INF else np.add
    for m in range(1, k):
        # Candidates from here on are >= kern[m]. Equal to cap can still be a needed value (a
        # cell whose only route is this shift), so stop only strictly above it.
        if kern[m] > cap or (m % _MAX_EVERY == 1 and kern[m] >= out.max()):
            break
        tmp = scratch[: k - m]
        combine(front[: k - m], kern[m], out=tmp)  # cells m above their source
        np.minimum(out[m:], tmp, out=out[m:])
        combine(front[m:], kern[m], out=tmp)  # cells m below their source
        np.minimum(out[: k - m], tmp, out=out[: k - m])
    return out


def distance_transform(
    mask: np.ndarray, grid, norm: Norm, weights: np.ndarray, needed=None
) -> np.ndarray:
    """For every cell, the distance from its centre to the nearest cell where ``mask`` is true.

    With ``needed`` (a boolean array), only the values at those cells are guaranteed; others may
    be overestimated. The needed values are first bounded by the distance along the best single
    axis (two scans per axis), and every convolution stops at that bound. After each pass the
    needed values are distances over routes in the axes done so far, so they are upper bounds
    too and tighten the bound for the passes that follow.
    """
    kerns = [_kernel(k, g, w, norm) for k, g, w in zip(grid.shape, grid.granularity, weights)]
    cap = np.inf
    values = _first_pass(mask, 0, kerns[0])
    need = needed if needed is not None and needed.any() else None
    if need is not None:
        single = values.copy()
        for axis in range(1, grid.n):
            np.minimum(single, _first_pass(mask, axis, kerns[axis]), out=single)
        cap = float(single[need].max())
    # Each pass returns its axis first; ``order`` tracks which grid axis sits where.
    order = list(range(grid.n))
    for axis in range(1, grid.n):
        at = order.index(axis)
        values = _pass(values, at, kerns[axis], norm, cap)
        order.insert(0, order.pop(at))
        if need is not None and axis < grid.n - 1:
            need = np.moveaxis(need, at, 0)  # the same layout as ``values``
            cap = min(cap, float(values[need].max()))
    return norm.root(np.transpose(values, np.argsort(order)))


def certificate_map(table: ActionTable, threat: ThreatModel | None = None) -> np.ndarray:
    """Certificate of every cell centre, shaped like the grid (discrete actions), measured with
    ``threat``'s norm and weights (default l_inf, unit weights).

    >>> from sarob_audit import Grid, AbstractPolicy
    >>> from sarob_audit.certify import sweep
    >>> pol = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.25), (8,), 2, seed=3)
    >>> certificate_map(sweep(pol)).shape
    (4, 4)
    """
    if not table.action.is_discrete:
        raise ConfigError(
            "the certificate map needs discrete actions; certify cell centres instead"
        )
    grid = table.grid
    threat = threat or ThreatModel.build(grid)
    norm, w = threat.norm, threat.w
    labels = table.actions
    out = np.full(grid.shape, np.inf)
    present = np.unique(labels)
    if len(present) < 2:
        return out
    for a in present:
        here = labels == a
        dist = distance_transform(~here, grid, norm, w, needed=here)
        out[here] = dist[here]
    return out


@dataclass(frozen=True)
class Regions:
    """Connected same-action regions of a discrete action table."""

    labels: np.ndarray
    """Region number of every cell, shaped like the grid (0 .. count - 1)."""
    action: np.ndarray
    """Action of each region ``(count,)``."""
    size: np.ndarray
    """Cells in each region ``(count,)``."""

    @property
    def count(self) -> int:
        return len(self.size)

    def largest(self, k: int = 10) -> list[tuple[int, int, int]]:
        """``(region, action, size)`` of the ``k`` largest regions."""
        order = np.argsort(-self.size, kind="stable")[:k]
        return [(int(r), int(self.action[r]), int(self.size[r])) for r in order]


def action_regions(table: ActionTable) -> Regions:
    """Face-connected components of equal action."""
    if not table.action.is_discrete:
        raise ConfigError("same-action regions need discrete actions")
    labels = np.full(table.grid.shape, -1, dtype=np.int32)
    actions, sizes = [], []
    for a in np.unique(table.actions):
        comp, count = ndimage.label(table.actions == a)
        base = len(actions)
        inside = comp > 0
        labels[inside] = comp[inside] - 1 + base
        counts = np.bincount(comp[inside].ravel() - 1, minlength=count)
        actions.extend([int(a)] * count)
        sizes.extend(counts.tolist())
    return Regions(labels, np.asarray(actions, dtype=np.int64), np.asarray(sizes, dtype=np.int64))
