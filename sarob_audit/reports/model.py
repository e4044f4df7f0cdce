"""The one model of an audit's results, which every report format renders.

An :class:`AuditReport` is a tree of frozen dataclasses that mirrors the report's sections in
order: verdict, threat model, model card, certification, maps, attacks, notes. It holds the
numbers exactly as certify and the attacks produced them (assembled from an
:class:`~sarob_audit.audit.results.AuditResult` by :mod:`sarob_audit.reports.assemble`), and nothing that a renderer would have to recompute.

It round-trips through JSON (``results.json``) with a schema name and version:
:meth:`AuditReport.to_document` and :meth:`AuditReport.from_document`. Everything that changes from run
to run although the inputs are the same (wall times, the creation time) lives in one separate
field, :attr:`AuditReport.volatile`, so two runs of the same model, seed and suite give the same
document apart from that field.

>>> AuditReport.from_document({"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "title": "t"})
Traceback (most recent call last):
sarob_audit.errors.ConfigError: results field results.verdict is missing
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# The sections the audit computes are its own types, shown here unchanged (and re-exported).
from sarob_audit.audit.results import (  # noqa: F401
    DEFAULT_EPS,
    BallView,
    FixedDim,
    Maps,
    MapSlice,
    Note,
    Region,
)
from sarob_audit.certify.document import Action, CertifiedAt, CertifiedState  # noqa: F401
from sarob_audit.serialize import check_schema, decode, encode

SCHEMA = "sarob-audit/report"
SCHEMA_VERSION = 1


# --------------------------------------------------------------------------- verdict
@dataclass(frozen=True)
class GateResult:
    """One CI gate evaluated against the results (see :mod:`sarob_audit.reports.gates`)."""

    text: str
    """The gate as written, normalised (for example ``certified@0.01>=0.9``)."""
    metric: str
    """What is compared, for example ``certified@0.01`` or ``return[pgd eps=0.05]``."""
    op: str
    """The comparison: ``>=``, ``>``, ``<=`` or ``<``."""
    threshold: str
    """The threshold exactly as written."""
    value: float
    """The full-precision value of the metric."""
    shown: str
    """The value as the report displays it; the comparison uses this rounded value."""
    passed: bool
    """Whether the displayed value satisfies the comparison."""


@dataclass(frozen=True)
class Check:
    """A check that is always on (for example the attack/certificate consistency check)."""

    name: str
    """Short name, for example ``consistency``."""
    passed: bool
    """Whether the check held."""
    value: str
    """The finding in a few words, for example ``0 violations``."""
    detail: str
    """One sentence saying what was checked and what was found."""


@dataclass(frozen=True)
class Verdict:
    """Whether the model passed, and why."""

    gates: tuple[GateResult, ...]
    """The user's gates, failing ones first."""
    checks: tuple[Check, ...]
    """Checks that are always on."""

    @property
    def failed(self) -> tuple[GateResult | Check, ...]:
        """Failing gates, then failing checks."""
        return tuple(g for g in self.gates if not g.passed) + tuple(
            c for c in self.checks if not c.passed
        )

    @property
    def passed(self) -> bool:
        """True when every gate and every check passed."""
        return not self.failed


# ----------------------------------------------------------------------- threat model
@dataclass(frozen=True)
class ThreatSection:
    """The threat model section: the run's :class:`~sarob_audit.core.threat.ThreatModel` in
    words and numbers, with the episodes and states it was applied to."""

    norm: str
    """The perturbation norm: ``inf``, ``2`` or ``1``."""
    weights: tuple[float, ...]
    """Per-dimension weights ``w``; a perturbation's size is ``||delta / w||_p``."""
    weights_kind: str
    """``unit`` (all 1), ``range`` (``U - L``, so eps is a fraction of each range) or ``custom``."""
    units: str
    """One sentence saying what a number ``eps`` means."""
    action_kind: str
    """``discrete`` or ``continuous``."""
    tau: float | None
    """Continuous actions: two actions are the same within this l_inf distance; None if discrete."""
    out_of_bounds: str
    """How states outside the grid bounds are treated."""
    bpda_attacks: tuple[str, ...]
    """Attacks that used a straight-through (BPDA) gradient through the abstraction layer."""
    episodes: int
    """Seeded episodes whose visited states were certified and which every attack replayed."""
    seed: int
    """Base seed: episode ``i`` is reset with ``seed + i``."""
    seeds: tuple[int, ...]
    """The episode seeds actually used."""
    states_source: str
    """Where the certified states came from, in words."""


# ------------------------------------------------------------------------- model card
@dataclass(frozen=True)
class GridInfo:
    """The abstraction grid."""

    low: tuple[float, ...]
    """Lower bound of each dimension."""
    high: tuple[float, ...]
    """Upper bound of each dimension."""
    granularity: tuple[float, ...]
    """Cell width of each dimension."""
    shape: tuple[int, ...]
    """Cells per dimension."""
    n_cells: int
    """Total number of cells."""
    labels: tuple[str, ...]
    """Name of each dimension (``s0``, ``s1`` ... when the environment names none)."""


