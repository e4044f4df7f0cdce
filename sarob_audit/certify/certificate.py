"""Exact per-state robustness certificates (the paper's Definition 1) with witnesses.

For a state ``s`` with action ``a`` the certificate is

    eps_bar(s) = min over cells c with action(c) != a of  || max(0, lo_c - s, s - hi_c) / w ||_p

over the cell regions ``[lo_c, hi_c)`` of the grid (edge regions unbounded outwards), and
``+inf`` when no cell differs. Every perturbation with ``||delta|| < eps_bar(s)`` keeps action
``a``. The *witness* is the point of the nearest differing cell closest to ``s``: per coordinate,
``s`` clamped into ``[lo_c, nextafter(hi_c, -inf)]``. Its distance equals ``eps_bar(s)`` up to one
ulp per coordinate (the upper edge of a cell belongs to the next cell), and its action differs.

The reported radius is rounded down by a few ulps (relative ``8 n 2^-52``, ``n`` the number of
dimensions) so that float rounding in the subtraction, the weighting or a summation in another
order can never make it optimistic.

Two strategies give the same numbers:

* ``global`` sweeps every cell once (:func:`sarob_audit.certify.sweep.sweep`) and answers all
  states together by a branch and bound over blocks of the action table
  (:class:`sarob_audit.certify.search.TableSearch`);
* ``local`` runs an outward search from each state's cell and evaluates the network on the
  cells it reaches, in batches, with a per-state cell budget; when the budget runs out it
  returns a sound lower bound marked ``exact=False``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from sarob_audit.certify.norms import Norm
from sarob_audit.certify.search import TableSearch, axis_distances, nearest_differing
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.certify.sweep import (
    MAX_SWEEP_CELLS,
    ActionTable,
    check_sweepable,
    sweep,
    threads_for,
)
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError
from sarob_audit.progress import Progress, null_progress

#: ``auto`` sweeps grids up to this many cells and searches locally above it.
AUTO_GLOBAL_LIMIT = 20_000_000


@dataclass(frozen=True)
class Certificates:
    """Certificates of a batch of states, all under one norm and weighting."""

    threat: ThreatModel
    """Norm, weights and ``tau`` the radii are measured with (``tau`` is 0 for discrete policies)."""
    strategy: Strategy
    """The strategy that produced them (``global`` or ``local``, never ``auto``)."""
    states: np.ndarray
    """The certified states ``(B, n)``."""
    cells: np.ndarray
    """Each state's cell index ``(B, n)``."""
    actions: np.ndarray
    """Each state's action ``(B,)`` or ``(B, m)``."""
    radius: np.ndarray
    """``eps_bar(s)`` per state ``(B,)``; a sound lower bound where ``exact`` is false."""
    exact: np.ndarray
    """Whether each radius is exact ``(B,)``."""
    witness: np.ndarray
    """Closest point of the nearest differing cell ``(B, n)``; NaN where there is none."""
    witness_cell: np.ndarray
    """Index of that cell ``(B, n)``; -1 where there is none."""
    witness_action: np.ndarray
    """Action at the witness ``(B,)`` or ``(B, m)``; -1 / NaN where there is none."""
    cells_evaluated: np.ndarray
    """Cells looked at per state ``(B,)``."""
    seconds: float
    """Total wall time: the certificates plus the sweep that built the action table, whether
    this call swept or was handed the table (global strategy)."""
    sweep_seconds: float = 0.0
    """Wall time of that sweep (part of ``seconds``; 0 for the local strategy)."""

    def __len__(self) -> int:
        return len(self.radius)

    @property
    def norm(self) -> Norm:
        """The norm radii are measured in."""
        return self.threat.norm

    @property
    def weights(self) -> np.ndarray:
        """Per-dimension weights ``w`` ``(n,)``: ``||delta|| = ||delta / w||_p``."""
        return self.threat.w

    @property
    def tau(self) -> float:
        """Continuous actions: tolerance of "same action" (0 for discrete policies)."""
        return self.threat.tau

    @property
    def all_exact(self) -> bool:
        return bool(self.exact.all())

    def certified_fraction(self, eps: float) -> float:
        """Fraction of states whose certificate exceeds ``eps`` (no ``||delta|| <= eps`` flips them)."""
        return float(np.mean(self.radius > eps)) if len(self) else float("nan")

    @property
    def has_witness(self) -> np.ndarray:
        return self.witness_cell[:, 0] >= 0

    def summary(self) -> dict:
        r = self.radius
        return {
            "states": len(r),
            "min": float(np.min(r)) if len(r) else None,
            "median": float(np.median(r)) if len(r) else None,
            "mean": float(np.mean(r)) if len(r) else None,
            "exact": self.all_exact,
        }


