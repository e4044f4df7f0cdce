"""The one model of an audit's results, which every report format renders.

An :class:`AuditReport` is a tree of frozen dataclasses that mirrors the report's sections in
order: verdict, threat model, model card, certification, maps, attacks, notes. It holds the
numbers exactly as certify and the attacks produced them (it is assembled from their documents
by :mod:`sarob_audit.audit.pipeline`), and nothing that a renderer would have to recompute.

It round-trips through JSON (``results.json``) with a schema name and version:
:meth:`AuditReport.to_dict` and :meth:`AuditReport.from_dict`. Everything that changes from run
to run although the inputs are the same (wall times, the creation time) lives in one separate
field, :attr:`AuditReport.volatile`, so two runs of the same model, seed and suite give the same
document apart from that field.

>>> r = AuditReport.from_dict(AuditReport.from_dict(example_dict()).to_dict())
>>> r.certification.certified[0].fraction
0.75
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Union

import numpy as np

from sarob_audit.errors import ConfigError
from sarob_audit.serialize import to_jsonable

SCHEMA = "sarob-audit/report"
SCHEMA_VERSION = 1

#: Budgets whose certified fraction every report lists (gates may add more).
DEFAULT_EPS = (0.01, 0.03, 0.05)

#: A discrete action (its index) or a continuous one (its vector).
Action = int | tuple[float, ...]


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
class ThreatModel:
    """What an adversary may do, and how it is measured."""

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
class CertifiedAt:
    """Certified fraction at one budget."""

    eps: float
    """The budget."""
    fraction: float
    """Fraction of visited states whose certificate exceeds ``eps``."""


@dataclass(frozen=True)
class CertifiedState:
    """One visited state with a small certificate, and the witness that sets it."""

    index: int
    """Position of the state among the visited states."""
    state: tuple[float, ...]
    """The state."""
    cell: tuple[int, ...]
    """Its grid cell."""
    action: Action
    """Its action."""
    radius: float
    """Its certificate ``eps_bar(s)`` (``inf`` when no cell's action differs)."""
    exact: bool
    """Whether the radius is exact (False: a sound lower bound)."""
    witness: tuple[float, ...] | None
    """The nearest state whose action differs; None when there is none."""
    witness_action: Action | None
    """The action at the witness."""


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


# ------------------------------------------------------------------------------- maps
@dataclass(frozen=True)
class FixedDim:
    """A dimension held fixed in a 2-D slice of a higher-dimensional grid."""

    dim: int
    """The dimension."""
    label: str
    """Its name."""
    cell: int
    """The cell index it is fixed at."""
    low: float
    """Lower edge of that cell."""
    high: float
    """Upper edge of that cell."""


@dataclass(frozen=True)
class MapSlice:
    """Actions, regions and certificates on a 2-D plane of cells."""

    dims: tuple[int, int]
    """The two grid dimensions shown (x, then y)."""
    x_edges: tuple[float, ...]
    """Cell edges along x."""
    y_edges: tuple[float, ...]
    """Cell edges along y."""
    fixed: tuple[FixedDim, ...]
    """The other dimensions and the cell each is fixed at (empty for a 2-D grid)."""
    through: int | None
    """Index of the visited state the slice passes through, if any."""
    actions: np.ndarray
    """Action of each cell, ``(K_x, K_y)`` (discrete: indices; continuous: first component)."""
    regions: np.ndarray | None
    """Same-action region number of each cell ``(K_x, K_y)``; None for continuous actions."""
    certificates: np.ndarray | None
    """Certificate of each cell centre ``(K_x, K_y)``; None when it was not computed."""


@dataclass(frozen=True)
class Region:
    """One connected same-action region of the whole grid."""

    id: int
    """Region number."""
    action: int
    """Its action."""
    size: int
    """Its number of cells."""


@dataclass(frozen=True)
class BallView:
    """A chosen state drawn with its l_inf and l_2 certificate balls and their witnesses."""

    index: int
    """Position of the state among the visited states."""
    dims: tuple[int, int]
    """The two dimensions drawn."""
    state: tuple[float, ...]
    """The state."""
    action: Action
    """Its action."""
    weights: tuple[float, ...]
    """Norm weights (a ball of radius ``r`` has semi-axis ``r * w_i``)."""
    radius_inf: float
    """Its l_inf certificate."""
    witness_inf: tuple[float, ...] | None
    """The l_inf witness."""
    radius_2: float
    """Its l_2 certificate."""
    witness_2: tuple[float, ...] | None
    """The l_2 witness."""


@dataclass(frozen=True)
class Maps:
    """The paper's Fig. 1 views of the policy over its grid."""

    slices: tuple[MapSlice, ...]
    """One map for a 2-D grid; slices through chosen states otherwise."""
    dims_reason: str
    """Why these two dimensions are shown."""
    region_count: int
    """Number of same-action regions in the whole grid (0 when not computed)."""
    regions: tuple[Region, ...]
    """The largest regions, largest first."""
    ball: BallView | None
    """The state drawn with its certificate balls, when one has a finite certificate."""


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


# ------------------------------------------------------------------------------ notes
@dataclass(frozen=True)
class Note:
    """A sanity warning or a statement about something that is not exact."""

    level: str
    """``warning`` or ``info``."""
    text: str
    """One or two sentences."""


# ----------------------------------------------------------------------------- report
@dataclass(frozen=True)
class AuditReport:
    """Everything a report shows, in section order."""

    title: str
    """Heading of the report, usually the checkpoint's name."""
    verdict: Verdict
    """1. Gates and checks."""
    threat_model: ThreatModel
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

    def to_dict(self) -> dict:
        """The JSON-ready document (``results.json``); infinities as ``"inf"``."""
        body = to_jsonable(dataclasses.asdict(self))
        return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, **body}

    @classmethod
    def from_dict(cls, data: dict) -> AuditReport:
        """Read a document written by :meth:`to_dict`, or raise :class:`ConfigError`."""
        if not isinstance(data, dict):
            raise ConfigError("results document is not a JSON object: pass a results.json file")
        schema, version = data.get("schema"), data.get("schema_version")
        if schema != SCHEMA or version != SCHEMA_VERSION:
            raise ConfigError(
                f"results document has schema {schema!r} version {version!r}, expected "
                f"{SCHEMA!r} version {SCHEMA_VERSION}: regenerate it with sarob-audit report"
            )
        body = {k: v for k, v in data.items() if k not in ("schema", "schema_version")}
        return _decode(cls, body, "results")


