"""Branch and bound over boxes of cells: certificates that do not enumerate the ball.

For a state ``s`` with action ``a`` the certificate is the distance to the nearest cell whose
action differs (:mod:`sarob_audit.certify.certificate`). With ``D_i[j]`` the weighted distance
from ``s_i`` to the ``j``-th interval of dimension ``i`` (smallest at the state's own index
``k_i``, growing outwards), every cell of a box ``[lo, hi]`` of indices lies at distance at least

    LB(box) = || (D_i[clamp(k_i, lo_i, hi_i)])_i ||_p

which is the distance of the box's own cell nearest to ``s`` (computed with the same floats, in
the same dimension order, as a cell's distance everywhere else). Each state's search first
evaluates the nearest ``seed_cells`` cells in order of distance (the local strategy's outward
search): if a differing cell is among them, that is the exact answer. Otherwise every cell nearer
than the radius it reached is known. Then, in one batch, the bounds are asked about the boxes of
cells around the state at up to ``ball_levels`` radii ``t`` (per dimension the indices whose own
contribution is at most ``t``: a box holding every cell within ``t``); the largest box proved
pushes the known radius out to its ``t``. A witness is looked for next: cells of those boxes
are sampled, nearest radii first, and the nearest differing one is moved index by index towards
the state while it still differs (every cell kept is evaluated). The branch and bound then keeps
a queue of boxes ordered by ``LB``, starting from the whole grid (boxes wholly inside the known
radius are dropped), and takes them in rounds:

* a box of at most ``leaf_cells`` cells is enumerated: its cells are evaluated exactly and each
  differing one is a candidate;
* a larger box whose bounds (:class:`~sarob_audit.bounds.cells.PolicyBounds`) prove that every
  cell has action ``a`` (within ``tau``) is discharged whole;
* any other box is split across the dimension whose width costs its bounds most (CROWN: the
  sum over the rows not yet proved of ``|A_i| width_i``, with ``A`` the coefficients of the
  linear lower bound; IBP: the widest dimension), in the middle or at the ball's edges (below).

The rounds work inside a target radius ``r`` that grows by a quarter (or to the nearest box
left) whenever every box within it is resolved. The *ball's edges* in dimension ``i`` are the
first and last index ``j`` with ``power(D_i[j]) <= min(r, d)``, ``d`` the best candidate's
distance (a cell outside them is farther than that whatever its other indices). A box that is
not proved whole is split across its costliest dimension at those edges where it reaches past
them, so that the parts to be proved hug the ball that matters instead of reaching to the edge
of the grid; boxes are cut to the edges for ``d`` as soon as they are taken (beyond ``d`` no cell
matters), and a box small enough to enumerate is cut to the edges for ``r``, its other parts
queued again.

Ties are settled as in the table search: the smallest distance, then the smallest sum of
per-dimension gaps, then the first cell in C order. A box's key ``(LB, gap sum of its nearest
cell, index of its lowest corner)`` is a lexicographic lower bound of that triple for every
cell in it (each part is monotone in every index), so once the smallest key left exceeds the
best candidate's triple, that candidate is the exact nearest differing cell, and the same cell
as the table search's: every cell closer, or as close and earlier in the order, has been proved
or evaluated. The nearest cell of every bounded box is evaluated too (a probe), which finds a
candidate early and keeps later rounds to the boxes that can still matter.

When a budget (cells evaluated, boxes bounded, seconds) runs out first, the result is a
certified interval: ``radius = min(max(smallest LB left, known radius), best distance)`` is
sound (every cell closer has action ``a``), ``upper`` is the best candidate's distance (``inf`` if none) and
``exact`` is false.

>>> from sarob_audit.core.grid import Grid
>>> from sarob_audit.core.policy import AbstractPolicy
>>> from sarob_audit.core.threat import ThreatModel
>>> pol = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.125), (8,), 2, seed=0)
>>> out = box_search(pol, [[0.3, 0.6]], ThreatModel.build(pol.grid, "inf"))
>>> bool(out.exact[0]), bool(out.radius[0] <= out.upper[0])
(True, True)
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass, field, fields

import numpy as np

from sarob_audit.bounds.cells import PolicyBounds
from sarob_audit.bounds.propagate import Relaxation
from sarob_audit.certify.search import axis_distances, nearest_differing
from sarob_audit.certify.strategy import DEFAULT_BOX_BUDGET, DEFAULT_CELL_BUDGET
from sarob_audit.certify.sweep import threads_for
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError


@dataclass(frozen=True)
class SearchBudget:
    """When a state's search settles for a certified interval instead of the exact value."""

    cells: int = DEFAULT_CELL_BUDGET
    """Most cells evaluated exactly."""
    boxes: int = DEFAULT_BOX_BUDGET
    """Most boxes bounded."""
    seconds: float = float("inf")
    """Most wall-clock seconds (checked between rounds)."""

    def __post_init__(self) -> None:
        for name in ("cells", "boxes"):
            value = getattr(self, name)
            if not float(value) >= 1 or int(value) != value:
                raise ConfigError(f"the {name} budget must be a whole number >= 1, got {value}")
            object.__setattr__(self, name, int(value))
        if not float(self.seconds) > 0:
            raise ConfigError(f"the seconds budget must be positive, got {self.seconds}")