def resolve_strategy(grid, strategy: Strategy | str) -> Strategy:
    """``auto`` becomes ``global`` up to :data:`AUTO_GLOBAL_LIMIT` cells, ``local`` above."""
    strategy = Strategy.parse(strategy)
    if strategy is Strategy.AUTO:
        return Strategy.GLOBAL if grid.n_cells <= AUTO_GLOBAL_LIMIT else Strategy.LOCAL
    return strategy


def action_table(
    policy: AbstractPolicy,
    strategy: Strategy | str = Strategy.AUTO,
    table: ActionTable | None = None,
    progress: Progress | None = None,
) -> ActionTable | None:
    """The action table a run certifies and acts with: ``table`` (checked against ``policy``),
    a fresh sweep (the global strategy) or ``None`` (local).

    Certification, attack episodes and greedy rollouts all take their actions from it, so one
    run sweeps once and every part of it sees the same actions.
    """
    if table is not None:
        _check_table(table, policy.grid, policy.action)
        return table
    if resolve_strategy(policy.grid, strategy) is Strategy.LOCAL:
        return None
    check_sweepable(policy.grid, MAX_SWEEP_CELLS)
    return sweep(policy, progress=progress or null_progress())


def _check_table(table: ActionTable, grid, spec) -> None:
    if table.grid != grid or table.action.kind is not spec.kind or table.action.size != spec.size:
        raise ConfigError(
            "the action table was swept from another grid or action space than this policy"
        )


def _few_threads(cell_actions):
    """``cell_actions`` on one torch thread for the local search's small batches."""

    def run(idx: np.ndarray) -> np.ndarray:
        with threads_for(len(idx)):
            return cell_actions(idx)

    return run


def _witness(grid, states: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Per row, the state clamped into ``[lo, nextafter(hi, -inf)]`` of its cell ``(M, n)``."""
    lo, hi = grid.cell_region(cells)
    top = np.nextafter(hi, -np.inf)  # the largest float still inside [lo, hi)
    return np.minimum(np.maximum(states, lo), top)


def certify(
    policy: AbstractPolicy,
    states,
    threat: ThreatModel | None = None,
    options: CertifyOptions | None = None,
    *,
    table: ActionTable | None = None,
    executor=None,
    progress: Progress | None = None,
) -> Certificates:
    """Exact certificates of ``states`` under ``policy``.

    Args:
        policy: the abstract policy.
        states: ``(B, n)`` array of states (clamped edges apply outside the grid).
        threat: norm, weights and ``tau``; default l_inf, unit weights and the policy's own
            ``tau`` (:meth:`ThreatModel.for_policy`). For continuous actions ``threat.tau`` is
            the tolerance of "same action"; discrete policies ignore it.
        options: strategy (``auto``, ``global`` or ``local``) and the local cell budget.
        table: a precomputed action table to reuse (global strategy).
        executor: where the units of work run (default: this process).
        progress: optional progress reporter.

    Example:
        >>> from sarob_audit import Grid, AbstractPolicy
        >>> pol = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.25), (8,), 2, seed=1)
        >>> c = certify(pol, [[0.5, 0.5]], ThreatModel.build(pol.grid, "inf"))
        >>> bool(c.radius[0] >= 0) and c.strategy.value
        'global'
    """
    t0 = time.perf_counter()
    grid = policy.grid
    options = options or CertifyOptions()
    threat = _policy_threat(policy, threat)
    s = grid.check_states(states)
    spec = policy.action.with_tau(threat.tau)
    strategy = (
        Strategy.GLOBAL
        if table is not None and options.strategy is Strategy.AUTO
        else resolve_strategy(grid, options.strategy)
    )
    progress = progress or null_progress()
    cells = grid.cell_index(s)
    sweep_s = earlier = 0.0  # the table's sweep; the part of it done before this call
    budget = options.cell_budget
    if strategy is Strategy.GLOBAL:
        earlier = table.seconds if table is not None else 0.0
        table = action_table(policy, strategy, table, progress)
        sweep_s = table.seconds
        job = _Job(grid, spec, threat, strategy, budget, table.lookup, table)
    else:
        job = _Job(grid, spec, threat, strategy, budget, _few_threads(policy.cell_actions), None)
    certs = _certify_states(job, s, cells, progress)
    total = time.perf_counter() - t0 + earlier  # a handed-in table's sweep counts too
    return replace(certs, seconds=total, sweep_seconds=sweep_s)


def _policy_threat(policy, threat: ThreatModel | None) -> ThreatModel:
    """``threat`` (default: :meth:`ThreatModel.for_policy`), with ``tau = 0`` for discrete
    actions, checked against the policy's grid."""
    if threat is None:
        return ThreatModel.for_policy(policy)
    if len(threat.weights) != policy.grid.n:
        raise ConfigError(
            f"the threat model has {len(threat.weights)} weights for a {policy.grid.n}-dimensional grid"
        )
    if policy.action.is_discrete and threat.tau != 0.0:
        return replace(threat, tau=0.0)
    return threat


