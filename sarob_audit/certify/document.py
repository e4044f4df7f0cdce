"""The certify result as one typed record, and its schema-versioned JSON document.

:class:`CertifyRecord` holds what ``sarob-audit certify`` reports about a batch of certificates:
the model card, the threat model, where the states came from, the summary, the smallest
certificates with their witnesses and every state's radius. ``certify --json`` prints
:meth:`CertifyRecord.to_document`; ``report --certify-json`` reads it back with
:meth:`CertifyRecord.from_document`, so a report's certification numbers are the certify
numbers. Infinite radii are written ``"inf"``. The module imports no torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sarob_audit.core.threat import ThreatModel
from sarob_audit.serialize import decode_document, from_json_number

if TYPE_CHECKING:
    from sarob_audit.certify.certificate import Certificates
    from sarob_audit.core.policy import AbstractPolicy

SCHEMA = "sarob-audit/certify"
SCHEMA_VERSION = 1

OUT_OF_BOUNDS = "clamped into the edge cells; edge-cell regions extend to infinity outwards"

#: The document's one-line reading of ``eps``.
UNITS = "eps is measured as ||delta / w||_p"

#: Relative tolerance at which a lower and an upper bound count as meeting ("tight").
TIGHT_RTOL = 1e-3


def is_tight(lower, upper, rtol: float = TIGHT_RTOL) -> np.ndarray:
    """``(B,)`` whether ``lower`` and ``upper`` meet: ``upper - lower <= rtol * upper``."""
    lower, upper = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.isfinite(upper) & (upper - lower <= rtol * upper)


#: The definition of the certified action rate, stated once in every document that reports it.
ACR_DEFINITION = (
    "ACR@eps (certified action rate, as in SA-DQN and RADIAL-RL): the share of visited states "
    "whose certificate's lower bound exceeds eps; for exact certificates the lower bound is the "
    "certificate itself"
)

#: What the interval of a plain policy's certificate means, in words.
PLAIN_INTERVAL = (
    "certified interval: lower bound (sound, from bound propagation over the input box with "
    "input splitting; for l_2 and l_1 the ball's bounding box, sound but loose) <= eps_bar(s) "
    "<= upper bound (the distance of a verified adversarial example; inf if none was found); "
    "never exact"
)


def not_exact_note(strategy, count: int) -> str:
    """One line on the ``count`` certificates of a run that are not exact, and what to raise."""
    strategy = str(getattr(strategy, "value", strategy))
    if strategy == "bab":
        return (
            f"{count} certificates are certified intervals (lower bound <= eps_bar <= upper "
            "bound), not exact values (the bab strategy's per-state budget ran out): raise "
            "--seconds-budget, --box-budget or --cell-budget for exact values"
        )
    return (
        f"{count} certificates are sound lower bounds, not exact values (the local strategy's "
        "cell budget ran out): raise --cell-budget for exact values"
    )


#: A discrete action (its index) or a continuous one (its vector).
Action = int | tuple[float, ...]


def smallest(certs: Certificates, top: int) -> list[int]:
    """Indices of the ``top`` states with the smallest certificates (stable order)."""
    return [int(i) for i in np.argsort(certs.radius, kind="stable")[:top]]


def _action(value) -> Action:
    if isinstance(value, (list, tuple, np.ndarray)):
        return tuple(from_json_number(v) for v in value)
    return int(value)


def _vector(value) -> tuple[float, ...] | None:
    return None if value is None else tuple(from_json_number(v) for v in value)


def _optional(value) -> float | None:
    return None if value is None else from_json_number(value)


@dataclass(frozen=True)
class CertifiedAt:
    """Certified fraction at one budget."""

    eps: float
    """The budget."""
    fraction: float
    """Fraction of the states whose certificate exceeds ``eps``."""


@dataclass(frozen=True)
class AcrAt:
    """Certified action rate at one budget."""

    eps: float
    """The budget."""
    rate: float
    """Share of the states whose certificate's lower bound exceeds ``eps``."""


