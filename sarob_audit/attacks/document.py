"""The attack audit as a typed record, and its schema-versioned ``sarob-audit/attack`` document.

:class:`AttackRecord` holds every number one ``run_attacks`` call reports, row by row
(:class:`AttackRowRecord`). ``attack --json`` prints :meth:`AttackRecord.to_document`;
``report --attack-json`` reads it back with :meth:`AttackRecord.from_document`, so a report's
attack numbers are the attack numbers. Wall-clock timing lives in its own ``timing`` field, so two
runs with the same seed give documents that are equal everywhere else. The module imports no
torch (re-rendering and decoding need none).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sarob_audit.attacks.kinds import AttackKind
from sarob_audit.core.threat import ThreatModel
from sarob_audit.serialize import decode, decode_document, encode

SCHEMA = "sarob-audit/attack"
SCHEMA_VERSION = 1

BPDA_NOTE = (
    "gradient attacks differentiate through the abstraction layer's floor with a straight-through "
    "(BPDA) backward pass; candidates are judged with the true forward pass and the best iterate is kept"
)

STD_NOTE = "population standard deviation over episodes (ddof=0)"
RULE = "an action change needs ||delta|| >= the state's exact certificate"


def numeric_settings(settings: dict) -> dict[str, float]:
    """The settings a gate selector can name: the numbers (booleans and words left out)."""
    return {
        k: float(v)
        for k, v in settings.items()
        if isinstance(v, (int, float)) and not isinstance(v, bool)
    }


@dataclass(frozen=True)
class Violation:
    """An action change with a perturbation smaller than the state's certificate."""

    state: np.ndarray
    """The true state ``(n,)``."""
    perturbed: np.ndarray
    """The observation the policy saw ``(n,)``."""
    size: float
    """``||perturbed - state||`` in the threat model's norm."""
    radius: float
    """The state's certificate ``eps_bar(state)``."""


@dataclass(frozen=True)
class RowCheck:
    """The certificate consistency check of one attacked row."""

    steps: int
    """Attacked steps seen."""
    checked: int
    """Steps whose action changed, each certified and compared."""
    violations: int
    """Changes below the certificate (should always be 0)."""
    min_margin: float
    """Smallest ``size - radius`` over the checked steps (``inf`` when none was checked)."""
    examples: tuple[Violation, ...] = ()
    """The first few violations in full."""

    @property
    def ok(self) -> bool:
        return self.violations == 0

    def to_document(self) -> dict:
        return {"ok": self.ok, **encode(self)}


@dataclass(frozen=True)
class AttackRowRecord:
    """One row: the clean run, or one attack at one setting, over the seeded episodes."""

    label: str
    """``clean`` or e.g. ``pgd eps=0.05 steps=50``."""
    attack: str
    """The attack kind's value, or ``clean``."""
    budget: float
    """The budget setting's value (``eps``, or ``sigma`` for Gaussian noise); 0 when clean."""
    settings: dict[str, Any]
    """Every setting of the attack (empty when clean)."""
    mean: float
    """Mean accumulated reward."""
    std: float
    """Population standard deviation of the reward."""
    min: float
    """Worst episode."""
    max: float
    """Best episode."""
    returns: tuple[float, ...]
    """Each episode's reward, in seed order."""
    lengths: tuple[int, ...]
    """Each episode's length."""
    steps: int
    """Steps over all episodes."""
    action_change_rate: float | None
    """Share of steps where the perturbation changed the action."""
    mean_perturbation: float | None
    """Mean size of the applied perturbations."""
    max_perturbation: float | None
    """Largest applied perturbation."""
    bpda: bool
    """Whether straight-through gradients went through the floor."""
    exact_fraction: float | None
    """Cell attack: share of steps searched exhaustively."""
    capped_episodes: int
    """Episodes stopped at the step cap."""
    consistency: RowCheck | None
    """The certificate check (None for the clean run)."""
    rng_seed: tuple[int, ...] = ()
    """Seed sequence of the attack's own random stream."""

    @property
    def numeric_settings(self) -> dict[str, float]:
        return numeric_settings(self.settings)

    @property
    def violations(self) -> int:
        return self.consistency.violations if self.consistency else 0


@dataclass(frozen=True, kw_only=True)
class AttackRun:
    """What an attack audit reports besides its rows: the fields that the measured
    :class:`~sarob_audit.attacks.report.AttackReport` and the typed :class:`AttackRecord` share."""

    model: dict
    """The model card (:func:`sarob_audit.core.card.model_card`), JSON-ready."""
    env_id: str | None
    """Environment the episodes ran in."""
    threat: ThreatModel
    """Norm, weights and tolerance shared by every attack and the consistency check."""
    episodes: int
    """Episodes per row."""
    seed: int
    """Episode ``i`` of every row is reset with ``seed + i``."""
    warnings: tuple[str, ...] = ()
    """Sanity-check findings (gradient weaker than random, return rising with eps, violations)."""
    notes: tuple[str, ...] = ()
    """Informational messages (critic cache, non-exact cell steps)."""
    certificate_strategy: str = "global"
    """How the consistency check computed certificates."""
    artifacts: dict = field(default_factory=dict)
    """Facts about attack preparation, by label (e.g. the RS critic's cache file)."""
    timing: dict = field(default_factory=dict)
    """Wall-clock seconds, by phase and row (volatile)."""


