"""The attack part of a report: which attacks run, and their ``sarob-audit/attack`` document.

With ``--suite FILE`` the report runs that suite (see :mod:`sarob_audit.attacks.suite`). Without
one it runs a default set at the report's budgets ``E`` (the ``--eps`` list): Gaussian noise with
``sigma = E``, PGD with ``eps = E`` and 50 steps, and for discrete policies the exact cell attack
with ``eps = E``. Either way the attacks module adds its random-noise baselines for gradient
attacks, and the document is exactly what ``sarob-audit attack --json`` prints for the same
attacks, episodes, seed, norm and weights.
"""

from __future__ import annotations

from sarob_audit.attacks import attack_document, load_suite, parse, run_attacks
from sarob_audit.attacks.run import baseline_specs
from sarob_audit.attacks.settings import AttackSpec
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.progress import Progress

#: Steps of the default PGD attack (the paper's Table I setting).
DEFAULT_PGD_STEPS = 50


def default_specs(policy: AbstractPolicy, eps: tuple[float, ...]) -> list[AttackSpec]:
    """The attacks a report runs when no suite is given."""
    budgets = "|".join(f"{e:g}" for e in eps if e > 0)
    specs = parse("gaussian", f"sigma={budgets}") + parse(
        "pgd", f"eps={budgets},steps={DEFAULT_PGD_STEPS}"
    )
    if policy.action.is_discrete:
        specs += parse("cell", f"eps={budgets}")
    return specs


def suite_specs(policy: AbstractPolicy, config) -> tuple[list[AttackSpec], str]:
    """The specs to run and the suite's name as the report shows it."""
    if config.suite is None:
        return default_specs(policy, config.eps), "default (gaussian, pgd" + (
            ", cell)" if policy.action.is_discrete else ")"
        )
    suite = load_suite(config.suite)
    suite.check_model(policy.env_id)
    return list(suite.specs), f"{suite.name} ({config.suite.as_posix()})"


def numeric_settings(settings: dict) -> dict[str, float]:
    """The settings a gate selector can name: the numbers (booleans and words left out)."""
    return {
        k: float(v)
        for k, v in settings.items()
        if isinstance(v, (int, float)) and not isinstance(v, bool)
    }


def planned_rows(policy: AbstractPolicy, config) -> list[tuple[str, dict[str, float], str]]:
    """``(attack, settings, label)`` of each row the report's attack table will have."""
    specs, _ = suite_specs(policy, config)
    rows = [("clean", {}, "clean")]
    rows += [(s.kind.value, numeric_settings(s.settings), s.label) for s in specs]
    rows += [
        (s.kind.value, numeric_settings(s.settings), f"{s.label} (baseline)")
        for s in baseline_specs(specs)
    ]
    return rows


def document_rows(doc: dict) -> list[tuple[str, dict[str, float], str]]:
    """``(attack, settings, label)`` of each row of an attack document."""
    rows = [doc["clean"], *doc["results"], *doc.get("baselines", ())]
    return [
        (str(r["attack"]), numeric_settings(r.get("settings") or {}), str(r["label"])) for r in rows
    ]


def run_suite_document(
    policy: AbstractPolicy, config, table: ActionTable | None, progress: Progress
) -> dict:
    """Run the report's attacks and return their document, with the suite's name added."""
    specs, name = suite_specs(policy, config)
    result = run_attacks(
        policy,
        specs,
        episodes=config.episodes,
        seed=config.seed,
        norm=config.norm,
        weights=config.weights,
        tau=config.tau,
        progress=progress,
        strict=False,  # a violation is shown in the report and fails its verdict
        strategy=config.strategy,
        table=table,  # the report's own sweep: the policy is swept once per report
    )
    doc = attack_document(result)
    doc["suite"] = name
    return doc
