"""The typed results of an image audit (torch-free: the report renders them).

An :class:`ImageAuditResult` holds, for the audited frames, the certified intervals (pixel
units) and per budget the ACR (certified share), the truncated mean radius and the pixels that can change
cell; the attacks' action-change rates per budget; optional attacked episodes; and a few frames
with the PGD perturbation for the figures. ``to_document`` is its JSON form.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

SCHEMA = "sarob-audit/image-audit"
SCHEMA_VERSION = 2


@dataclass(frozen=True)
class BudgetRow:
    """The certificates at one budget."""

    eps_pixels: float
    certified: float
    """ACR@eps, the certified action rate: the share of frames whose lower bound exceeds the
    budget (no perturbation of at most eps changes their action)."""
    mean_radius: float
    """``mean(min(lower, eps))`` in pixel units."""
    changeable_mean: float
    """Mean number of pixels per frame that can change cell within the budget."""


@dataclass(frozen=True)
class AttackRow:
    """One attack at one budget over the audited frames."""

    attack: str
    """``pgd`` (with BPDA), ``gaussian`` (sigma = budget) or ``uniform`` (in the l_inf box)."""
    eps_pixels: float
    changed: float
    """Fraction of frames whose action the attack changed."""
    mean_linf: float
    """Mean l_inf size of the perturbations, pixel units."""


@dataclass(frozen=True)
class EpisodeRow:
    """Seeded episodes of the environment, clean or under an attack at a budget."""

    attack: str
    eps_pixels: float
    mean_return: float
    std_return: float
    episodes: int
    steps: int
    steps_per_second: float
    action_change_rate: float


@dataclass(frozen=True)
class FigureFrame:
    """One frame for the report's figures (arrays ``(C, H, W)``)."""

    index: int
    frame: np.ndarray
    changeable: np.ndarray
    """``(len(budgets), C, H, W)`` bool: pixels that can change cell at each budget."""
    pgd: np.ndarray
    """The PGD frame at the largest budget."""
    action: int
    pgd_action: int
    q_clean: list[float]
    q_pgd: list[float]


@dataclass(frozen=True)
class ImageAuditResult:
    """Everything an image report shows."""

    model: dict
    """Path, sha256, env id, grid description."""
    frames_source: str
    budgets: tuple[float, ...]
    lower: np.ndarray
    upper: np.ndarray
    actions: np.ndarray
    relaxation: str
    r_max: float
    certify_seconds: float
    rows: list[BudgetRow]
    attacks: list[AttackRow]
    episodes: list[EpisodeRow] = field(default_factory=list)
    figures: list[FigureFrame] = field(default_factory=list)
    consistency_violations: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def exact(self) -> int:
        return int((self.lower == self.upper).sum())

    def to_document(self) -> dict:
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "model": self.model,
            "frames": {"count": len(self.lower), "source": self.frames_source},
            "budgets_pixels": list(self.budgets),
            "relaxation": self.relaxation,
            "r_max": self.r_max,
            "certify_seconds": self.certify_seconds,
            "intervals": [
                {"action": int(a), "lower": float(lo), "upper": _num(up)}
                for a, lo, up in zip(self.actions, self.lower, self.upper)
            ],
            "exact": self.exact,
            "certificates": [asdict(r) for r in self.rows],
            "attacks": [asdict(r) for r in self.attacks],
            "episodes": [asdict(r) for r in self.episodes],
            "consistency_violations": self.consistency_violations,
            "notes": list(self.notes),
        }


def _num(x: float):
    return None if not np.isfinite(x) else float(x)