# ------------------------------------------------------------------ decoding helpers
def _float(value, where: str) -> float:
    if value is None:
        return float("nan")
    if isinstance(value, str) and value in ("inf", "-inf"):
        return float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"results field {where} should be a number, got {value!r}")
    return float(value)


def _array(value, where: str) -> np.ndarray:
    def conv(v):
        if isinstance(v, list):
            return [conv(u) for u in v]
        return _float(v, where)

    arr = np.asarray(conv(value), dtype=np.float64)
    if arr.size and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)) and _all_ints(value):
        return arr.astype(np.int64)
    return arr


def _all_ints(value) -> bool:
    if isinstance(value, list):
        return all(_all_ints(v) for v in value)
    return isinstance(value, int) and not isinstance(value, bool)


def _decode(tp, value, where: str):
    """Build a value of type ``tp`` from JSON data, naming the field on a mismatch."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            return _decode(options[0], value, where)
        # Action: an int, or a list of floats.
        want = tuple if isinstance(value, list) else int
        for a in options:
            if (typing.get_origin(a) or a) is want:
                return _decode(a, value, where)
        raise ConfigError(f"results field {where} has an unexpected value {value!r}")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(
                f"results field {where} should be an object, got {type(value).__name__}"
            )
        hints = typing.get_type_hints(tp)
        kwargs = {}
        for f in dataclasses.fields(tp):
            if f.name not in value:
                if (
                    f.default is not dataclasses.MISSING
                    or f.default_factory is not dataclasses.MISSING
                ):
                    continue
                raise ConfigError(f"results field {where}.{f.name} is missing")
            kwargs[f.name] = _decode(hints[f.name], value[f.name], f"{where}.{f.name}")
        return tp(**kwargs)
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"results field {where} should be a list, got {value!r}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_decode(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"results field {where} should have {len(args)} entries")
        return tuple(_decode(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"results field {where} should be an object")
        args = typing.get_args(tp)
        if args and args[1] is float:
            return {k: _float(v, f"{where}.{k}") for k, v in value.items()}
        if args and args[1] is str:
            return {k: str(v) for k, v in value.items()}
        return dict(value)
    if tp is np.ndarray:
        if not isinstance(value, list):
            raise ConfigError(f"results field {where} should be a list of numbers")
        return _array(value, where)
    if tp is float:
        return _float(value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"results field {where} should be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"results field {where} should be an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"results field {where} should be text, got {value!r}")
        return value
    if tp is Any:
        return value
    raise TypeError(f"cannot decode type {tp!r}")  # a programming error, not a user error


def example_dict() -> dict:
    """A tiny hand-made results document (used by doctests and the schema test)."""
    grid = {
        "low": [0.0, 0.0],
        "high": [1.0, 1.0],
        "granularity": [0.5, 0.5],
        "shape": [2, 2],
        "n_cells": 4,
        "labels": ["x", "y"],
    }
    return {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "title": "tiny",
        "verdict": {"gates": [], "checks": []},
        "threat_model": {
            "norm": "inf",
            "weights": [1.0, 1.0],
            "weights_kind": "unit",
            "units": "eps is measured as ||delta / w||_p",
            "action_kind": "discrete",
            "tau": None,
            "out_of_bounds": "clamped",
            "bpda_attacks": [],
            "episodes": 1,
            "seed": 0,
            "seeds": [0],
            "states_source": "4 given states",
        },
        "model": {
            "checkpoint": "tiny.pt",
            "env_id": None,
            "algorithm": None,
            "grid": grid,
            "action_semantics": "discrete, 2 actions",
            "action_labels": None,
            "architecture": "mlp 4-2",
            "provenance": {},
            "tensor_sha256": "0" * 64,
            "file_sha256": None,
            "versions": {},
            "command": "sarob-audit report tiny.pt",
        },
        "certification": {
            "strategy": "global",
            "exact": True,
            "not_exact": 0,
            "states": 4,
            "min": 0.25,
            "median": 0.25,
            "mean": "inf",
            "certified": [{"eps": 0.1, "fraction": 0.75}],
            "radii": [0.25, 0.05, "inf", 0.25],
            "smallest": [],
        },
        "maps": None,
        "attacks": None,
        "notes": [],
        "volatile": {},
    }
