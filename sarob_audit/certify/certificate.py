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

Two strategies give the same numbers, each a :class:`~sarob_audit.certify.certifier.Certifier`
registered in :data:`CERTIFIERS` for its :class:`Strategy` member; :func:`certify` only resolves
``auto`` and dispatches:

* ``global`` (:mod:`.global_certifier`) sweeps every cell once
  (:func:`sarob_audit.certify.sweep.sweep`) and answers all states together by a branch and
  bound over blocks of the action table (:class:`sarob_audit.certify.search.TableSearch`);
* ``local`` (:mod:`.local_certifier`) runs an outward search from each state's cell and
  evaluates the network on the cells it reaches, in batches, with a per-state cell budget; when
  the budget runs out it returns a sound lower bound marked ``exact=False``;
* ``bab`` (:mod:`.bab_certifier`) runs a branch and bound over boxes of cells from each state
  (:mod:`.box_search`): boxes whose sound bounds prove the action are discharged whole, so the
  search need not enumerate the ball; when a per-state budget (cells, boxes, seconds) runs out
  it returns a certified interval ``radius <= eps_bar(s) <= upper`` marked ``exact=False``.

``auto`` sweeps grids up to :data:`AUTO_GLOBAL_LIMIT` cells and runs ``bab`` above (``local``
where the bounds do not support a layer of the network).

A policy without an abstraction layer (:class:`~sarob_audit.core.policy.PlainPolicy`) has no
cells: ``auto`` becomes ``plain`` (:mod:`.plain_certifier`), a certified interval per state
(lower bound from bounds over the input box, upper bound from a verified adversarial example,
never exact), and ``global`` or ``local`` are refused with a one-line error.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from sarob_audit.backends import Executor, LocalExecutor
from sarob_audit.certify.bab_certifier import BabCertifier, search_options
from sarob_audit.certify.certifier import Certificates, Certifier
from sarob_audit.certify.global_certifier import GlobalCertifier
from sarob_audit.certify.local_certifier import LocalCertifier
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.certify.sweep import MAX_SWEEP_CELLS, ActionTable, check_sweepable, sweep
from sarob_audit.core.policy import AbstractPolicy, PlainPolicy, is_plain, require_grid
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import BoundsError, ConfigError
from sarob_audit.progress import Progress, null_progress

#: ``auto`` sweeps grids up to this many cells and runs the branch and bound above it.
AUTO_GLOBAL_LIMIT = 20_000_000

#: The strategies that search per state and never sweep.
SEARCHES = (Strategy.LOCAL, Strategy.BAB)


def resolve_strategy(grid, strategy: Strategy | str) -> Strategy:
    """``auto`` becomes ``global`` up to :data:`AUTO_GLOBAL_LIMIT` cells, ``bab`` above."""
    strategy = Strategy.parse(strategy)
    if strategy is Strategy.PLAIN:
        raise ConfigError(
            "--strategy plain is for policies without an abstraction layer; this policy has a "
            "grid: use auto, global, local or bab"
        )
    if strategy is Strategy.AUTO:
        return Strategy.GLOBAL if grid.n_cells <= AUTO_GLOBAL_LIMIT else Strategy.BAB
    return strategy


def action_table(
    policy: AbstractPolicy,
    strategy: Strategy | str = Strategy.AUTO,
    table: ActionTable | None = None,
    progress: Progress | None = None,
    *,
    executor: Executor | None = None,
) -> ActionTable | None:
    """The action table a run certifies and acts with: ``table`` (checked against ``policy``),
    a fresh sweep (the global strategy) or ``None`` (local and bab).

    Certification, attack episodes and greedy rollouts all take their actions from it, so one
    run sweeps once and every part of it sees the same actions.
    """
    if is_plain(policy):
        chosen = Strategy.parse(strategy)
        if chosen not in (Strategy.AUTO, Strategy.PLAIN):
            require_grid(policy, f"--strategy {chosen.value}")
        if table is not None:
            require_grid(policy, "an action table")
        return None
    if table is not None:
        _check_table(table, policy.grid, policy.action)
        return table
    if resolve_strategy(policy.grid, strategy) in SEARCHES:
        return None
    check_sweepable(policy.grid, MAX_SWEEP_CELLS)
    return sweep(policy, progress=progress or null_progress(), executor=executor)


