"""Exact outward searches for the nearest cell whose action differs from a state's action.

For a state ``s`` and dimension ``i`` let ``D_i[j]`` be the weighted distance from ``s_i`` to the
``j``-th cell interval of that dimension (0 for the state's own index, growing outwards, with
edge intervals unbounded). The distance from ``s`` to cell ``y`` is then ``||(D_i[y_i])_i||_p``.
Contributions are combined in "power space" (``x`` for l_inf with ``max``, ``x`` for l_1 and
``x^2`` for l_2 with ``+``), always in the same dimension order, so a cell's distance is the
same float whichever search reaches it.

Two searches live here:

* :func:`nearest_differing` (local strategy, one state, cells evaluated on demand) grows a
  radius ``rho`` in rounds. The cells within ``rho`` are found from per-dimension prefixes of
  the ``D_i`` sorted in increasing order: a box of index sets, filtered by the norm. Each round
  evaluates exactly the cells with ``rho_prev < dist <= rho`` (the ones not seen before) in one
  batch. The first round that meets a differing cell ends the search: every cell closer than
  it lies within ``rho`` and has been evaluated, so the nearest differing cell found is the
  exact certificate. If the next round would exceed the cell budget, the search stops and
  ``rho_prev`` is a sound lower bound (every cell within it has the state's action), flagged
  as not exact.
* :class:`TableSearch` (global strategy, many states, a swept action table) bounds whole
  blocks of cells at once and reads only the blocks that can still hold the answer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sarob_audit.certify.norms import Norm, axis_gap
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import ActionSpec


@dataclass(frozen=True)
class SearchOutcome:
    """Result of one state's outward search."""

    radius: float
    """The certificate (exact), or a sound lower bound when ``exact`` is false; ``inf`` if no cell differs."""
    cell: np.ndarray | None
    """Index ``(n,)`` of the nearest differing cell, or ``None``."""
    exact: bool
    """Whether ``radius`` is the exact certificate."""
    evaluated: int
    """Number of cells whose action was looked up or computed."""


def axis_distances(grid: Grid, states: np.ndarray, weights: np.ndarray) -> list[np.ndarray]:
    """``D_i[j]``: weighted distance from ``s_i`` to each cell interval of dimension ``i``.

    One state ``(n,)`` gives ``(K_i,)`` per dimension; states ``(B, n)`` give ``(B, K_i)``.
    Edge intervals are unbounded outwards (:attr:`Grid.intervals`).
    """
    s = np.asarray(states)
    return [
        axis_gap(s[..., i, None], lo, hi, weights[i]) for i, (lo, hi) in enumerate(grid.intervals)
    ]


def _ball(parts: list[np.ndarray], norm: Norm, rho: float, cap: int):
    """Cells whose combined contribution is ``<= rho``, built one dimension at a time.

    Partial combinations above ``rho`` are dropped as soon as they appear (contributions are
    non-negative, so they can only grow), which keeps l_1 and l_2 balls far smaller than their
    bounding box. Every surviving partial cell extends to at least one full cell (the 0 entry of
    each later dimension), so the set never shrinks: more than ``cap`` partial cells means more
    than ``cap`` cells, and the function returns ``None``.

    Returns ``(positions (M, n), values (M,))``: per-dimension positions into ``parts``.
    """
    values = np.zeros(1)
    pos = np.zeros((1, 0), dtype=np.int64)
    for p in parts:
        contrib = norm.power(p)  # (c,)
        combined = norm.combine(values[:, None], contrib[None, :])  # (M, c)
        keep = np.nonzero(combined <= rho)
        if len(keep[0]) > cap:
            return None
        values = combined[keep]
        pos = np.concatenate([pos[keep[0]], keep[1][:, None]], axis=1)
    return pos, values