@dataclass(frozen=True)
class CertifiedState:
    """One state with a small certificate, and the witness that sets it."""

    index: int
    """Position of the state among the certified states."""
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
    upper: float = float("inf")
    """Upper bound of the certificate: the witness's distance (``radius`` when exact)."""

    def to_document(self) -> dict:
        return {
            "upper": self.upper,
            "index": self.index,
            "state": list(self.state),
            "cell": list(self.cell),
            "action": list(self.action) if isinstance(self.action, tuple) else self.action,
            "radius": self.radius,
            "exact": self.exact,
            "witness": None if self.witness is None else list(self.witness),
            "witness_action": list(self.witness_action)
            if isinstance(self.witness_action, tuple)
            else self.witness_action,
        }

    @classmethod
    def from_document(cls, r: dict) -> CertifiedState:
        return cls(
            index=int(r["index"]),
            state=_vector(r["state"]),
            cell=tuple(int(v) for v in r["cell"]),
            action=_action(r["action"]),
            radius=from_json_number(r["radius"]),
            exact=bool(r["exact"]),
            witness=_vector(r.get("witness")),
            witness_action=None
            if r.get("witness_action") is None
            else _action(r["witness_action"]),
            upper=from_json_number(r["upper"])
            if "upper" in r
            else (from_json_number(r["radius"]) if r["exact"] else float("inf")),
        )


@dataclass(frozen=True)
class StatesSource:
    """Where certified states came from: seeded episodes or a file."""

    kind: str
    """``episodes`` or ``file``."""
    env_id: str | None = None
    """Episodes: the environment."""
    episodes: int = 0
    """Episodes: how many were run."""
    seed: int = 0
    """Episodes: episode ``i`` was reset with ``seed + i``."""
    seeds: tuple[int, ...] = ()
    """Episodes: the seeds used."""
    mean_return: float | None = None
    """Episodes: the policy's mean return in them."""
    path: str | None = None
    """File: its path as given."""

    @property
    def is_episodes(self) -> bool:
        return self.kind == "episodes"

    def to_document(self) -> dict:
        if not self.is_episodes:
            return {"kind": self.kind, "path": self.path}
        return {
            "kind": "episodes",
            "env_id": self.env_id,
            "episodes": self.episodes,
            "seed": self.seed,
            "seeds": list(self.seeds),
            "mean_return": self.mean_return,
        }

    @classmethod
    def from_document(cls, src: dict | None) -> StatesSource:
        src = src or {}
        if src.get("kind") != "episodes":
            return cls(str(src.get("kind", "file")), path=src.get("path"))
        return cls(
            "episodes",
            env_id=src.get("env_id"),
            episodes=int(src["episodes"]),
            seed=int(src["seed"]),
            seeds=tuple(int(s) for s in src["seeds"]),
            mean_return=_optional(src.get("mean_return")),
        )


@dataclass(frozen=True)
class RegionSummary:
    """Same-action regions of the swept grid (discrete actions)."""

    count: int
    """Number of connected same-action regions."""
    largest: tuple[tuple[int, int, int], ...]
    """``(region, action, cells)`` of the largest ones, largest first."""