def _check_table(table: ActionTable, grid, spec) -> None:
    if table.grid != grid or table.action.kind is not spec.kind or table.action.size != spec.size:
        raise ConfigError(
            "the action table was swept from another grid or action space than this policy"
        )


def certify(
    policy: AbstractPolicy | PlainPolicy,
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
        options: strategy (``auto``, ``global``, ``local`` or ``bab``) and the per-state
            search budgets (cells; bab also boxes and seconds).
        table: a precomputed action table to reuse (global strategy).
        executor: where the units of work run (sweep chunks, shards of states); default
            :class:`~sarob_audit.backends.LocalExecutor`.
        progress: optional progress reporter.

    Example:
        >>> from sarob_audit import Grid, AbstractPolicy
        >>> pol = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.25), (8,), 2, seed=1)
        >>> c = certify(pol, [[0.5, 0.5]], ThreatModel.build(pol.grid, "inf"))
        >>> bool(c.radius[0] >= 0) and c.strategy.value
        'global'
    """
    options = options or CertifyOptions()
    threat = _policy_threat(policy, threat)
    if is_plain(policy):
        return _certify_plain(policy, states, threat, options, table, executor, progress)
    s = policy.grid.check_states(states)
    strategy = (
        Strategy.GLOBAL
        if table is not None and options.strategy is Strategy.AUTO
        else resolve_strategy(policy.grid, options.strategy)
    )
    progress = progress or null_progress()
    executor = executor or LocalExecutor()
    build = CERTIFIERS[strategy]
    try:
        certifier = build(
            policy, threat, options, table=table, executor=executor, progress=progress
        )
    except BoundsError:
        if options.strategy is not Strategy.AUTO or strategy is not Strategy.BAB:
            raise
        # auto on a network the bounds cannot take: the outward search needs no bounds.
        certifier = _local(
            policy, threat, options, table=table, executor=executor, progress=progress
        )
    return certifier.certify(s, executor=executor, progress=progress)


def _certify_plain(policy, states, threat, options, table, executor, progress) -> Certificates:
    """A plain policy's certified intervals (``auto`` or ``plain``; a grid strategy is refused)."""
    if table is not None:
        require_grid(policy, "an action table")
    if options.strategy not in (Strategy.AUTO, Strategy.PLAIN):
        require_grid(policy, f"--strategy {options.strategy.value}")
    s = policy.observation.check_states(states)
    progress = progress or null_progress()
    executor = executor or LocalExecutor()
    build = CERTIFIERS[Strategy.PLAIN]
    certifier = build(policy, threat, options, table=None, executor=executor, progress=progress)
    return certifier.certify(s, executor=executor, progress=progress)


def _policy_threat(policy, threat: ThreatModel | None) -> ThreatModel:
    """``threat`` (default: :meth:`ThreatModel.for_policy`), with ``tau = 0`` for discrete
    actions, checked against the policy's grid (or observation box)."""
    if threat is None:
        return ThreatModel.for_policy(policy)
    n = policy.observation.n
    if len(threat.weights) != n:
        raise ConfigError(
            f"the threat model has {len(threat.weights)} weights for a {n}-dimensional grid"
        )
    if policy.action.is_discrete and threat.tau != 0.0:
        return replace(threat, tau=0.0)
    return threat


def _global(policy, threat, options, *, table, executor, progress) -> GlobalCertifier:
    table = action_table(policy, Strategy.GLOBAL, table, progress, executor=executor)
    return GlobalCertifier(table, policy.action.with_tau(threat.tau), threat)


def _local(policy, threat, options, *, table, executor, progress) -> LocalCertifier:
    return LocalCertifier(policy, policy.action.with_tau(threat.tau), threat, options.cell_budget)


def _bab(policy, threat, options, *, table, executor, progress):
    spec = policy.action.with_tau(threat.tau)
    return BabCertifier(policy, spec, threat, search_options(options))


def _plain(policy, threat, options, *, table, executor, progress):
    from sarob_audit.certify.plain_certifier import PlainCertifier

    return PlainCertifier(policy, threat)


#: The certifier of each strategy (``auto`` is resolved first): ``build(policy, threat, options,
#: *, table, executor, progress) -> Certifier``. A new strategy registers its builder here.
CERTIFIERS: dict[Strategy, Callable[..., Certifier]] = {
    Strategy.GLOBAL: _global,
    Strategy.LOCAL: _local,
    Strategy.BAB: _bab,
    Strategy.PLAIN: _plain,
}
