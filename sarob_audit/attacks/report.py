"""The attack audit's result model and its schema-versioned JSON document.

:class:`AttackReport` holds everything one ``run_attacks`` call measured; :func:`attack_document`
turns it into the ``sarob-audit/attack`` document that ``sarob-audit attack --json`` prints and
that reports embed. Wall-clock timing lives in its own ``timing`` field, so two runs with the same
seed give documents that are equal everywhere else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sarob_audit.attacks.consistency import ConsistencyResult
from sarob_audit.attacks.episodes import EpisodeStats
from sarob_audit.attacks.interface import ThreatModel
from sarob_audit.attacks.settings import AttackSpec

SCHEMA = "sarob-audit/attack"
SCHEMA_VERSION = 1

BPDA_NOTE = (
    "gradient attacks differentiate through the abstraction layer's floor with a straight-through "
    "(BPDA) backward pass; candidates are judged with the true forward pass and the best iterate is kept"
)


@dataclass(frozen=True)
class RunResult:
    """One row of the audit: the clean run, or one attack at one setting."""

    label: str
    """``clean`` or e.g. ``pgd eps=0.05 steps=50``."""
    spec: AttackSpec | None
    """The attack and its settings (``None`` for the clean run)."""
    stats: EpisodeStats
    """Per-episode returns and the per-step tallies."""
    consistency: ConsistencyResult | None
    """The certificate consistency check (``None`` for the clean run)."""
    bpda: bool
    """Whether the attack used straight-through gradients through the floor."""
    rng_seed: tuple[int, ...] = ()
    """Seed sequence of the attack's own random stream."""

    @property
    def returns(self) -> np.ndarray:
        return self.stats.returns

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Population standard deviation over episodes (``ddof=0``)."""
        return float(np.std(self.returns))

    @property
    def min(self) -> float:
        return float(np.min(self.returns))

    @property
    def max(self) -> float:
        return float(np.max(self.returns))

    @property
    def sem(self) -> float:
        """Standard error of the mean return."""
        return self.std / np.sqrt(max(1, len(self.returns) - 1))

    @property
    def exact_fraction(self) -> float | None:
        """Cell attack: share of steps searched exhaustively (``None`` for other attacks)."""
        if not self.stats.enumerated_steps:
            return None
        return self.stats.exact_steps / self.stats.enumerated_steps

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "attack": self.spec.kind.value if self.spec else "clean",
            "budget": self.spec.budget if self.spec else 0.0,
            "settings": self.spec.settings if self.spec else {},
            "mean": self.mean,
            "std": self.std,
            "min": self.min,
            "max": self.max,
            "returns": self.returns,
            "lengths": self.stats.lengths,
            "steps": self.stats.steps,
            "action_change_rate": self.stats.action_change_rate,
            "mean_perturbation": self.stats.mean_norm,
            "max_perturbation": self.stats.norm_max,
            "bpda": self.bpda,
            "exact_fraction": self.exact_fraction,
            "capped_episodes": self.stats.capped_episodes,
            "consistency": self.consistency.to_dict() if self.consistency else None,
            "rng_seed": list(self.rng_seed),
        }


@dataclass(frozen=True)
class AttackReport:
    """Everything an attack audit measured."""

    model: dict
    """The model card (:func:`sarob_audit.core.card.model_card`)."""
    env_id: str | None
    """Environment the episodes ran in."""
    threat: ThreatModel
    """Norm, weights and tolerance shared by every attack and by the consistency check."""
    episodes: int
    """Episodes per row."""
    seed: int
    """Episode ``i`` of every row is reset with ``seed + i``."""
    clean: RunResult
    """The unperturbed run (first row)."""
    results: tuple[RunResult, ...]
    """One row per requested attack and setting, in request order."""
    baselines: tuple[RunResult, ...] = ()
    """Random-noise runs added to sanity-check gradient attacks at their budgets."""
    warnings: tuple[str, ...] = ()
    """Sanity-check findings (gradient weaker than random, return rising with eps, violations)."""
    notes: tuple[str, ...] = ()
    """Informational messages (critic cache, non-exact cell steps)."""
    certificate_strategy: str = "global"
    """How the consistency check computed certificates."""
    artifacts: dict = field(default_factory=dict)
    """Facts about attack preparation, by label (e.g. the RS critic's cache file)."""
    timing: dict = field(default_factory=dict)
    """Wall-clock seconds, by phase and row."""

    @property
    def seeds(self) -> list[int]:
        return [self.seed + i for i in range(self.episodes)]

    @property
    def consistent(self) -> bool:
        return all(r.consistency is None or r.consistency.ok for r in self.rows)

    @property
    def rows(self) -> tuple[RunResult, ...]:
        return (self.clean, *self.results, *self.baselines)

    @property
    def bpda_attacks(self) -> list[str]:
        return [r.label for r in (*self.results, *self.baselines) if r.bpda]

    def result(self, label: str) -> RunResult:
        """The row with this label."""
        for r in self.rows:
            if r.label == label:
                return r
        raise KeyError(label)


def attack_document(report: AttackReport) -> dict[str, Any]:
    """The ``sarob-audit/attack`` JSON document of a report (see :mod:`sarob_audit.serialize`)."""
    violations = sum(r.consistency.violations for r in report.rows if r.consistency)
    checked = sum(r.consistency.checked for r in report.rows if r.consistency)
    return {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "model": report.model,
        "env_id": report.env_id,
        "threat_model": report.threat.to_dict(),
        "episodes": report.episodes,
        "seed": report.seed,
        "seeds": report.seeds,
        "std": "population standard deviation over episodes (ddof=0)",
        "clean": report.clean.to_dict(),
        "results": [r.to_dict() for r in report.results],
        "baselines": [r.to_dict() for r in report.baselines],
        "consistency": {
            "ok": violations == 0,
            "checked_steps": checked,
            "violations": violations,
            "certificate_strategy": report.certificate_strategy,
            "rule": "an action change needs ||delta|| >= the state's exact certificate",
        },
        "bpda": {
            "used": bool(report.bpda_attacks),
            "attacks": report.bpda_attacks,
            "method": BPDA_NOTE,
        },
        "warnings": list(report.warnings),
        "notes": list(report.notes),
        "artifacts": report.artifacts,
        "timing": report.timing,
    }