@dataclass(frozen=True, kw_only=True)
class AttackRecord(AttackRun):
    """Everything an attack audit reports (the ``sarob-audit/attack`` document, typed)."""

    seeds: tuple[int, ...]
    """The episode seeds."""
    clean: AttackRowRecord
    """The unperturbed run."""
    results: tuple[AttackRowRecord, ...]
    """One row per requested attack and setting, in request order."""
    baselines: tuple[AttackRowRecord, ...]
    """Random-noise rows added to sanity-check gradient attacks."""
    checked_steps: int | None
    """Action changes checked against exact certificates, over all rows."""
    violations: int
    """Action changes below a certificate, over all rows (should be 0)."""
    bpda_attacks: tuple[str, ...]
    """Labels of the rows that used straight-through gradients."""
    suite: str | None = None
    """The suite's name as a report shows it (set by the audit pipeline)."""

    @property
    def rows(self) -> tuple[AttackRowRecord, ...]:
        """The clean row, the attacks, then the baselines."""
        return (self.clean, *self.results, *self.baselines)

    def to_document(self) -> dict:
        """The ``sarob-audit/attack`` document."""
        tm = self.threat
        doc = {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "model": self.model,
            "env_id": self.env_id,
            "threat_model": {
                "norm": tm.norm.value,
                "norm_label": tm.norm.label,
                "weights": list(tm.weights),
                "weights_kind": tm.weights_kind.value,
                "units": tm.units,
                "tau": tm.tau,
            },
            "episodes": self.episodes,
            "seed": self.seed,
            "seeds": list(self.seeds),
            "std": STD_NOTE,
            "clean": encode(self.clean),
            "results": [encode(r) for r in self.results],
            "baselines": [encode(r) for r in self.baselines],
            "consistency": {
                "ok": self.violations == 0,
                "checked_steps": self.checked_steps,
                "violations": self.violations,
                "certificate_strategy": self.certificate_strategy,
                "rule": RULE,
            },
            "bpda": {
                "used": bool(self.bpda_attacks),
                "attacks": list(self.bpda_attacks),
                "method": BPDA_NOTE,
            },
            "warnings": list(self.warnings),
            "notes": list(self.notes),
            "artifacts": self.artifacts,
            "timing": self.timing,
        }
        if self.suite is not None:
            doc["suite"] = self.suite
        return doc

    @classmethod
    def from_document(cls, doc) -> AttackRecord:
        """Read an ``attack --json`` document, or raise ``ConfigError``."""
        fix = "produce it with sarob-audit attack --json"
        return decode_document(doc, SCHEMA, SCHEMA_VERSION, "attack", fix, cls._decode)

    @classmethod
    def _decode(cls, doc: dict) -> AttackRecord:
        tm = doc.get("threat_model") or {}
        rows = _rows(doc["results"], "attack.results")
        baselines = _rows(doc.get("baselines", []), "attack.baselines")
        (clean,) = _rows([doc["clean"]], "attack.clean")
        cons = doc.get("consistency") or {}
        violations = cons.get("violations")
        if violations is None:
            violations = sum(r.violations for r in (clean, *rows, *baselines))
        checked = cons.get("checked_steps")
        return cls(
            model=doc.get("model") or {},
            env_id=doc.get("env_id"),
            threat=ThreatModel.from_document({"norm": "inf", "weights": [], **tm}),
            episodes=int(doc["episodes"]),
            seed=int(doc["seed"]),
            seeds=tuple(int(s) for s in doc.get("seeds", ())),
            clean=clean,
            results=rows,
            baselines=baselines,
            checked_steps=None if checked is None else int(checked),
            violations=int(violations),
            certificate_strategy=str(cons.get("certificate_strategy", "global")),
            bpda_attacks=tuple(str(a) for a in (doc.get("bpda") or {}).get("attacks", ())),
            warnings=tuple(str(w) for w in doc.get("warnings") or ()),
            notes=tuple(str(n) for n in doc.get("notes") or ()),
            artifacts=dict(doc.get("artifacts") or {}),
            timing=doc.get("timing") or {},
            suite=doc.get("suite"),
        )


def _rows(values, where: str) -> tuple[AttackRowRecord, ...]:
    rows = decode(tuple[AttackRowRecord, ...], values, where)
    for r in rows:
        if r.attack != "clean":
            AttackKind(r.attack)  # an unknown kind is a ValueError: a malformed document
    return rows
