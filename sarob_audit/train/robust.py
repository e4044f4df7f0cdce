"""The certificate-guided robust term that every trainer adds to its own loss.

The paper trains on (its Eq. 5)

    LOSS = k * L_nominal + (1 - k) * L_robust,        L_robust = m / sum_i eps_bar(s_i)   (Eq. 6)

over a batch of ``m`` states. ``k = 1`` is nominal training. **Eq. 6 cannot be trained on
directly**: ``eps_bar(s)`` is the distance from ``s`` to the nearest cell whose action differs,
and it only changes when some cell's action flips. As a function of the network weights it is
piecewise constant, so its gradient is zero almost everywhere. This module therefore

* computes Eq. 6 exactly (:func:`eq6_loss`, from :func:`sarob_audit.certify.certify`) so that
  trainers can *log* it, and
* trains on a differentiable surrogate that raises the same certificates.

The surrogate. For a batch state ``s`` with action ``a``, let ``N(s)`` be the cells whose action
differs from ``a`` and that lie closer than a target radius ``r``::

    N(s) = { c : action(c) != a  and  dist_p(s, region(c)) < r }

The nearest of them is the witness cell that sets ``eps_bar(s)``, so ``N(s)`` is empty exactly
when ``eps_bar(s) >= r``. Up to ``cells_per_state`` of the nearest cells of ``N(s)`` receive a
loss that makes them agree with ``a``:

* discrete actions (Q values or logits ``z``): a hinge on the margin of ``a``::

      l(c) = max(0, margin - (z_a(c) - max_{b != a} z_b(c)))

* continuous actions: the squared action distance to the state's own (detached) action::

      l(c) = || mu(c) - mu(cell(s)) ||_2^2

and ``L_surrogate = sum over pairs l(c) / m``. Once every cell within ``r`` of every batch state
agrees with it, the surrogate is zero and every batch certificate is at least ``r``.

Finding ``N(s)`` is cheap: a cell within ``r`` of ``s`` is within ``r`` in every coordinate, so
it lies in a fixed box of index offsets around the state's cell (the *stencil*, at most
``floor(r w_i / g_i) + 1`` cells either side in dimension ``i``). Its actions come from an
action table that :class:`CertificateGuide` re-sweeps every ``table_every`` training rounds,
or, on grids too large to sweep, from one batched forward pass over the stencil. Distances are exact, so the witness found this way is
the true nearest differing cell of the table in use.

>>> import torch
>>> from sarob_audit.core.policy import ActionSpec
>>> q = torch.tensor([[1.0, 0.9, 0.0]], requires_grad=True)  # a cell that prefers action 0
>>> float(robust_loss(q, torch.tensor([1]), ActionSpec.discrete(3), margin=0.2, n_states=1).detach())
0.30000001192092896
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from sarob_audit.backends import Executor, LocalExecutor
from sarob_audit.certify.certificate import Strategy, certify
from sarob_audit.certify.norms import axis_gap
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.certify.sweep import ActionTable, sweep
from sarob_audit.core.policy import AbstractPolicy, ActionSpec
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError
from sarob_audit.train.settings import RobustConfig

#: Grids up to this many cells are swept into an action table; larger ones use live stencils.
TABLE_LIMIT = 200_000

#: Most stencil cells per state before a target radius is refused as too large.
MAX_STENCIL = 4096

#: Grids that do not sweep log the certificates of this many batch states ...
LOGGED_STATES = 16
#: ... each from a local search of at most this many cells.
LOGGED_CELL_BUDGET = 5_000


@dataclass(frozen=True)
class RobustTargets:
    """Pairs (batch state, nearby differing cell) that the surrogate acts on."""

    rows: np.ndarray
    """``(M,)`` int64: the batch row of each pair."""
    cells: np.ndarray
    """``(M, n)`` int64: the differing cell of each pair."""
    distance: np.ndarray
    """``(M,)`` float64: weighted distance from the state to that cell's region."""
    nearest: np.ndarray
    """``(B,)`` float64: ``eps_bar`` of each batch state if below the target radius, else inf."""
    state_actions: np.ndarray
    """``(M,)`` or ``(M, m)``: the action of each pair's state (from the same table snapshot)."""
    n_states: int
    """Number of batch states ``B`` (the surrogate's normaliser)."""

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def fraction_below_target(self) -> float:
        """Share of batch states whose certificate is still below the target radius."""
        return float(np.isfinite(self.nearest).mean()) if self.n_states else 0.0


