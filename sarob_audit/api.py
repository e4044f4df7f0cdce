"""One call each for the three things the command line does: certify, attack and report.

``sarob_audit.attack`` and ``sarob_audit.report`` take a policy, a checkpoint path or a
bundled model's name, and return the typed results the command line renders:
:class:`~sarob_audit.attacks.report.AttackReport` (``attack_record(report)`` is the
``AttackRecord`` that ``attack --json`` prints) and :class:`~sarob_audit.reports.model.AuditReport` (what ``report`` writes as
``results.json``). Without a ``threat``, both use the model's own default threat model
(:func:`default_threat`), as the commands do. ``sarob_audit.certify`` is
:func:`sarob_audit.certify.certificate.certify`.

>>> import sarob_audit
>>> run = sarob_audit.attack("mountaincar-dqn-robust", {"gaussian": "sigma=0.01"}, episodes=1)
>>> [row.label for row in run.rows], run.threat.weights_kind.value
(['clean', 'gaussian sigma=0.01'], 'range')
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from sarob_audit.attacks.report import AttackReport
from sarob_audit.attacks.settings import AttackSpec
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.core.threat import ThreatModel
from sarob_audit.progress import Progress
from sarob_audit.reports.model import DEFAULT_EPS, AuditReport

__all__ = ["attack", "default_threat", "report"]


def _policy(model: AbstractPolicy | str | os.PathLike) -> AbstractPolicy:
    from sarob_audit.core.checkpoint import load
    from sarob_audit.models import resolve_model

    return model if isinstance(model, AbstractPolicy) else load(resolve_model(str(model)))


def default_threat(policy: AbstractPolicy) -> ThreatModel:
    """The threat model a command uses for ``policy`` when it is given none: the checkpoint's
    recorded default (``policy.default_threat``), else l_inf with unit weights."""
    recorded = policy.default_threat
    if recorded is None:
        return ThreatModel.for_policy(policy)
    return ThreatModel.for_policy(policy, recorded.norm, recorded.weights)


def attack(
    model: AbstractPolicy | str | os.PathLike,
    attacks: Mapping[str, str] | Sequence[AttackSpec],
    *,
    episodes: int = 20,
    seed: int = 0,
    threat: ThreatModel | None = None,
    progress: Progress | None = None,
) -> AttackReport:
    """Attack ``model`` in seeded episodes; every action change is checked against its
    certificate (a :class:`~sarob_audit.errors.ConsistencyError` if one beats it).

    Args:
        model: a policy, a checkpoint path or a bundled model's name.
        attacks: ``{"pgd": "eps=0.01|0.05,steps=20"}`` (the command line's ``--pgd`` text, one
            entry per attack kind) or :class:`~sarob_audit.attacks.spec.AttackSpec` values.
        episodes: episodes per row; episode ``i`` is reset with ``seed + i``.
        seed: the first episode's seed.
        threat: norm and weights of the budgets (default: :func:`default_threat`).
        progress: optional progress reporter.
    """
    from sarob_audit.attacks.catalog import parse
    from sarob_audit.attacks.run import run_attacks

    policy = _policy(model)
    if isinstance(attacks, Mapping):
        specs = [s for kind, text in attacks.items() for s in parse(kind, text)]
    else:
        specs = list(attacks)
    return run_attacks(
        policy,
        specs,
        episodes=episodes,
        seed=seed,
        threat=threat or default_threat(policy),
        progress=progress,
    )


def report(
    model: AbstractPolicy | str | os.PathLike,
    *,
    out: str | os.PathLike | None = None,
    threat: ThreatModel | None = None,
    eps: Sequence[float] = DEFAULT_EPS,
    episodes: int = 20,
    seed: int = 0,
    suite: str | os.PathLike | None = None,
    attacks: bool = True,
    progress: Progress | None = None,
) -> AuditReport:
    """Certify, map and attack ``model``: the report ``sarob-audit report`` writes.

    Args:
        model: a policy, a checkpoint path or a bundled model's name.
        out: write ``index.html``, ``report.md`` and ``results.json`` to this folder too.
        threat: norm and weights of certificates and attacks (default: :func:`default_threat`).
        eps: budgets of the certified fraction (and of the default attacks).
        episodes: seeded episodes whose states are certified and which every attack replays.
        seed: the first episode's seed.
        suite: an attack suite file (TOML); None runs the default attacks.
        attacks: False certifies and maps only.
        progress: optional progress reporter.
    """
    from sarob_audit.audit.pipeline import AuditConfig, run_audit
    from sarob_audit.reports.assemble import assemble
    from sarob_audit.reports.output import write_report

    policy = _policy(model)
    config = AuditConfig(
        threat=threat or default_threat(policy),
        eps=tuple(eps),
        episodes=episodes,
        seed=seed,
        suite=Path(suite) if suite is not None else None,
        attacks=attacks,
    )
    result = run_audit(policy, config, progress=progress)
    name = model if isinstance(model, (str, os.PathLike)) else "(in memory)"
    done = assemble(result, checkpoint=str(name), command="sarob_audit.report(...)")
    if out is not None:
        write_report(done, out)
    return done
