"""What an audit produces, as typed results: certificates, attacks, maps and notes.

:class:`AuditResult` is the return value of :func:`sarob_audit.audit.pipeline.run_audit` and the
input of :func:`sarob_audit.reports.assemble.assemble`. Each part is typed to the edge and has
its own JSON codec: :class:`~sarob_audit.certify.document.CertifyRecord` (the ``certify --json``
document), :class:`~sarob_audit.attacks.document.AttackRecord` (the ``attack --json``
document), and :class:`Maps`. The module imports no torch, so renderers can use its types.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sarob_audit.attacks.document import AttackRecord
from sarob_audit.certify.document import Action, CertifyRecord
from sarob_audit.serialize import check_schema, decode, to_jsonable

SCHEMA = "sarob-audit/audit"
SCHEMA_VERSION = 1

#: Budgets whose certified fraction every audit lists (gates may add more).
DEFAULT_EPS = (0.01, 0.03, 0.05)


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


@dataclass(frozen=True)
class Note:
    """A sanity warning or a statement about something that is not exact."""

    level: str
    """``warning`` or ``info``."""
    text: str
    """One or two sentences."""


@dataclass(frozen=True)
class AuditResult:
    """Everything one audit computed (or read from saved documents), before any rendering."""

    certification: CertifyRecord
    """The certificates of the audited states."""
    attacks: AttackRecord | None
    """The attack suite's results; None when no attack was run."""
    maps: Maps | None
    """The maps; None when they could not be drawn (see :attr:`notes`)."""
    notes: tuple[Note, ...] = ()
    """What the pipeline noticed (states outside the grid, maps left out ...)."""
    file_sha256: str | None = None
    """SHA-256 of the checkpoint file's bytes, when the policy came from a file."""
    timing: dict[str, float] = field(default_factory=dict)
    """Wall-clock seconds by phase (volatile)."""

    def to_document(self) -> dict:
        """One JSON-ready document holding the certify and attack documents and the maps."""
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "certify": self.certification.to_document(),
            "attack": None if self.attacks is None else self.attacks.to_document(),
            "maps": to_jsonable(self.maps),
            "notes": to_jsonable(self.notes),
            "file_sha256": self.file_sha256,
            "timing": dict(self.timing),
        }

    @classmethod
    def from_document(cls, doc) -> AuditResult:
        """Read a document written by :meth:`to_document`, or raise ``ConfigError``."""
        doc = check_schema(
            doc, SCHEMA, SCHEMA_VERSION, "audit", "write it with AuditResult.to_document"
        )
        return cls(
            certification=CertifyRecord.from_document(doc["certify"]),
            attacks=None
            if doc.get("attack") is None
            else AttackRecord.from_document(doc["attack"]),
            maps=None if doc.get("maps") is None else decode(Maps, doc["maps"], "audit.maps"),
            notes=tuple(decode(Note, n, "audit.notes") for n in doc.get("notes") or ()),
            file_sha256=doc.get("file_sha256"),
            timing=dict(doc.get("timing") or {}),
        )