@dataclass(frozen=True)
class PairBlock:
    """The pairs of one training batch, as tensors (see :meth:`CertificateGuide.blocks`)."""

    x: torch.Tensor
    """``(M, 2n)`` layer features of the differing cells."""
    state_actions: torch.Tensor
    """``(M,)`` or ``(M, m)``: the action of each pair's state."""
    rows: torch.Tensor
    """``(M,)`` int64: each pair's row in the batch."""

    def __len__(self) -> int:
        return self.x.shape[0]


class CertificateGuide:
    """Finds each batch state's nearby differing cells for the robust surrogate.

    The *stencil* is the box of index offsets ``o`` with ``|o_i| <= floor(r w_i / g_i) + 1``:
    every cell closer than ``r`` to a state lies at such an offset from the state's cell. After
    each table refresh the guide lists, for every cell ``c``, the stencil positions whose cell
    ``c + o`` exists and has an action other than ``c``'s own. A batch query then only gathers
    those short lists and measures the exact distance from each state to each listed cell,
    which costs a fixed handful of vectorised operations whatever the grid size. The action a
    state is compared with is its cell's action in the same table, so "differs" is judged
    against one consistent snapshot of the policy.

    Grids larger than :data:`TABLE_LIMIT` are not swept: there the distance from each state to
    each stencil cell is computed first, and the actions of the states' own cells and of the
    stencil cells closer than the radius come from one batched forward pass per query. Where
    the box stencil would exceed :data:`MAX_STENCIL` cells (an 11-D grid has ``3^11`` even at
    reach 1), such grids use the *axis stencil*: the cells ``k e_i``, ``1 <= |k| <= reach_i``,
    along each axis. Its pairs are real differing cells within the radius, but cells off the
    axes are not examined, so there a zero surrogate no longer proves that every batch
    certificate reaches the radius (:attr:`axis_only` says which stencil is in use).

    Args:
        policy: the policy being trained (its network is read, never modified).
        config: the robust settings.
        executor: where the table's sweep and the logged certificates run (default: here).
    """

    def __init__(
        self, policy: AbstractPolicy, config: RobustConfig, *, executor: Executor | None = None
    ) -> None:
        self.policy = policy
        self.config = config.validate()
        self.executor = executor or LocalExecutor()
        grid = policy.grid
        self.threat = ThreatModel.for_policy(policy, config.norm, config.weights)
        self.norm, self.weights = self.threat.norm, self.threat.w
        g = grid.granularity_array
        reach = np.floor(config.target_radius * self.weights / g).astype(np.int64) + 1
        reach = np.minimum(reach, np.asarray(grid.shape) - 1)  # (n,)
        size = int(np.prod(2 * reach + 1))
        self.uses_table = grid.n_cells <= TABLE_LIMIT
        self.axis_only = size > MAX_STENCIL and not self.uses_table
        if size > MAX_STENCIL and not self.axis_only:
            raise ConfigError(
                f"target radius {config.target_radius} spans {size} cells around each state "
                f"(limit {MAX_STENCIL}): use a smaller target radius or a coarser granularity"
            )
        if self.axis_only:
            # High-dimensional grids (11-D Hopper: 3^11 box cells even at reach 1): only the
            # cells along each axis, o = k e_i with 1 <= |k| <= reach_i, after the own cell.
            rows = [np.zeros(grid.n, dtype=np.int64)]
            for i, r in enumerate(reach):
                for k in (*range(-int(r), 0), *range(1, int(r) + 1)):
                    o = np.zeros(grid.n, dtype=np.int64)
                    o[i] = k
                    rows.append(o)
            self.offsets = np.stack(rows)  # (S, n), the own cell first
            self._centre = 0
        else:
            axes = np.meshgrid(*[np.arange(-r, r + 1) for r in reach], indexing="ij")
            self.offsets = np.stack([a.reshape(-1) for a in axes], axis=1)  # (S, n)
            self._centre = len(self.offsets) // 2
        # Per dimension, measured from the state's own cell in weighted units, the cell o steps
        # away is the interval [o g / w, (o + 1) g / w), and the gap to it is the box distance's
        # axis_gap(f, lo_o, hi_o), f = (s - (L + k g)) / w (the offset inside its own cell). Only
        # the side facing the state matters: lo_o = -inf unless o > 0, hi_o = +inf unless o < 0.
        # That is exact for edge cells too (their unbounded outer side faces away from every
        # state that reaches them). Both are stored dimension-major, (n, S), so that the
        # per-query gather and the norm over dimensions run on contiguous planes.
        o = self.offsets  # (S, n)
        self._lo = np.ascontiguousarray(np.where(o > 0, o * g / self.weights, -np.inf).T)
        self._hi = np.ascontiguousarray(np.where(o < 0, (o + 1) * g / self.weights, np.inf).T)
        self._strides = np.array([int(np.prod(grid.shape[i + 1 :])) for i in range(grid.n)])
        self.table: ActionTable | None = None
        self._lists: np.ndarray | None = None  # (N, C) stencil positions, -1 padded
        self._counts: np.ndarray | None = None  # (N,) entries per list
        self._updates = 0

    @property
    def stencil_size(self) -> int:
        """Number of index offsets examined around each state."""
        return len(self.offsets)

    # ------------------------------------------------------------------ table
    def _neighbours(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat ids ``(B, S)`` of the stencil cells around ``cells`` and whether each exists."""
        j = cells[:, None, :] + self.offsets[None, :, :]  # (B, S, n)
        shape = np.asarray(self.policy.grid.shape)
        inside = ((j >= 0) & (j < shape)).all(axis=2)  # (B, S)
        return np.clip(j, 0, shape - 1) @ self._strides, inside

    def refresh(self) -> None:
        """Re-sweep the action table and rebuild the per-cell lists (tables only)."""
        if not self.uses_table:
            return
        grid = self.policy.grid
        self.table = sweep(self.policy, executor=self.executor)
        table = self.table.actions  # grid.shape, or grid.shape + (m,)
        differs = np.zeros((*grid.shape, self.stencil_size), dtype=bool)
        for k, offset in enumerate(self.offsets):
            # Cells c with c + offset inside the grid, compared with that neighbour in one go.
            src = tuple(slice(max(0, -o), grid.shape[i] - max(0, o)) for i, o in enumerate(offset))
            dst = tuple(slice(s.start + o, s.stop + o) for s, o in zip(src, offset))
            differs[(*src, k)] = self.policy.action.differs(table[dst], table[src])
        self._lists, self._counts = _pack(differs.reshape(grid.n_cells, self.stencil_size))

    def step(self) -> None:
        """Count one training round; re-sweep the table every ``table_every`` rounds."""
        if self.table is None or self._updates % self.config.table_every == 0:
            self.refresh()
        self._updates += 1

    # -------------------------------------------------------------- neighbours
    def targets(
        self, states: np.ndarray, cells: np.ndarray | None = None, radius: float | None = None
    ) -> RobustTargets:
        """The nearest differing cells within the target radius of each state.

        Args:
            states: ``(B, n)`` batch states.
            cells: their cell indices ``(B, n)`` if already known.
            radius: a radius below the configured one (during a ramp); default: the configured.
        """
        radius = (
            self.config.target_radius if radius is None else min(radius, self.config.target_radius)
        )
        grid = self.policy.grid
        s = np.asarray(states, dtype=np.float64)  # (B, n)
        cells = grid.cell_index(s) if cells is None else np.asarray(cells)
        here = cells @ self._strides  # (B,) flat cell ids
        if self.uses_table:
            if self._lists is None:
                self.refresh()
            active = np.flatnonzero(self._counts[here])  # (A,) states with a listed cell
            pos = self._lists[here[active]]  # (A, C), -1 where there is no entry
            own = self.table.flat[here]  # (B,) or (B, m)
        else:
            # No table: distances first (they need no actions), then one batched forward pass
            # over the states' own cells and only the stencil cells closer than the radius.
            _, inside = self._neighbours(cells)  # (B, S)
            frac = (s - (grid.low_array + cells * grid.granularity_array)) / self.weights
            gap = axis_gap(frac.T[:, :, None], self._lo[:, None, :], self._hi[:, None, :])
            close = inside & (self.norm.of(gap, axis=0) < radius)  # (B, S)
            close[:, self._centre] = False
            crow, ccol = np.nonzero(close)  # (K,) candidate (state, stencil position)
            b = len(s)
            acts = self.policy.cell_actions(
                np.concatenate([cells, cells[crow] + self.offsets[ccol]])
            )  # (B + K[, m])
            own = acts[:b]
            differs = self.policy.action.differs(acts[b:], own[crow])  # (K,)
            pos = np.full(close.shape, -1, dtype=np.int64)
            pos[crow[differs], ccol[differs]] = ccol[differs]
            # Only states with some differing stencil cell need distances.
            active = np.flatnonzero(pos.max(axis=1, initial=-1) >= 0)  # (A,)
            pos = pos[active]
        cells_a = cells[active]
        # Exact weighted distance from each active state to each of its listed cells. The lists
        # are padded to a common width; only the E listed entries are measured.
        entry = np.flatnonzero(pos >= 0)  # (E,) flat ids of the listed entries
        arow, col = np.divmod(entry, pos.shape[1])
        listed = pos.reshape(-1)[entry]  # (E,) stencil positions
        frac = (s[active] - (grid.low_array + cells_a * grid.granularity_array)) / self.weights
        frac = frac.T[:, arow]  # (n, E)
        lo, hi = np.take(self._lo, listed, axis=1), np.take(self._hi, listed, axis=1)
        gap = axis_gap(frac, lo, hi)  # (n, E)
        near = self.norm.of(gap, axis=0)  # (E,)
        within = near < radius
        dist = np.full(pos.shape, np.inf)  # (A, C), inf where nothing lies within the radius
        dist[arow[within], col[within]] = near[within]
        keep = min(self.config.cells_per_state, dist.shape[1])
        if 0 < keep < dist.shape[1]:
            order = np.argpartition(dist, keep - 1, axis=1)[:, :keep]  # (A, keep)
            dist, pos = np.take_along_axis(dist, order, 1), np.take_along_axis(pos, order, 1)
        nearest = np.full(len(s), np.inf)
        nearest[active] = dist.min(axis=1, initial=np.inf)
        arow, col = np.nonzero(np.isfinite(dist))
        rows = active[arow]
        return RobustTargets(
            rows=rows,
            cells=cells[rows] + self.offsets[pos[arow, col]],
            distance=dist[arow, col],
            nearest=nearest,
            state_actions=own[rows],
            n_states=len(s),
        )

    def cell_features(self, cells: np.ndarray) -> torch.Tensor:
        """Layer features ``(M, 2n)`` of cells, as the network sees them."""
        return torch.from_numpy(self.policy.grid.features(cells))

    def round_blocks(
        self, states: np.ndarray, cells: np.ndarray, radius: float, size: int
    ) -> list[PairBlock]:
        """One training round's pairs, in blocks of ``size`` batch rows.

        Counts the round (:meth:`step`, which re-sweeps the table when due), searches the
        round's ``states`` (their ``cells`` known) within ``radius`` and splits the pairs with
        :meth:`blocks`, so a trainer makes one call per round and indexes the result per update.
        """
        self.step()
        return self.blocks(self.targets(states, cells, radius), size)

    def blocks(self, pairs: RobustTargets, size: int) -> list[PairBlock]:
        """``pairs`` as training inputs, one block per ``size`` consecutive batch rows.

        Block ``j`` holds the pairs of batch rows ``j * size .. (j + 1) * size - 1`` (the last
        block may be shorter), with rows renumbered from 0. A whole round's pairs become
        tensors in one go, and each update takes views of its slice.
        """
        x = self.cell_features(pairs.cells)  # (M, 2n)
        actions = torch.from_numpy(pairs.state_actions)
        rows = torch.from_numpy(pairs.rows % size)
        n_blocks = -(-pairs.n_states // size)
        bounds = np.searchsorted(pairs.rows, np.arange(n_blocks + 1) * size).tolist()  # sorted rows
        return [
            PairBlock(x[lo:hi], actions[lo:hi], rows[lo:hi])
            for lo, hi in zip(bounds[:-1], bounds[1:])
        ]

    # ----------------------------------------------------------- certificates
    def certificates(self, states: np.ndarray) -> np.ndarray:
        """``eps_bar`` of ``states`` under the current network (for logging Eq. 6): exact from
        a fresh table where the grid sweeps; elsewhere lower bounds of the first
        :data:`LOGGED_STATES` states from the local search with :data:`LOGGED_CELL_BUDGET`
        cells each (a full search per logged state would cost more than the training)."""
        table = sweep(self.policy, executor=self.executor) if self.uses_table else None
        strategy = Strategy.GLOBAL if table is not None else Strategy.LOCAL
        options = CertifyOptions(strategy)
        if table is None:
            states = states[:LOGGED_STATES]
            options = CertifyOptions(strategy, cell_budget=LOGGED_CELL_BUDGET)
        certs = certify(
            self.policy, states, self.threat, options, table=table, executor=self.executor
        )
        return certs.radius


def _pack(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise positions of the true entries of ``mask`` ``(N, S)``, left-aligned, -1 padded,
    and the number of entries per row."""
    count = mask.sum(axis=1)
    width = max(1, int(count.max()) if len(count) else 1)
    out = np.full((mask.shape[0], width), -1, dtype=np.int64)
    rows, cols = np.nonzero(mask)
    slot = np.arange(len(rows)) - np.repeat(np.cumsum(count) - count, count)
    out[rows, slot] = cols
    return out, count


def robust_loss(
    cell_outputs: torch.Tensor,
    target_actions: torch.Tensor,
    action: ActionSpec,
    *,
    margin: float,
    n_states: int,
) -> torch.Tensor:
    """The differentiable surrogate of Eq. 6 over ``M`` (state, differing cell) pairs.

    Discrete: ``sum_pairs max(0, margin - (z_a - max_{b != a} z_b)) / n_states``. The hinge is
    evaluated as a masked linear form, ``sum(z * C) + margin * #active``, where the constant
    ``C`` holds ``+1`` at the strongest rival action and ``-1`` at ``a`` on pairs whose hinge is
    active: value and gradient equal the hinge's, with two autograd operations instead of six
    (this term runs on every update, so its cost matters).

    Continuous: ``sum_pairs ||mu(c) - a||_2^2 / n_states`` with ``a`` treated as a constant.

    Args:
        cell_outputs: ``(M, m)`` network outputs on the differing cells (with gradient).
        target_actions: discrete: ``(M,)`` integer actions of the pairs' states; continuous:
            ``(M, m)`` actions of the states' own cells.
        action: the policy's action spec.
        margin: discrete only: the required gap ``z_a - max_{b != a} z_b``.
        n_states: batch size ``B`` the sum is divided by.

    Returns:
        A scalar tensor; 0 (still attached to the graph) when there are no pairs.
    """
    if cell_outputs.shape[0] == 0:
        return cell_outputs.sum() * 0.0
    if action.is_discrete:
        a = target_actions.long().view(-1, 1)  # (M, 1)
        with torch.no_grad():
            z = cell_outputs.detach()  # (M, A)
            rival = z.scatter(1, a, float("-inf")).argmax(dim=1, keepdim=True)  # (M, 1)
            coef = torch.zeros_like(z).scatter_(1, rival, 1.0).scatter_(1, a, -1.0)  # (M, A)
            active = (z * coef).sum(dim=1) + margin > 0  # (M,) hinge is positive
            coef *= active.unsqueeze(1)
        return ((cell_outputs * coef).sum() + margin * float(active.sum())) / max(1, n_states)
    mu = action.to_actions(cell_outputs)  # (M, m)
    return (mu - target_actions.detach()).pow(2).sum() / max(1, n_states)


def eq6_loss(radii: np.ndarray) -> float:
    """The paper's ``L_robust = m / sum_i eps_bar(s_i)`` (Eq. 6); 0 when a radius is inf."""
    r = np.asarray(radii, dtype=np.float64)
    total = float(r.sum())
    if total == 0.0:
        return math.inf
    return len(r) / total


def combine(nominal: torch.Tensor, robust: torch.Tensor | None, k: float) -> torch.Tensor:
    """``k * nominal + (1 - k) * robust`` (Eq. 5); the nominal loss itself when ``k == 1``."""
    if robust is None or k >= 1.0:
        return nominal
    return k * nominal + (1.0 - k) * robust