@dataclass(frozen=True)
class SearchOptions:
    """How the branch and bound runs."""

    budget: SearchBudget = field(default_factory=SearchBudget)
    """Per-state budgets."""
    relaxation: Relaxation = Relaxation.CROWN
    """Bounds used to discharge boxes."""
    leaf_cells: int = 16
    """Boxes with at most this many cells are enumerated instead of bounded."""
    round_boxes: int = 256
    """Most boxes taken from the queue per round (bounded in one batch)."""
    seed_cells: int = 8192
    """Cells first evaluated in order of distance (the local strategy's search); the branch and
    bound only runs when the nearest differing cell is farther out."""
    ball_levels: int = 64
    """Radii at which the box of cells around the state is bounded in one batch before the
    branch and bound starts (:meth:`_StateSearch.seed_by_bounds`); 0 for none."""
    witness_samples: int = 256
    """Cells drawn per radius when sampling for a witness before the branch and bound
    (:meth:`_StateSearch.sample_witness`): a verified witness early cuts every box to its
    distance, and gives the upper bound of a search a budget stops; 0 for none."""
    seed: int = 0
    """Seed of those draws (the same for every state)."""

    def __post_init__(self) -> None:
        if (
            self.leaf_cells < 1
            or self.round_boxes < 1
            or min(self.seed_cells, self.ball_levels) < 0
        ):
            raise ConfigError(
                "leaf_cells and round_boxes must be at least 1; seed_cells, ball_levels and "
                "witness_samples at least 0"
            )


@dataclass(frozen=True)
class BoxSearchResult:
    """Per state, what the branch and bound established (radii in the threat model's norm)."""

    radius: np.ndarray
    """``(B,)`` sound lower bound of the certificate; the exact value where ``exact``."""
    upper: np.ndarray
    """``(B,)`` distance of the nearest verified differing cell found (``inf`` if none)."""
    exact: np.ndarray
    """``(B,)`` whether ``radius`` is the certificate (the search finished)."""
    cell: np.ndarray
    """``(B, n)`` index of that nearest differing cell; -1 where none was found."""
    evaluated: np.ndarray
    """``(B,)`` cells evaluated exactly."""
    boxes: np.ndarray
    """``(B,)`` boxes bounded."""

    @staticmethod
    def gather(parts: list[BoxSearchResult], n_dims: int) -> BoxSearchResult:
        """Results of consecutive batches, in order, as one."""
        if not parts:
            empty = np.zeros(0, dtype=np.int64)
            return BoxSearchResult(
                np.empty(0),
                np.empty(0),
                np.zeros(0, bool),
                np.empty((0, n_dims), np.int64),
                empty,
                empty,
            )
        return BoxSearchResult(
            *(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(BoxSearchResult))
        )