@dataclass(frozen=True)
class _Job:
    """What every state's search shares."""

    grid: object
    spec: object
    threat: ThreatModel
    strategy: Strategy
    budget: int
    cell_actions: object  # (M, n) cell indices -> actions
    table: ActionTable | None  # the swept table (global strategy)

    @property
    def norm(self) -> Norm:
        return self.threat.norm

    @property
    def weights(self) -> np.ndarray:
        return self.threat.w

    def search(self, state: np.ndarray, action: np.ndarray):
        """The nearest differing cell of one state, evaluating cells (budgeted local search)."""
        dists = axis_distances(self.grid, state, self.weights)

        def differs(idx):
            return self.spec.differs(
                self.cell_actions(idx), np.broadcast_to(action, (len(idx), *action.shape))
            )

        return nearest_differing(dists, self.norm, differs, budget=self.budget, min_batch=64)


def _search_table(job: _Job, s, actions, bar):
    """Radius, cells evaluated and nearest differing cell of every state, from the table."""
    search = TableSearch(job.table, job.spec, job.norm, job.weights)
    radius, evaluated = np.empty(len(s)), np.empty(len(s), dtype=np.int64)
    cell = np.empty(s.shape, dtype=np.int64)
    for start in range(0, len(s), search.batch):
        part = slice(start, start + search.batch)
        out = search.nearest(s[part], actions[part])
        radius[part], evaluated[part], cell[part] = out.radius, out.evaluated, out.cell
        bar.advance(len(out.radius))
    return radius, evaluated, cell


def _certify_states(job: _Job, s, cells, progress) -> Certificates:
    b, n = s.shape
    spec, norm = job.spec, job.norm
    actions = job.cell_actions(cells)
    radius = np.empty(b)
    exact = np.ones(b, dtype=bool)
    witness = np.full((b, n), np.nan)
    witness_cell = np.full((b, n), -1, dtype=np.int64)
    if spec.is_discrete:
        w_action = np.full(actions.shape, -1, dtype=actions.dtype)
    else:
        w_action = np.full(actions.shape, np.nan)
    evaluated = np.zeros(b, dtype=np.int64)
    safety = 1.0 - 8 * n * np.finfo(np.float64).eps  # never optimistic by a rounding error
    with progress.task(f"certifying ({job.strategy.value}, {norm.label})", total=b) as bar:
        if job.table is not None:
            radius, evaluated, witness_cell = _search_table(job, s, actions, bar)
        else:
            for k in range(b):
                out = job.search(s[k], actions[k])
                radius[k], exact[k], evaluated[k] = out.radius, out.exact, out.evaluated
                if out.cell is not None:
                    witness_cell[k] = out.cell
                bar.advance(1)
    finite = np.isfinite(radius)
    radius[finite] *= safety
    found = witness_cell[:, 0] >= 0
    if found.any():
        witness[found] = _witness(job.grid, s[found], witness_cell[found])
        w_action[found] = job.cell_actions(witness_cell[found])
    return Certificates(
        threat=job.threat,
        strategy=job.strategy,
        states=s,
        cells=cells,
        actions=actions,
        radius=radius,
        exact=exact,
        witness=witness,
        witness_cell=witness_cell,
        witness_action=w_action,
        cells_evaluated=evaluated,
        seconds=0.0,  # set by the caller, which knows about the sweep
    )