def nearest_differing(
    dists: list[np.ndarray],
    norm: Norm,
    differs: Callable[[np.ndarray], np.ndarray],
    *,
    budget: int,
    min_batch: int = 1,
) -> SearchOutcome:
    """Search outwards for the nearest cell with ``differs(cells) == True``.

    Args:
        dists: per-dimension distances ``D_i`` (see :func:`axis_distances`).
        norm: the norm the distance is measured in.
        differs: maps ``(M, n)`` cell indices to a boolean ``(M,)`` array.
        budget: most cells to evaluate before settling for a lower bound.
        min_batch: grow each round to at least this many cells (larger for cheap oracles).
    """
    n = len(dists)
    order = [np.argsort(d, kind="stable") for d in dists]
    sorted_d = [d[o] for d, o in zip(dists, order)]
    # Every per-dimension distance value, then +inf: past the largest per-dimension value the
    # corners of the index box (l_1, l_2) are still farther out and must be reached too.
    thresholds = np.append(np.unique(np.concatenate(sorted_d)), np.inf)
    counts = np.stack([np.searchsorted(sd, thresholds, side="right") for sd in sorted_d], axis=1)
    box = np.prod(counts.astype(np.float64), axis=1)  # cells in the index box at each threshold
    prev_t, prev_box, evaluated = -1, 0.0, 0
    last = len(thresholds) - 1
    while prev_t < last:
        target = max(float(min_batch), 2.0 * prev_box)
        t = max(prev_t + 1, int(np.searchsorted(box, target, side="right")) - 1)
        rho = norm.power(thresholds[t])
        rho_prev = norm.power(thresholds[prev_t]) if prev_t >= 0 else -1.0
        ball = _ball([sd[:k] for sd, k in zip(sorted_d, counts[t])], norm, rho, budget - evaluated)
        new = None if ball is None else ball[1] > rho_prev
        if ball is None or evaluated + int(new.sum()) > budget:
            lower = float(norm.root(norm.power(thresholds[prev_t]))) if prev_t >= 0 else 0.0
            return SearchOutcome(lower, None, False, evaluated)
        pos, total = ball[0][new], ball[1][new]
        cells = np.stack([order[i][pos[:, i]] for i in range(n)], axis=1)  # (M, n)
        evaluated += len(cells)
        hit = differs(cells) if len(cells) else np.zeros(0, dtype=bool)
        if hit.any():
            best = _pick(total[hit], cells[hit], dists)
            return SearchOutcome(
                float(norm.root(total[hit][best])), cells[hit][best], True, evaluated
            )
        prev_t, prev_box = t, box[t]
    return SearchOutcome(float("inf"), None, True, evaluated)


def _pick(total: np.ndarray, cells: np.ndarray, dists) -> int:
    """Index of the smallest ``total``; ties go to the smallest sum of per-dimension gaps."""
    gaps = np.sum([d[cells[:, i]] for i, d in enumerate(dists)], axis=0)
    return int(np.lexsort((gaps, total))[0])


@dataclass(frozen=True)
class TableOutcome:
    """Nearest differing cells of a batch of states, found in a full action table."""

    radius: np.ndarray
    """The exact certificate per state ``(B,)``; ``inf`` where no cell differs."""
    cell: np.ndarray
    """Index of each state's nearest differing cell ``(B, n)``; -1 where there is none."""
    evaluated: np.ndarray
    """Cells whose action was read per state ``(B,)``."""


#: Target number of cells per block of :class:`TableSearch`: small blocks mean few cells read
#: per state, but more blocks to bound.
BLOCK_CELLS = 256

#: At most about this many blocks (larger blocks on larger grids).
MAX_BLOCKS = 1 << 16

#: Most values of one working array of :class:`TableSearch` (states x blocks, or cells read
#: in one round): bounds its memory whatever the grid.
WORK_VALUES = 1 << 20