class _Best:
    """The best candidate so far: smallest total, then gap sum, then first in C order.

    C order of cells is the lexicographic order of their index tuples, which (unlike a flat cell
    number) needs no 64-bit product of the grid's shape: 16^27 cells do not fit one.
    """

    def __init__(self) -> None:
        self.key: tuple = (np.inf, np.inf, ())
        self.cell: np.ndarray | None = None

    def offer(self, total: np.ndarray, gaps: np.ndarray, cells: np.ndarray) -> None:
        if not len(total):
            return
        i = int(np.lexsort((*cells.T[::-1], gaps, total))[0])
        key = (float(total[i]), float(gaps[i]), tuple(int(v) for v in cells[i]))
        if self.cell is None or key < self.key:
            self.key, self.cell = key, cells[i].copy()

    @property
    def total(self) -> float:
        return self.key[0]


class _StateSearch:
    """One state's queue of boxes and best candidate."""

    def __init__(self, bounds: PolicyBounds, threat: ThreatModel, spec, state, action, options):
        self.bounds, self.grid, self.spec = bounds, bounds.grid, spec
        self.norm, self.options = threat.norm, options
        self.action = np.asarray(action)
        self.dists = axis_distances(self.grid, state, threat.w)  # n x (K_i,)
        self.powers = [self.norm.power(d) for d in self.dists]
        self.k = self.grid.cell_index(state)[0]  # (n,)
        self.shape = np.asarray(self.grid.shape)
        self.best = _Best()
        self.evaluated = self.n_boxes = 0
        self._seq = itertools.count()
        self.queue: list = []
        self.seeded = -np.inf  # power-space distance below which every cell is known same
        positive = np.concatenate([d[d > 0] for d in self.dists])
        step = float(positive.min()) if positive.size else np.inf
        self.target = float(self.norm.power(step))  # the ball the rounds work in (power space)
        zero = np.zeros(self.grid.n, dtype=np.int64)
        self._push(zero[None], self.shape[None] - 1)

    def seed(self, cell_actions, cells: int) -> None:
        """Evaluate cells outwards in order of distance, at most ``cells`` of them.

        If the nearest differing cell is among them it is the answer (the outward search is
        exact); the cells of its last round include every cell as near, so ties are settled
        here with the same rule as everywhere. Otherwise every cell nearer than the radius the
        search reached has the state's action, and boxes wholly inside it are never queued.
        """
        last: dict = {}

        def differs(idx):
            acts = cell_actions(idx)
            last["cells"] = idx
            last["hit"] = self.spec.differs(acts, np.broadcast_to(self.action, acts.shape))
            return last["hit"]

        out = nearest_differing(self.dists, self.norm, differs, budget=cells, min_batch=64)
        self.evaluated += out.evaluated
        if out.exact:
            if out.cell is not None:
                hit = last["cells"][last["hit"]]
                self.best.offer(self._total(hit), self._gaps(hit), hit)
            self.queue = []
        else:
            # Cells nearer than the reached radius are known; a hair below it, in power space.
            self.seeded = float(self.norm.power(out.radius)) * (1 - 2.0**-40)
            self.target = max(self.target, float(self.norm.power(out.radius * 1.25)))

    def seed_by_bounds(self, cell_actions, most: int) -> None:
        """Bound the boxes of cells around the state at up to ``most`` radii, in one batch.

        The cells whose own contribution ``power(D_i[j])`` is at most ``t`` in every dimension
        form a box of indices, and it holds every cell at distance ``<= t`` in power space (each
        contribution is at most the combined one). The largest ``t`` whose box the bounds prove
        becomes the seeded radius: every cell nearer has the state's action, so no box inside it
        is ever queued. Each box not proved is probed at the corner where the linear lower bound
        of its weakest margin is smallest (discrete actions), which finds verified witnesses,
        hence an upper bound, far out in one step.
        """
        levels = np.unique(np.concatenate(self.powers))
        levels = levels[(levels > max(self.seeded, 0.0)) & np.isfinite(levels)]
        if not len(levels):
            return
        if len(levels) > most:  # evenly spread over the index of the levels
            levels = levels[np.unique(np.linspace(0, len(levels) - 1, most).round().astype(int))]
        lo = np.stack([[np.flatnonzero(p <= t)[0] for p in self.powers] for t in levels])
        hi = np.stack([[np.flatnonzero(p <= t)[-1] for p in self.powers] for t in levels])
        self.n_boxes += len(levels)
        reference = np.broadcast_to(self.action, (len(lo), *self.action.shape))
        proof = self.bounds.proof(lo, hi, reference, self.options.relaxation)
        if proof.proved.any():
            self.seeded = max(self.seeded, float(levels[proof.proved].max()))
        open_ = ~proof.proved
        if proof.upper_corner is not None and open_.any():
            corner = np.where(proof.upper_corner[open_], hi[open_], lo[open_])
            self.enumerate(np.unique(corner, axis=0), np.unique(corner, axis=0), cell_actions)
        nearest = float(self.norm.power(self.norm.root(max(self.seeded, 0.0)) * 1.25))
        self.target = max(self.target, nearest)

    def sample_witness(self, cell_actions, per_level: int, most: int, seed: int) -> None:
        """Look for a differing cell by sampling the boxes around the state, nearest first.

        At each radius ``t`` above the seeded one (ascending, eight at a time), ``per_level``
        cells of the box of indices within ``t`` are drawn: each index at the box's lower end,
        its upper end or uniformly in between, with equal odds (a network's extremes over a box
        lie at its corners when it is close to linear). Stops at the first batch that meets a
        differing cell, or after ``most`` cells. The draws come from a generator seeded with
        ``seed``, the same for every state, so results do not depend on how states are
        sharded.
        """
        rng = np.random.default_rng(seed)
        levels = np.unique(np.concatenate(self.powers))
        levels = levels[(levels > max(self.seeded, 0.0)) & (levels < self.best.total)]
        spent = 0
        for start in range(0, len(levels), 8):
            chunk = levels[start : start + 8]
            if spent >= most or not len(chunk) or chunk[0] >= self.best.total:
                return
            lo = np.stack([[np.flatnonzero(p <= t)[0] for p in self.powers] for t in chunk])
            hi = np.stack([[np.flatnonzero(p <= t)[-1] for p in self.powers] for t in chunk])
            lo, hi = np.repeat(lo, per_level, axis=0), np.repeat(hi, per_level, axis=0)
            lo, hi = lo[: most - spent], hi[: most - spent]  # the nearest radii first
            pick = rng.integers(0, 3, lo.shape)
            inside = lo + np.floor(rng.random(lo.shape) * (hi - lo + 1)).astype(np.int64)
            cells = np.unique(np.where(pick == 0, lo, np.where(pick == 1, hi, inside)), axis=0)
            spent += len(cells)
            before = self.best.key
            self.enumerate(cells, cells, cell_actions)
            if self.best.key < before:
                return

    def refine_witness(self, cell_actions, most: int, steps: int = 32, rounds: int = 64) -> None:
        """Move the best candidate towards the state while its action still differs.

        First along the ray of indices from the state's cell to it (``steps`` cells evaluated in
        one batch, the nearest differing one kept), then one index at a time: each round
        evaluates, in one batch, the candidate with one dimension's index moved a step towards
        the state's (and with every dimension of the largest contribution moved), and keeps the
        best differing one, until no move helps, ``rounds`` are spent or ``most`` cells are
        evaluated. Every cell kept is evaluated, so the upper bound stays a verified witness's
        distance.
        """
        if self.best.cell is None or most < steps:
            return
        stop = self.evaluated + most
        ray = np.linspace(0.0, 1.0, steps + 1)[1:-1, None]  # (steps - 1, 1)
        cells = self.k + np.trunc(ray * (self.best.cell - self.k)).astype(np.int64)
        self.enumerate(np.unique(cells, axis=0), np.unique(cells, axis=0), cell_actions)
        for _ in range(rounds):
            if self.evaluated + self.grid.n + 1 > stop:
                return
            cell, key = self.best.cell, self.best.key
            step = np.sign(self.k - cell)  # (n,) towards the state's cell
            moves = np.flatnonzero(step)
            if not len(moves):
                return
            tries = np.repeat(cell[None], len(moves) + 1, axis=0)
            tries[np.arange(len(moves)), moves] += step[moves]
            contrib = np.array([self.powers[i][cell[i]] for i in range(self.grid.n)])
            top = contrib == contrib.max()
            tries[-1, top] += step[top]
            self.enumerate(tries, tries, cell_actions)
            if self.best.key >= key:
                return

    # ---------------------------------------------------------------- distances
    def _total(self, cells: np.ndarray) -> np.ndarray:
        """Distance in power space of cells ``(M, n)``, folded in dimension order."""
        total = self.powers[0][cells[:, 0]]
        for i in range(1, self.grid.n):
            total = self.norm.combine(total, self.powers[i][cells[:, i]])
        return total

    def _gaps(self, cells: np.ndarray) -> np.ndarray:
        gaps = self.dists[0][cells[:, 0]]
        for i in range(1, self.grid.n):
            gaps = gaps + self.dists[i][cells[:, i]]
        return gaps

    def dists_at(self, idx: np.ndarray) -> np.ndarray:
        """``D_i[idx_i]`` per dimension of indices ``(M, n)``."""
        return np.stack([d[idx[:, i]] for i, d in enumerate(self.dists)], axis=1)

    def _push(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Queue boxes under their key, a lower bound of every cell's ``(total, gaps, index)``."""
        far = np.where(self.dists_at(lo) >= self.dists_at(hi), lo, hi)  # each box's farthest cell
        keep = self._total(far) >= self.seeded  # boxes wholly inside the seeded ball are done
        lo, hi = lo[keep], hi[keep]
        near = np.clip(self.k, lo, hi)  # each box's cell nearest to the state
        for lb, gap, a, b in zip(self._total(near), self._gaps(near), lo, hi):
            corner = tuple(int(v) for v in a)
            heapq.heappush(self.queue, (float(lb), float(gap), corner, next(self._seq), a, b))

    # ------------------------------------------------------------------- rounds
    @property
    def finished(self) -> bool:
        return not self.queue or self.queue[0][:3] > self.best.key

    def take(self, most: int) -> list:
        """Up to ``most`` boxes with the smallest keys, none whose key passes the best one and
        none beyond the target radius."""
        out = []
        while (
            self.queue
            and len(out) < most
            and self.queue[0][:3] <= self.best.key
            and self.queue[0][0] <= self.target
        ):
            out.append(heapq.heappop(self.queue))
        return out

    def cut(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Boxes ``(M, n)`` cut to the ball that matters now.

        Per dimension only the indices whose own contribution is within ``limit`` (the target
        radius or the best distance, whichever is smaller) are kept: a cell beyond them in any
        dimension is farther than ``limit``.
        """
        limit = min(self.target, self.best.total)
        if not np.isfinite(limit):
            return lo, hi
        near = [np.flatnonzero(p <= limit) for p in self.powers]  # contiguous around k_i
        w_lo = np.array([w[0] for w in near])
        w_hi = np.array([w[-1] for w in near])
        return np.maximum(lo, w_lo), np.minimum(hi, w_hi)

    @property
    def rest_matters(self) -> bool:
        """Whether cells cut off by :meth:`cut` may still matter (the target is below the best
        distance); beyond the best distance they never do."""
        return self.target < self.best.total

    def queue_rest(self, lo, hi, cut_lo, cut_hi) -> None:
        """Queue ``[lo, hi]`` minus ``[cut_lo, cut_hi]`` (up to two disjoint boxes a dimension)."""
        pieces_lo, pieces_hi = [], []
        cur_lo, cur_hi = lo.copy(), hi.copy()
        for i in range(self.grid.n):
            below, above = lo[:, i] < cut_lo[:, i], hi[:, i] > cut_hi[:, i]
            for mask, a, b in (
                (below, lo[:, i], cut_lo[:, i] - 1),
                (above, cut_hi[:, i] + 1, hi[:, i]),
            ):
                if mask.any():
                    plo, phi = cur_lo[mask].copy(), cur_hi[mask].copy()
                    plo[:, i], phi[:, i] = a[mask], b[mask]
                    pieces_lo.append(plo)
                    pieces_hi.append(phi)
            cur_lo[:, i], cur_hi[:, i] = cut_lo[:, i], cut_hi[:, i]
        if pieces_lo:
            self._push(np.concatenate(pieces_lo), np.concatenate(pieces_hi))

    def grow(self) -> None:
        """Widen the target radius past the nearest box left (by a quarter at least)."""
        nearest = self.norm.root(self.queue[0][0]) if self.queue else np.inf
        self.target = float(self.norm.power(max(self.norm.root(self.target) * 1.25, nearest)))

    def put_back(self, taken: list) -> None:
        for item in taken:
            heapq.heappush(self.queue, item)

    def enumerate(self, lo: np.ndarray, hi: np.ndarray, cell_actions) -> None:
        """Evaluate every cell of small boxes ``(M, n)`` exactly; offer the differing ones."""
        if not len(lo):
            return
        single = (lo == hi).all(axis=1)
        cells = np.concatenate(
            [lo[single], *(_cells_of(a, b) for a, b in zip(lo[~single], hi[~single]))]
        )
        self.evaluated += len(cells)
        acts = cell_actions(cells)
        differ = self.spec.differs(acts, np.broadcast_to(self.action, acts.shape))
        cells = cells[differ]
        self.best.offer(self._total(cells), self._gaps(cells), cells)

    def bound(self, lo, hi, cut_lo, cut_hi, cell_actions) -> None:
        """Probe each box's nearest cell, discharge the boxes the bounds prove, split the rest.

        The probe finds a candidate early (the nearest cell of a box is the first candidate the
        box could give), which keeps later rounds to the boxes that can still matter; a box the
        bounds do not prove is probed again at the corner where
        the linear lower bound of its weakest margin is smallest, the likeliest place of a
        differing cell, so that a witness, hence a finite upper bound, turns up. A box is
        bounded whole, since one that reaches past the target radius may still be proved at
        once. If it is not, it is split across the dimension whose width costs its bounds most:
        at the edges of the ball where the box reaches past them in that dimension (up to three
        parts), else in the middle.
        """
        near = np.clip(self.k, lo, hi)
        unknown = self._total(near) >= self.seeded
        self.enumerate(near[unknown], near[unknown], cell_actions)
        self.n_boxes += len(lo)
        reference = np.broadcast_to(self.action, (len(lo), *self.action.shape))
        proof = self.bounds.proof(lo, hi, reference, self.options.relaxation)
        open_ = ~proof.proved
        lo, hi, cut_lo, cut_hi = lo[open_], hi[open_], cut_lo[open_], cut_hi[open_]
        if not len(lo):
            return
        if proof.upper_corner is not None:  # a second probe, where the bound is weakest
            corner = np.where(proof.upper_corner[open_], hi, lo)
            self.enumerate(corner, corner, cell_actions)
        cost = np.where(hi > lo, proof.cost[open_], -1.0)  # one index cannot be split
        dim = cost.argmax(axis=1)
        rows = np.arange(len(lo))
        a, b = lo[rows, dim], hi[rows, dim]
        ca, cb = cut_lo[rows, dim], cut_hi[rows, dim]
        # Split at the ball's edge where the box reaches past it in that dimension, else halve.
        beyond = (a < ca) | (b > cb)
        pieces = []
        for first, last in (
            (a, np.where(beyond, ca - 1, (a + b) // 2)),
            (np.where(beyond, ca, (a + b) // 2 + 1), np.where(beyond, cb, b)),
            (np.where(beyond, cb + 1, b + 1), b),
        ):
            keep = first <= last
            plo, phi = lo[keep].copy(), hi[keep].copy()
            at = np.arange(len(plo))
            plo[at, dim[keep]] = first[keep]
            phi[at, dim[keep]] = last[keep]
            pieces.append((plo, phi))
        self._push(np.concatenate([p[0] for p in pieces]), np.concatenate([p[1] for p in pieces]))

    def lower_bound(self) -> float:
        """Power-space distance below which every cell is resolved.

        A cell nearer than both the nearest box left and the best candidate is resolved (proved,
        evaluated, or cut off beyond the best candidate), and so is every cell inside the seeded
        radius, even where a queued box reaches inside it.
        """
        left = self.queue[0][0] if self.queue else np.inf
        return min(max(left, self.seeded), self.best.total)


def _cells_of(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Every cell index of one box, ``(C, n)``, in C order."""
    axes = [np.arange(a, b + 1) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(lo))


def _search(search: _StateSearch, cell_actions, options: SearchOptions) -> None:
    """Run one state's rounds until it finishes or a budget runs out."""
    budget, t0 = options.budget, time.perf_counter()

    def going() -> bool:  # the seconds budget covers every phase of the search
        return not search.finished and time.perf_counter() - t0 <= budget.seconds

    if options.seed_cells:
        search.seed(cell_actions, min(options.seed_cells, budget.cells))
    if options.ball_levels and going():
        search.seed_by_bounds(cell_actions, min(options.ball_levels, budget.boxes))
    left = (budget.cells - search.evaluated) // 4  # a share of the cells left for witnesses
    if options.witness_samples and left > 0 and going():
        most = min(options.witness_samples * max(options.ball_levels, 8), left)
        search.sample_witness(cell_actions, options.witness_samples, most, options.seed)
    if going():
        search.refine_witness(cell_actions, (budget.cells - search.evaluated) // 4)
    most = 8
    while not search.finished:
        taken = search.take(most)
        if not taken:  # everything within the target radius is resolved
            search.grow()
            continue
        lo, hi = np.stack([t[-2] for t in taken]), np.stack([t[-1] for t in taken])
        cut_lo, cut_hi = search.cut(lo, hi)
        if not search.rest_matters:  # past the best distance nothing is lost by cutting
            lo, hi = cut_lo, cut_hi
        size = np.prod((cut_hi - cut_lo + 1).astype(np.float64), axis=1)  # cells per cut box
        small = size <= options.leaf_cells
        over_cells = search.evaluated + int(size[small].sum() + (~small).sum()) > budget.cells
        over_boxes = search.n_boxes + int((~small).sum()) > budget.boxes
        if over_cells or over_boxes or time.perf_counter() - t0 > budget.seconds:
            search.put_back(taken)
            return
        if small.any():
            if search.rest_matters:
                search.queue_rest(lo[small], hi[small], cut_lo[small], cut_hi[small])
            search.enumerate(cut_lo[small], cut_hi[small], cell_actions)
        big = ~small
        if big.any():
            search.bound(lo[big], hi[big], cut_lo[big], cut_hi[big], cell_actions)
        most = min(2 * most, options.round_boxes)


def box_search(
    policy: AbstractPolicy,
    states,
    threat: ThreatModel | None = None,
    options: SearchOptions | None = None,
) -> BoxSearchResult:
    """Branch-and-bound certificates of ``states`` (see the module docstring).

    ``threat`` defaults to l_inf with unit weights and the policy's own ``tau``. Raises
    :class:`~sarob_audit.errors.BoundsError` for a network the bounds do not support.
    """
    options = options or SearchOptions()
    grid = policy.grid
    threat = threat or ThreatModel.build(grid, "inf", None, policy.action.tau)
    spec = policy.action.with_tau(threat.tau)
    bounds = PolicyBounds(policy)
    s = grid.check_states(states)

    def cell_actions(idx):
        with threads_for(len(idx)):
            return policy.cell_actions(idx)

    actions = cell_actions(grid.cell_index(s))
    with threads_for(0):
        found = [
            search_state(bounds, threat, spec, s[k], actions[k], options, cell_actions)
            for k in range(len(s))
        ]
    return BoxSearchResult.gather(found, grid.n)


def search_state(
    bounds: PolicyBounds, threat: ThreatModel, spec, state, action, options, cell_actions
) -> BoxSearchResult:
    """One state's branch and bound ``(n,)`` with its action, as a one-row result.

    ``cell_actions(idx)`` evaluates cells ``(M, n)`` exactly; ``spec`` compares actions (the
    threat model's ``tau`` for continuous ones).
    """
    search = _StateSearch(bounds, threat, spec, state, action, options)
    _search(search, cell_actions, options)
    cell = np.full((1, bounds.grid.n), -1, dtype=np.int64)
    if search.best.cell is not None:
        cell[0] = search.best.cell
    return BoxSearchResult(
        radius=np.array([threat.norm.root(search.lower_bound())]),
        upper=np.array([threat.norm.root(search.best.total)]),
        exact=np.array([search.finished]),
        cell=cell,
        evaluated=np.array([search.evaluated], dtype=np.int64),
        boxes=np.array([search.n_boxes], dtype=np.int64),
    )