@dataclass(frozen=True)
class CertifyRecord:
    """Everything ``certify`` reports about one batch of certificates (numbers as computed)."""

    model: dict
    """The model card (:func:`sarob_audit.core.card.model_card`), JSON-ready."""
    threat: ThreatModel
    """Norm, weights and ``tau`` of the certificates."""
    states_source: StatesSource
    """Where the states came from."""
    strategy: str
    """``global``, ``local``, ``bab`` or ``plain``."""
    exact: bool
    """Whether every certificate is exact."""
    states: int
    """Number of certified states."""
    min: float | None
    """Smallest certificate (None without states)."""
    median: float | None
    """Median certificate."""
    mean: float | None
    """Mean certificate (``inf`` if any is infinite)."""
    not_exact: int
    """How many certificates are only lower bounds."""
    certified: tuple[CertifiedAt, ...]
    """Certified fraction at each requested budget."""
    smallest: tuple[CertifiedState, ...]
    """The states with the smallest certificates, smallest first."""
    radius: np.ndarray
    """Every state's certificate ``(B,)`` float64."""
    actions: np.ndarray
    """Every state's action ``(B,)`` or ``(B, m)``."""
    exact_per_state: np.ndarray
    """Whether each certificate is exact ``(B,)``."""
    cells_evaluated: np.ndarray
    """Cells each certificate evaluated ``(B,)`` (local strategy; 0 from a table)."""
    regions: RegionSummary | None = None
    """Same-action regions, when the table was swept and actions are discrete."""
    seconds: float | None = None
    """Wall time of the certificates (volatile)."""
    sweep_seconds: float | None = None
    """Wall time of the sweep (volatile)."""
    upper: np.ndarray | None = None
    """Every state's upper bound ``(B,)``: a verified witness's distance (``radius`` when
    exact, ``inf`` when none was found)."""
    acr: tuple[AcrAt, ...] = ()
    """Certified action rate at each requested budget (from the lower bounds)."""
    kind: str = "layer"
    """The policy's kind: ``layer`` (exact certificates where ``exact``) or ``plain``
    (certified intervals, never exact)."""
    tight: int = 0
    """Plain policies: how many intervals meet within the stated tolerance."""

    @property
    def chosen(self) -> tuple[CertifiedState, ...]:
        """The smallest-certificate states that have a witness (finite certificates)."""
        return tuple(r for r in self.smallest if r.witness is not None)

    @classmethod
    def from_certificates(
        cls,
        policy: AbstractPolicy,
        certs: Certificates,
        *,
        eps,
        source: StatesSource,
        top: int = 5,
        regions=None,
    ) -> CertifyRecord:
        """The record of ``certs`` with the certified fraction at each budget of ``eps``."""
        from sarob_audit.core.card import model_card

        summary = certs.summary()
        upper = np.asarray(certs.upper, dtype=np.float64)
        rows = tuple(
            CertifiedState(
                index=i,
                state=tuple(float(v) for v in certs.states[i]),
                cell=tuple(int(v) for v in certs.cells[i]),
                action=_action(certs.actions[i]),
                radius=float(certs.radius[i]),
                exact=bool(certs.exact[i]),
                witness=tuple(float(v) for v in certs.witness[i]) if certs.has_witness[i] else None,
                witness_action=_action(certs.witness_action[i]) if certs.has_witness[i] else None,
                upper=float(upper[i]),
            )
            for i in smallest(certs, top)
        )
        plain = certs.strategy.value == "plain"
        return cls(
            upper=upper,
            acr=tuple(AcrAt(float(e), certs.acr(e)) for e in eps),
            kind="plain" if plain else "layer",
            tight=int(is_tight(certs.radius, upper).sum()) if plain else 0,
            model=model_card(policy),
            threat=certs.threat,
            states_source=source,
            strategy=certs.strategy.value,
            exact=certs.all_exact,
            states=int(summary["states"]),
            min=summary["min"],
            median=summary["median"],
            mean=summary["mean"],
            not_exact=int((~certs.exact).sum()),
            certified=tuple(CertifiedAt(float(e), certs.certified_fraction(e)) for e in eps),
            smallest=rows,
            radius=np.asarray(certs.radius, dtype=np.float64),
            actions=np.asarray(certs.actions),
            exact_per_state=np.asarray(certs.exact, dtype=bool),
            cells_evaluated=np.asarray(certs.cells_evaluated),
            regions=None
            if regions is None
            else RegionSummary(
                regions.count, tuple(tuple(int(v) for v in r) for r in regions.largest(10))
            ),
            seconds=certs.seconds,
            sweep_seconds=certs.sweep_seconds,
        )

    def to_document(self) -> dict:
        """The ``sarob-audit/certify`` document (numbers as computed, no rounding)."""
        tm = self.threat
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "model": self.model,
            "threat_model": {
                "norm": tm.norm.value,
                "weights": list(tm.weights),
                "weights_kind": tm.weights_kind.value,
                "units": UNITS,
                "tau": tm.tau,
                "out_of_bounds": OUT_OF_BOUNDS,
            },
            "states_source": self.states_source.to_document(),
            "strategy": self.strategy,
            "exact": self.exact,
            "summary": {
                "states": self.states,
                "min": self.min,
                "median": self.median,
                "mean": self.mean,
                "exact": self.exact,
                "not_exact": self.not_exact,
                "exact_share": self.exact_share,
                "certified": [{"eps": c.eps, "fraction": c.fraction} for c in self.certified],
                "acr": {
                    "definition": ACR_DEFINITION,
                    "at": [{"eps": a.eps, "rate": a.rate} for a in self.acr],
                },
                **self._interval_summary(),
            },
            "smallest": [r.to_document() for r in self.smallest],
            "kind": self.kind,
            "per_state": {
                "radius": self.radius,
                "lower": self.radius,
                "upper": self.upper_bounds,
                **self._tight_per_state(),
                "action": self.actions,
                "exact": self.exact_per_state,
                "cells_evaluated": self.cells_evaluated,
            },
            "regions": None
            if self.regions is None
            else {"count": self.regions.count, "largest": [list(r) for r in self.regions.largest]},
            "timing": {"seconds": self.seconds, "sweep_seconds": self.sweep_seconds},
        }

    @property
    def exact_share(self) -> float | None:
        """Share of the states whose certificate is exact (None without states)."""
        return (self.states - self.not_exact) / self.states if self.states else None

    @property
    def upper_bounds(self) -> np.ndarray:
        """``upper``, or for a document written without it: the radius where exact, else inf."""
        if self.upper is not None:
            return self.upper
        if len(self.exact_per_state) != len(self.radius):
            return np.full(len(self.radius), np.inf)
        return np.where(self.exact_per_state, self.radius, np.inf)

    def _tight_per_state(self) -> dict:
        """Plain policies: whether each interval meets (see ``summary.tight_rule``)."""
        if self.kind != "plain" or self.upper is None:
            return {}
        return {"tight": is_tight(self.radius, self.upper)}

    def _interval_summary(self) -> dict:
        """Plain policies: what the intervals mean, in words, and how many meet."""
        if self.kind != "plain":
            return {}
        return {
            "interval": PLAIN_INTERVAL,
            "tight": self.tight,
            "tight_rule": f"upper bound - lower bound <= {TIGHT_RTOL:g} * upper bound",
        }

    @classmethod
    def from_document(cls, doc) -> CertifyRecord:
        """Read a ``certify --json`` document, or raise ``ConfigError``."""
        fix = "produce it with sarob-audit certify --json"
        return decode_document(doc, SCHEMA, SCHEMA_VERSION, "certify", fix, cls._decode)

    @classmethod
    def _decode(cls, doc: dict) -> CertifyRecord:
        tm, s, per = doc["threat_model"], doc["summary"], doc["per_state"]
        threat = ThreatModel.from_document(tm)
        regions = doc.get("regions")
        timing = doc.get("timing") or {}
        return cls(
            model=doc["model"],
            threat=threat,
            states_source=StatesSource.from_document(doc.get("states_source")),
            strategy=str(doc["strategy"]),
            exact=bool(doc["exact"]),
            states=int(s["states"]),
            min=_optional(s.get("min")),
            median=_optional(s.get("median")),
            mean=_optional(s.get("mean")),
            not_exact=int(s.get("not_exact", 0)),
            certified=tuple(
                CertifiedAt(from_json_number(c["eps"]), from_json_number(c["fraction"]))
                for c in s["certified"]
            ),
            smallest=tuple(CertifiedState.from_document(r) for r in doc["smallest"]),
            radius=np.asarray([from_json_number(v) for v in per["radius"]], dtype=np.float64),
            actions=np.asarray(per.get("action", [])),
            exact_per_state=np.asarray(per.get("exact", []), dtype=bool),
            cells_evaluated=np.asarray(per.get("cells_evaluated", [])),
            regions=None
            if regions is None
            else RegionSummary(
                int(regions["count"]),
                tuple(tuple(int(v) for v in r) for r in regions["largest"]),
            ),
            seconds=_optional(timing.get("seconds")),
            sweep_seconds=_optional(timing.get("sweep_seconds")),
            upper=np.asarray([from_json_number(v) for v in per["upper"]], dtype=np.float64)
            if "upper" in per
            else None,
            acr=tuple(
                AcrAt(from_json_number(a["eps"]), from_json_number(a["rate"]))
                for a in (s.get("acr") or {}).get("at", [])
            ),
            kind=str(doc.get("kind", "layer")),
            tight=int(s.get("tight", 0)),
        )