@dataclass(frozen=True)
class ModelCard:
    """What was audited, and how the report was produced."""

    checkpoint: str
    """The checkpoint as named on the command line (a bundled name or a path)."""
    env_id: str | None
    """The gymnasium environment id the policy acts in."""
    algorithm: str | None
    """The training algorithm, from the checkpoint's provenance when recorded."""
    grid: GridInfo
    """Grid bounds, granularity and size."""
    action_semantics: str
    """How network outputs become actions, in words."""
    action_labels: tuple[str, ...] | None
    """Names of the discrete actions in index order, when known."""
    architecture: str
    """The network after the abstraction layer, in words."""
    provenance: dict[str, str]
    """Training provenance recorded in the checkpoint, values as text."""
    tensor_sha256: str
    """SHA-256 of the checkpoint's tensors (names, dtypes, shapes, bytes)."""
    file_sha256: str | None
    """SHA-256 of the checkpoint file's bytes; None when the policy did not come from a file."""
    versions: dict[str, str]
    """Versions of the tool and the libraries that computed the results."""
    command: str
    """The command line that produced the report."""


# ---------------------------------------------------------------------- certification
@dataclass(frozen=True)
class Certification:
    """Exact certificates of the visited states (the certify document's numbers)."""

    strategy: str
    """``global`` (full sweep) or ``local`` (outward search)."""
    exact: bool
    """Whether every certificate is exact."""
    not_exact: int
    """How many certificates are only lower bounds."""
    states: int
    """Number of certified states."""
    min: float | None
    """Smallest certificate."""
    median: float | None
    """Median certificate."""
    mean: float | None
    """Mean certificate (``inf`` if any is infinite)."""
    certified: tuple[CertifiedAt, ...]
    """Certified fraction at each requested budget."""
    radii: np.ndarray
    """Every state's certificate, in visiting order (float64, may hold ``inf``)."""
    smallest: tuple[CertifiedState, ...]
    """The states with the smallest certificates, smallest first."""

    def fraction_at(self, eps: float) -> float | None:
        """The certified fraction at ``eps`` if it was computed, else None."""
        for row in self.certified:
            if np.isclose(row.eps, eps, rtol=1e-12, atol=0.0):
                return row.fraction
        return None


# ---------------------------------------------------------------------------- attacks
@dataclass(frozen=True)
class AttackRow:
    """One attack at one budget, over the seeded episodes (one row of a Table-I-style table)."""

    attack: str
    """Attack kind, for example ``pgd``; ``clean`` for the unperturbed episodes."""
    label: str
    """The row's name as the attack run labels it, for example ``pgd eps=0.05 steps=50``."""
    params: dict[str, float]
    """Every numeric setting of the row, for example ``{"eps": 0.05, "steps": 50}``."""
    budget_name: str | None
    """Which setting is the budget (``eps``, or ``sigma`` for Gaussian noise); None when clean."""
    budget: float | None
    """The budget's value (the x-axis of the return-vs-budget curves)."""
    mean: float
    """Mean accumulated reward over episodes."""
    std: float
    """Standard deviation over episodes."""
    min: float
    """Worst episode."""
    returns: tuple[float, ...]
    """Each episode's accumulated reward, in seed order."""
    action_change_rate: float | None
    """Fraction of steps where the perturbation changed the policy's action."""
    mean_perturbation: float | None
    """Mean size of the applied perturbations, in the threat model's norm."""
    bpda: bool
    """Whether the attack used a straight-through gradient through the abstraction layer."""
    violations: int
    """Steps where the action changed under a perturbation smaller than the certificate."""


@dataclass(frozen=True)
class Attacks:
    """Results of the attack suite."""

    suite: str
    """The suite that was run (a file path or a built-in name)."""
    rows: tuple[AttackRow, ...]
    """The clean row first, then the attacks in suite order, then random-noise baselines."""
    consistency: Check
    """The always-on check: no action changed below its certificate."""
    warnings: tuple[str, ...]
    """Warnings about the suite as a whole (for example attacks weaker than random noise)."""


# ----------------------------------------------------------------------------- report
@dataclass(frozen=True)
class AuditReport:
    """Everything a report shows, in section order."""

    title: str
    """Heading of the report, usually the checkpoint's name."""
    verdict: Verdict
    """1. Gates and checks."""
    threat_model: ThreatSection
    """2. Threat model."""
    model: ModelCard
    """3. Model card."""
    certification: Certification
    """4. Certification."""
    maps: Maps | None
    """5. Maps; None when the grid was too large to sweep."""
    attacks: Attacks | None
    """6. Attacks; None when no attack was run."""
    notes: tuple[Note, ...]
    """7. Notes."""
    volatile: dict[str, Any] = field(default_factory=dict)
    """Run-dependent values kept apart: ``generated_at`` and ``timing`` (seconds)."""

    @property
    def passed(self) -> bool:
        return self.verdict.passed

    def to_document(self) -> dict:
        """The JSON-ready document (``results.json``); infinities as ``"inf"``."""
        return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, **encode(self)}

    @classmethod
    def from_document(cls, data) -> AuditReport:
        """Read a document written by :meth:`to_document`, or raise ``ConfigError``."""
        check_schema(
            data, SCHEMA, SCHEMA_VERSION, "results", "regenerate it with sarob-audit report"
        )
        body = {k: v for k, v in data.items() if k not in ("schema", "schema_version")}
        return decode(cls, body, "results")
