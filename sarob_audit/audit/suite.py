"""The attack part of a report: which attacks run, and their ``sarob-audit/attack`` document.

With ``--suite FILE`` the report runs that suite (see :mod:`sarob_audit.attacks.suite`). Without
one it runs a default set at the report's budgets ``E`` (the ``--eps`` list): Gaussian noise with
``sigma = E``, PGD with ``eps = E`` and 50 steps, and for discrete policies the exact cell attack
with ``eps = E``. Either way the attacks module adds its random-noise baselines for gradient
attacks, and the document is exactly what ``sarob-audit attack --json`` prints for the same
attacks, episodes, seed, norm and weights.
"""

from __future__ import annotations

from dataclasses import replace

from sarob_audit.attacks.catalog import parse
from sarob_audit.attacks.document import AttackRecord, numeric_settings
from sarob_audit.attacks.settings import AttackSpec
from sarob_audit.attacks.suite import load_suite
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.policy import AbstractPolicy, is_plain
from sarob_audit.core.threat import ThreatModel
from sarob_audit.progress import Progress

#: Steps of the default PGD attack (the paper's Table I setting).
DEFAULT_PGD_STEPS = 50


def default_specs(policy: AbstractPolicy, eps: tuple[float, ...]) -> list[AttackSpec]:
    """The attacks a report runs when no suite is given."""
    budgets = "|".join(f"{e:g}" for e in eps if e > 0)
    specs = parse("gaussian", f"sigma={budgets}") + parse(
        "pgd", f"eps={budgets},steps={DEFAULT_PGD_STEPS}"
    )
    if policy.action.is_discrete and not is_plain(policy):  # the cell attack needs a grid
        specs += parse("cell", f"eps={budgets}")
    return specs


def suite_specs(policy: AbstractPolicy, config) -> tuple[list[AttackSpec], str]:
    """The specs to run and the suite's name as the report shows it."""
    if config.suite is None:
        cell = policy.action.is_discrete and not is_plain(policy)
        return default_specs(policy, config.eps), "default (gaussian, pgd" + (
            ", cell)" if cell else ")"
        )
    suite = load_suite(config.suite)
    suite.check_model(policy.env_id)
    return list(suite.specs), f"{suite.name} ({config.suite.as_posix()})"


def planned_rows(policy: AbstractPolicy, config) -> list[tuple[str, dict[str, float], str]]:
    """``(attack, settings, label)`` of each row the report's attack table will have."""
    from sarob_audit.attacks.run import baseline_specs

    specs, _ = suite_specs(policy, config)
    rows = [("clean", {}, "clean")]
    rows += [(s.kind.value, numeric_settings(s.settings), s.label) for s in specs]
    rows += [
        (s.kind.value, numeric_settings(s.settings), f"{s.label} (baseline)")
        for s in baseline_specs(specs)
    ]
    return rows


def record_rows(rec: AttackRecord) -> list[tuple[str, dict[str, float], str]]:
    """``(attack, settings, label)`` of each row of saved attack results."""
    return [(r.attack, r.numeric_settings, r.label) for r in rec.rows]


def run_suite(
    policy: AbstractPolicy,
    config,
    threat: ThreatModel,
    table: ActionTable | None,
    progress: Progress,
    executor=None,
) -> AttackRecord:
    """Run the report's attacks and return their record, with the suite's name added.

    ``executor``: where the episodes run (default: this process).
    """
    from sarob_audit.attacks.report import attack_record
    from sarob_audit.attacks.run import run_attacks

    specs, name = suite_specs(policy, config)
    result = run_attacks(
        policy,
        specs,
        episodes=config.episodes,
        seed=config.seed,
        threat=threat,
        progress=progress,
        strict=False,  # a violation is shown in the report and fails its verdict
        options=config.options,
        table=table,  # the report's own sweep: the policy is swept once per report
        executor=executor,
    )
    return replace(attack_record(result), suite=name)