class TableSearch:
    """Exact nearest differing cell of many states at once, by branch and bound over blocks.

    The table is cut into blocks of ``b_i`` consecutive indices per dimension (the last block
    of a dimension may be shorter). For a state with per-dimension distances ``D_i`` (see
    :func:`axis_distances`) every cell of a block lies at distance at least

        LB = combine_i power(min_{j in block_i} D_i[j])

    computed in the same dimension order as a cell's own distance, so ``LB`` is never above
    the float distance of any cell of the block, and the block's cell nearest to the state
    lies exactly at ``LB``. Per-block summaries of the table say which blocks may hold a cell
    of another action and which hold nothing else; the smallest ``LB`` of the latter is a first
    upper bound. Then the blocks that may hold a differing cell are read in increasing ``LB``
    order, a few per state and round (doubling each round), all states of a round together,
    and a state is done once every block left has ``LB`` above the best distance found. Blocks
    with ``LB`` equal to it are still read, so ties are settled over every differing cell at
    that distance: the smallest distance, then the smallest sum of per-dimension gaps, then
    the first cell in C order.

    Example:
        >>> from sarob_audit import AbstractPolicy, Grid
        >>> from sarob_audit.certify import sweep
        >>> pol = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.125), (8,), 3, seed=1)
        >>> table = sweep(pol)
        >>> states = np.array([[0.3, 0.6], [0.9, 0.1]])
        >>> search = TableSearch(table, pol.action, Norm.L2, np.ones(2))
        >>> out = search.nearest(states, table.lookup(pol.grid.cell_index(states)))
        >>> out.radius.shape, out.cell.shape
        ((2,), (2, 2))
    """

    def __init__(
        self,
        table: ActionTable,
        spec: ActionSpec,
        norm: Norm,
        weights: np.ndarray,
        block_cells: int | None = None,
    ):
        grid = table.grid
        self.table, self.spec, self.norm = table, spec, norm
        self.weights = np.asarray(weights, dtype=np.float64)
        self.shape = np.asarray(grid.shape)
        cells = max(block_cells or BLOCK_CELLS, grid.n_cells / MAX_BLOCKS)
        side = max(1, int(round(cells ** (1 / grid.n))))
        self.size = np.minimum(self.shape, side)  # b_i
        self.counts = -(-self.shape // self.size)  # blocks per dimension
        self.padded = self.counts * self.size  # indices per dimension, last blocks filled up
        self.n_blocks, self.block_cells = int(np.prod(self.counts)), int(np.prod(self.size))
        self.block_index = list(
            np.unravel_index(np.arange(self.n_blocks), self.counts)
        )  # n x (blocks,)
        self.strides = np.cumprod([1, *self.shape[:0:-1]])[::-1]  # C order
        start = np.stack(self.block_index, axis=1) * self.size
        self.cells = np.prod(
            np.minimum(self.size, self.shape - start), axis=1
        )  # real cells per block
        self.actions = table.actions.reshape(grid.n_cells, *table.actions.shape[grid.n :])
        self._summarise()

    def _flat_cells(self, blocks: np.ndarray) -> np.ndarray:
        """Flat cell numbers of ``blocks`` ``(P, C)``, in C order within each block.

        A short last block is filled up by repeating its last index, so it holds some cells twice.
        """
        per_dim = [
            np.minimum(ix[blocks, None] * b + np.arange(b), k - 1) * stride
            for ix, b, k, stride in zip(self.block_index, self.size, self.shape, self.strides)
        ]  # n x (P, b_i)
        return _outer(per_dim, np.add)

    def _summarise(self) -> None:
        """Per block the actions present (discrete) or each component's range (continuous)."""
        step = max(1, WORK_VALUES // self.block_cells)
        slabs = [
            self.actions[self._flat_cells(np.arange(a, min(a + step, self.n_blocks)))]
            for a in range(0, self.n_blocks, step)
        ]  # (blocks in the slab, C, ...)
        if self.spec.is_discrete:
            self.values = np.unique(self.actions)
            self.present = np.concatenate(
                [np.stack([(s == v).any(axis=1) for v in self.values]) for s in slabs], axis=1
            )  # (V, blocks)
            self.others = self.present.sum(axis=0)[None, :] - self.present > 0  # another one too
        else:
            self.low_action = np.concatenate([s.min(axis=1) for s in slabs])  # (blocks, m)
            self.high_action = np.concatenate([s.max(axis=1) for s in slabs])

    @property
    def batch(self) -> int:
        """States to pass to :meth:`nearest` at a time (bounds its per-block and per-cell arrays)."""
        return max(1, WORK_VALUES // max(self.n_blocks, self.block_cells))

    def _block_flags(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per state and block ``(B, blocks)``: may hold a differing cell, holds only differing cells."""
        if self.spec.is_discrete:
            k = np.minimum(np.searchsorted(self.values, actions), len(self.values) - 1)
            # An action absent from the table differs from every cell.
            found = (self.values[k] == actions)[:, None]
            return np.where(found, self.others[k], True), np.where(found, ~self.present[k], True)
        tau = self.spec.tau
        a = actions[:, None, :]  # (B, 1, m)
        above, below = self.high_action[None] - a, a - self.low_action[None]  # (B, blocks, m)
        maybe = ((above > tau) | (below > tau)).any(axis=-1)
        only = ((-below > tau) | (-above > tau)).any(axis=-1)  # every cell is farther than tau
        return maybe, only

    def nearest(self, states: np.ndarray, actions: np.ndarray) -> TableOutcome:
        """The nearest differing cell of each of ``states`` (``(B, n)``) with actions ``actions``."""
        b = len(states)
        # D_i with each dimension filled up to whole blocks by repeating its last cell.
        per_block = [
            np.pad(d, [(0, 0), (0, int(k - d.shape[1]))], mode="edge").reshape(b, c, -1)
            for d, k, c in zip(
                axis_distances(self.table.grid, states, self.weights), self.padded, self.counts
            )
        ]  # n x (B, blocks_i, b_i)
        lower = _outer([self.norm.power(d.min(axis=2)) for d in per_block], self.norm.combine)
        # lower: (B, blocks)
        maybe, only = self._block_flags(actions)
        # A block of differing cells only holds a cell at exactly its LB: a first upper bound.
        bound = np.where(only, lower, np.inf).min(axis=1)  # (B,)
        best = _Best(b)
        evaluated = np.zeros(b, dtype=np.int64)
        todo = maybe & (lower <= bound[:, None])
        rows, per_round = np.arange(b), FIRST_ROUND_BLOCKS
        while len(rows):
            cand = todo[rows] & (lower[rows] <= bound[rows, None])  # (R, blocks)
            alive = cand.any(axis=1)
            rows, cand = rows[alive], cand[alive]
            if not len(rows):
                break
            fits = WORK_VALUES // (len(rows) * self.block_cells)
            k = max(1, min(per_round, fits))
            key = np.where(cand, lower[rows], np.inf)
            if k < cand.shape[1]:  # the k smallest LB of each row, in any order
                pick = np.argpartition(key, k - 1, axis=1)[:, :k]
            else:
                pick = np.broadcast_to(np.arange(cand.shape[1]), cand.shape)
            r, j = np.nonzero(np.take_along_axis(cand, pick, axis=1))
            row, block = rows[r], pick[r, j]  # (P,) pairs
            todo[row, block] = False
            np.add.at(evaluated, row, self.cells[block])
            self._read_blocks(row, block, per_block, actions, bound, best)
            bound = np.minimum(bound, best.total)
            per_round *= 2
        return TableOutcome(self.norm.root(best.total), best.cell(self.shape), evaluated)

    def _read_blocks(self, row, block, per_block, actions, bound, best) -> None:
        """Distances and actions of every cell of the ``(row, block)`` pairs; update ``best``."""
        gap = [d[row, ix[block]] for d, ix in zip(per_block, self.block_index)]  # n x (P, b_i)
        total = _outer([self.norm.power(g) for g in gap], self.norm.combine)  # (P, C)
        gaps = _outer(gap, np.add)
        flat = self._flat_cells(block)  # (P, C)
        near = total <= bound[row][:, None]  # only these can win
        p, c = np.nonzero(near)
        flat = flat[p, c]
        differ = self.spec.differs(self.actions[flat], actions[row[p]])
        p, c = p[differ], c[differ]
        best.update(row[p], total[p, c], gaps[p, c], flat[differ])


def _outer(parts: list[np.ndarray], combine) -> np.ndarray:
    """``combine`` of one entry of each part, for every choice: ``(R, prod L_i)`` from ``(R, L_i)``.

    Folded in part order, the last part varying fastest (C order), as a cell's own distance is.
    """
    n = len(parts)
    total = None
    for i, p in enumerate(parts):
        shape = [len(p)] + [1] * n
        shape[1 + i] = p.shape[1]
        term = p.reshape(shape)
        total = term if total is None else combine(total, term)
    return total.reshape(len(total), -1)


#: Blocks read per state in the first round (doubling in each later round).
FIRST_ROUND_BLOCKS = 4


class _Best:
    """Per state the best cell so far: smallest distance, then sum of gaps, then flat index."""

    def __init__(self, b: int):
        self.total = np.full(b, np.inf)
        self.gaps = np.full(b, np.inf)
        self.flat = np.full(b, -1, dtype=np.int64)

    def update(self, row, total, gaps, flat) -> None:
        """Offer cells (one per entry, several per state allowed) to the states ``row``."""
        if not len(row):
            return
        order = np.lexsort((flat, gaps, total, row))
        row, total, gaps, flat = row[order], total[order], gaps[order], flat[order]
        first = np.r_[True, row[1:] != row[:-1]]
        row, total, gaps, flat = row[first], total[first], gaps[first], flat[first]
        t, g, f = self.total[row], self.gaps[row], self.flat[row]
        tied = (total == t) & ((gaps < g) | ((gaps == g) & ((flat < f) | (f < 0))))
        better = (total < t) | tied
        row = row[better]
        self.total[row], self.gaps[row], self.flat[row] = total[better], gaps[better], flat[better]

    def cell(self, shape) -> np.ndarray:
        out = np.full((len(self.flat), len(shape)), -1, dtype=np.int64)
        found = self.flat >= 0
        out[found] = np.stack(np.unravel_index(self.flat[found], tuple(shape)), axis=1)
        return out
