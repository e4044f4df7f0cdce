"""``run_attacks``: the clean run, every requested attack, the consistency check and the sanity checks.

Example (needs a checkpoint on disk, so it is not run as a doctest)::

    from sarob_audit import load
    from sarob_audit.attacks import parse, run_attacks

    report = run_attacks(load("model.pt"), parse("pgd", "eps=0.01|0.05,steps=50"), episodes=20)
    # another norm: threat=ThreatModel.for_policy(policy, "2", Weights.parse("range"))
    report.result("pgd eps=0.05 steps=50").mean
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sarob_audit.attacks import catalog
from sarob_audit.attacks import episodes as episode_runner
from sarob_audit.attacks.catalog import is_gradient
from sarob_audit.attacks.configs import RandomConfig
from sarob_audit.attacks.consistency import ConsistencyCheck, certificate_radii
from sarob_audit.attacks.episodes import Row, default_block, env_factory, run_rows
from sarob_audit.attacks.gradient import few_threads_for
from sarob_audit.attacks.interface import AttackContext, AttackKind
from sarob_audit.attacks.report import AttackReport, RunResult
from sarob_audit.attacks.settings import AttackSpec
from sarob_audit.backends import Executor, episodes_per_task, workers
from sarob_audit.certify.certificate import action_table
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.card import model_card
from sarob_audit.core.policy import AbstractPolicy, is_plain
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError, ConsistencyError
from sarob_audit.progress import Progress, null_progress

#: Differences in mean return smaller than this many standard errors count as episode noise ...
NOISE_SE = 2.0

#: ... and so do differences below this share of the return (near-deterministic episodes).
NOISE_RELATIVE = 0.01

#: A PGD action-change rate this much below random noise's at the same eps triggers a warning.
CHANGE_RATE_SLACK = 0.01


def run_attacks(
    policy: AbstractPolicy,
    specs: Sequence[AttackSpec],
    *,
    episodes: int = 20,
    seed: int = 0,
    threat: ThreatModel | None = None,
    env: str | Callable[[], Any] | None = None,
    progress: Progress | None = None,
    strict: bool = True,
    options: CertifyOptions | None = None,
    table: ActionTable | None = None,
    executor: Executor | None = None,
    block: int | None = None,
) -> AttackReport:
    """Run the clean episodes and every attack of ``specs`` on the same seeded episodes.

    Args:
        policy: the victim.
        specs: attacks at their settings (see :func:`sarob_audit.attacks.parse` and suites).
        episodes: episodes per row; episode ``i`` is reset with ``seed + i``.
        seed: first episode seed; attack noise streams derive from it too.
        threat: norm, weights and ``tau``, as for certificates (default:
            :meth:`ThreatModel.for_policy`, l_inf with unit weights and the policy's ``tau``).
        env: environment id or factory (default: the policy's ``env_id``).
        progress: progress reporter (episodes as they finish, critic training).
        strict: raise :class:`ConsistencyError` after the run if any attack beat a certificate.
        options: the certificate options; their strategy says how the consistency check (and
            the cell attack's lookups) get actions: ``global`` sweeps the grid once, ``local``
            never sweeps; ``auto`` picks as certification does (see
            :func:`~sarob_audit.certify.certificate.resolve_strategy`). Without a table the
            check's local searches stop after ``options.cell_budget`` cells each.
        table: an action table already swept from this policy (a report's sweep), reused
            instead of sweeping again; implies the global strategy.
        executor: where the sweep and the blocks of episodes run (default: this process).
            The blocks of every row go to it in one map, so rows run side by side.
        block: episodes per unit of work (default: the executor's ``episodes_per_task``, else
            :func:`~sarob_audit.attacks.episodes.default_block` for its workers: a whole row
            per block in this process). Each episode draws from its own random stream, so
            every block size, on every backend, gives the same results.
    """
    if episodes < 1:
        raise ConfigError(f"episodes must be at least 1, got {episodes}")
    if not is_plain(policy) and policy.grid.is_image:
        raise ConfigError(
            "an image model on the abstraction layer is attacked per frame and in games by "
            "`sarob-audit report MODEL --episodes N --pixels 1,3,5` (PGD with BPDA, Gaussian and "
            "uniform noise; games under PGD) or scripts/table2.py, not by `attack`"
        )
    progress = progress or null_progress()
    threat = threat if threat is not None else ThreatModel.for_policy(policy)
    options = options or CertifyOptions()
    strategy = options.strategy
    with few_threads_for(policy):
        t_start = time.perf_counter()
        swept = table is None
        table = action_table(policy, strategy, table, progress, executor=executor)
        timing = {"sweep": table.seconds} if swept and table is not None else {}
        return _run(
            policy,
            specs,
            threat=threat,
            table=table,
            timing=timing,
            t_start=t_start,
            episodes=episodes,
            seed=seed,
            env=env,
            progress=progress,
            strict=strict,
            executor=executor,
            block=block,
            cell_budget=options.cell_budget,
        )


def _run(
    policy,
    specs,
    *,
    threat,
    table,
    timing,
    t_start,
    episodes,
    seed,
    env,
    progress,
    strict,
    executor,
    block,
    cell_budget,
) -> AttackReport:
    """The rows of one run (``timing`` already holds the sweep's seconds when it swept)."""
    ctx = AttackContext(policy, threat, table, env_factory(policy, env), progress)
    planned = baseline_specs(specs)
    attacks = [(spec, catalog.build(spec, ctx)) for spec in (*specs, *planned)]  # fail fast
    radii = certificate_radii(policy, threat, table, cell_budget)
    differs = policy.action.with_tau(threat.tau).differs
    seeds = [seed + i for i in range(episodes)]
    envs = [ctx.make_env() for _ in range(episodes)]

    plan = [("clean", None, None, (seed,))] + [
        (_label(spec, planned), spec, attack, (seed, spec.seed_offset)) for spec, attack in attacks
    ]
    checks = [None if a is None else ConsistencyCheck(threat, radii, differs) for *_, a, _ in plan]
    todo = [
        Row(attack, np.random.default_rng(list(rng_seed)), check)
        for (_, _, attack, rng_seed), check in zip(plan, checks)
    ]
    if block is None:
        block = episodes_per_task(executor) or default_block(episodes, len(todo), workers(executor))
    try:
        runs = run_rows(
            ctx,
            envs,
            seeds,
            todo,
            progress=progress,
            description=f"episodes, {len(todo)} rows",
            executor=executor,
            block=block,
        )
    finally:
        for e in envs:
            e.close()
    rows = []
    for (label, spec, attack, rng_seed), check, run in zip(plan, checks, runs):
        timing[label] = run.seconds
        bpda = attack is not None and bool(attack.gradient and _bpda(spec) and not is_plain(policy))
        verdict = None if check is None else check.result()
        rows.append(RunResult(label, spec, run.stats, verdict, bpda, rng_seed))
    clean, rows = rows[0], rows[1:]
    timing.update(ctx.timing)
    timing["total"] = time.perf_counter() - t_start
    results, baselines = tuple(rows[: len(specs)]), tuple(rows[len(specs) :])
    report = AttackReport(
        model=model_card(policy),
        env_id=env if isinstance(env, str) else policy.env_id,
        threat=threat,
        episodes=episodes,
        seed=seed,
        clean=clean,
        results=results,
        baselines=baselines,
        warnings=tuple(sanity_warnings(clean, results, baselines)),
        notes=(
            *ctx.notes,
            *_capped_notes((clean, *results, *baselines)),
            *_exactness_notes(results),
        ),
        certificate_strategy=_strategy_name(policy, table),
        artifacts=dict(ctx.artifacts),
        timing=timing,
    )
    if strict and not report.consistent:
        raise ConsistencyError(consistency_message(report))
    return report


def _strategy_name(policy, table) -> str:
    if is_plain(policy):
        return "plain"
    return "global" if table is not None else "local"


def _bpda(spec: AttackSpec) -> bool:
    return bool(getattr(spec.config, "bpda", False))


def _label(spec: AttackSpec, baselines: list[AttackSpec]) -> str:
    return f"{spec.label} (baseline)" if any(spec is b for b in baselines) else spec.label


def baseline_specs(specs: Sequence[AttackSpec]) -> list[AttackSpec]:
    """Random-noise runs at each gradient attack's budget that the request does not already have."""
    have = {s.budget for s in specs if s.kind is AttackKind.RANDOM and not s.config.corners}
    out = []
    for s in specs:
        if is_gradient(s.kind) and s.budget not in have:
            have.add(s.budget)
            out.append(AttackSpec(AttackKind.RANDOM, RandomConfig(eps=s.budget), ()))
    return out


def consistency_message(report: AttackReport) -> str:
    bad = [r for r in report.rows if r.consistency and not r.consistency.ok]
    first = bad[0].consistency
    ex = first.examples[0] if first.examples else None
    detail = f" (e.g. size {ex.size:.6g} < certificate {ex.radius:.6g})" if ex else ""
    return (
        f"consistency check failed: {bad[0].label} changed {first.violations} actions with a "
        f"perturbation smaller than the state's certificate{detail}: this is a bug, please report it"
    )


def _noise(a: RunResult, b: RunResult) -> float:
    """What a difference of mean returns must exceed to count: two standard errors and 1%."""
    scale = max(1.0, abs(a.mean), abs(b.mean))
    return max(NOISE_SE * float(np.hypot(a.sem, b.sem)), NOISE_RELATIVE * scale)


def sanity_warnings(clean: RunResult, results, baselines) -> list[str]:
    """Gradient attacks weaker than random noise; returns that rise as the budget grows; violations."""
    out = []
    randoms = {
        r.spec.budget: r
        for r in (*results, *baselines)
        if r.spec.kind is AttackKind.RANDOM and not r.spec.config.corners
    }
    for r in (*results, *baselines):
        if r.consistency and not r.consistency.ok:
            out.append(
                f"{r.label}: {r.consistency.violations} action changes below the certificate (a bug)"
            )
    for r in results:
        if not is_gradient(r.spec.kind) or r.spec.budget not in randoms:
            continue
        rnd = randoms[r.spec.budget]
        if r.mean > rnd.mean + _noise(r, rnd):
            out.append(
                f"{r.label} is weaker than random noise at the same budget (return {r.mean:.4g} vs "
                f"{rnd.mean:.4g}): possible gradient masking or a weak objective"
            )
        elif r.spec.kind is AttackKind.PGD and (
            r.stats.action_change_rate + CHANGE_RATE_SLACK < rnd.stats.action_change_rate
        ):
            out.append(
                f"{r.label} changes fewer actions than random noise at the same budget "
                f"({r.stats.action_change_rate:.1%} vs {rnd.stats.action_change_rate:.1%}): possible gradient masking"
            )
    out.extend(_monotonicity(results))
    return out


def _family(r: RunResult) -> tuple:
    settings = dict(r.spec.settings)
    settings.pop(r.spec.kind.budget_key)
    return (r.spec.kind, tuple(sorted((k, repr(v)) for k, v in settings.items())))


def _monotonicity(results) -> list[str]:
    """Within one attack family, the mean return should not rise beyond noise as eps grows."""
    groups: dict[tuple, list[RunResult]] = {}
    for r in results:
        groups.setdefault(_family(r), []).append(r)
    out = []
    for rows in groups.values():
        rows = sorted(rows, key=lambda r: r.spec.budget)
        for lo, hi in zip(rows, rows[1:]):
            if hi.spec.budget > lo.spec.budget and hi.mean > lo.mean + _noise(lo, hi):
                out.append(
                    f"{hi.label}: return rose from {lo.mean:.4g} at {lo.spec.kind.budget_key}="
                    f"{lo.spec.budget:g} to {hi.mean:.4g} beyond episode noise: the weaker budget found more"
                )
    return out


def capped_note(label: str, capped: int, episodes: int) -> str:
    """The note of a row whose episodes the step cap cut."""
    return (
        f"{label}: {capped} of {episodes} episodes were cut at the cap of "
        f"{episode_runner.MAX_EPISODE_STEPS:,} steps before they ended: their returns are partial"
    )


def _capped_notes(rows) -> list[str]:
    return [
        capped_note(r.label, r.stats.capped_episodes, len(r.returns))
        for r in rows
        if r.stats.capped_episodes
    ]


def _exactness_notes(results) -> list[str]:
    out = []
    for r in results:
        frac = r.exact_fraction
        if frac is not None and frac < 1.0:
            out.append(
                f"{r.label}: {1 - frac:.1%} of steps had more reachable cells than the budget and "
                "searched only the nearest ones (a lower bound on the attack's strength there)"
            )
    return out
