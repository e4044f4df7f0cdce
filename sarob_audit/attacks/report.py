"""The attack audit's result model and its schema-versioned JSON document.

:class:`AttackReport` holds everything one ``run_attacks`` call measured; :func:`attack_record`
turns it into the typed :class:`~sarob_audit.attacks.document.AttackRecord`, and
:func:`attack_document` into the ``sarob-audit/attack`` document that ``sarob-audit attack --json`` prints and
that reports embed. Wall-clock timing lives in its own ``timing`` field, so two runs with the same
seed give documents that are equal everywhere else.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from sarob_audit.attacks.document import BPDA_NOTE as BPDA_NOTE  # re-exported
from sarob_audit.attacks.document import SCHEMA as SCHEMA
from sarob_audit.attacks.document import SCHEMA_VERSION as SCHEMA_VERSION
from sarob_audit.attacks.document import AttackRecord, AttackRowRecord, AttackRun, RowCheck
from sarob_audit.attacks.episodes import EpisodeStats
from sarob_audit.attacks.settings import AttackSpec


@dataclass(frozen=True)
class RunResult:
    """One row of the audit: the clean run, or one attack at one setting."""

    label: str
    """``clean`` or e.g. ``pgd eps=0.05 steps=50``."""
    spec: AttackSpec | None
    """The attack and its settings (``None`` for the clean run)."""
    stats: EpisodeStats
    """Per-episode returns and the per-step tallies."""
    consistency: RowCheck | None
    """The certificate consistency check (``None`` for the clean run)."""
    bpda: bool
    """Whether the attack used straight-through gradients through the floor."""
    rng_seed: tuple[int, ...] = ()
    """Seed sequence of the attack's own random stream (episode ``i`` draws from its child ``i``)."""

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

    def to_record(self) -> AttackRowRecord:
        """The row as the attack document records it."""
        stats = self.stats
        return AttackRowRecord(
            label=self.label,
            attack=self.spec.kind.value if self.spec else "clean",
            budget=self.spec.budget if self.spec else 0.0,
            settings=self.spec.settings if self.spec else {},
            mean=self.mean,
            std=self.std,
            min=self.min,
            max=self.max,
            returns=tuple(float(v) for v in self.returns),
            lengths=tuple(int(v) for v in stats.lengths),
            steps=int(stats.steps),
            action_change_rate=stats.action_change_rate,
            mean_perturbation=stats.mean_norm,
            max_perturbation=stats.norm_max,
            bpda=self.bpda,
            exact_fraction=self.exact_fraction,
            capped_episodes=int(stats.capped_episodes),
            consistency=self.consistency,
            rng_seed=tuple(int(v) for v in self.rng_seed),
        )


@dataclass(frozen=True, kw_only=True)
class AttackReport(AttackRun):
    """Everything an attack audit measured: the shared fields of :class:`AttackRun` and its rows."""

    clean: RunResult
    """The unperturbed run (first row)."""
    results: tuple[RunResult, ...]
    """One row per requested attack and setting, in request order."""
    baselines: tuple[RunResult, ...] = ()
    """Random-noise runs added to sanity-check gradient attacks at their budgets."""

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

    def to_document(self) -> dict[str, Any]:
        """The ``sarob-audit/attack`` document (read back as an
        :class:`~sarob_audit.attacks.document.AttackRecord`)."""
        return attack_record(self).to_document()

    def result(self, label: str) -> RunResult:
        """The row with this label."""
        for r in self.rows:
            if r.label == label:
                return r
        raise KeyError(label)


def attack_record(report: AttackReport) -> AttackRecord:
    """The typed record of a report (what the ``sarob-audit/attack`` document holds)."""
    checks = [r.consistency for r in report.rows if r.consistency]
    return AttackRecord(
        **{f.name: getattr(report, f.name) for f in fields(AttackRun)},
        seeds=tuple(report.seeds),
        clean=report.clean.to_record(),
        results=tuple(r.to_record() for r in report.results),
        baselines=tuple(r.to_record() for r in report.baselines),
        checked_steps=sum(c.checked for c in checks),
        violations=sum(c.violations for c in checks),
        bpda_attacks=tuple(report.bpda_attacks),
    )


def attack_document(report: AttackReport) -> dict[str, Any]:
    """The ``sarob-audit/attack`` JSON document of a report (see :mod:`sarob_audit.serialize`)."""
    return report.to_document()
