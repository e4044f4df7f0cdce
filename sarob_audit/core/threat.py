"""The threat model: how a perturbation is measured, built once at the edge and passed everywhere.

A perturbation ``delta`` of a state has size ``||delta / w||_p`` for a norm ``p`` (l_inf, l_2 or
l_1) and per-dimension weights ``w > 0``. The weights are chosen by kind:

* ``unit``: ``w = 1``, so ``eps`` is in the state's own units;
* ``range``: ``w = U - L`` of the grid, so ``eps`` is a fraction of each dimension's range;
* ``custom``: numbers given by the user.

:class:`Weights` is the user's choice as parsed from an option (``None``, ``"range"``,
``"1,2"``), before a grid is known; :meth:`ThreatModel.build` resolves it against a grid once.
For continuous actions ``tau`` says when two actions count as the same (``||a' - a||_inf <=
tau``); it is 0 for discrete actions.

>>> from sarob_audit.core.grid import Grid
>>> tm = ThreatModel.build(Grid([0, 0], [2, 4], 0.5), "inf", "range")
>>> tm.norm.label, tm.weights, tm.weights_kind.value
('l_inf', (2.0, 4.0), 'range')
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from sarob_audit.errors import ConfigError


class Norm(str, Enum):
    """The l_p norms certificates and attacks are measured in."""

    INF = "inf"
    L2 = "2"
    L1 = "1"

    @classmethod
    def parse(cls, value) -> Norm:
        """Accept ``Norm``, ``"inf"``, ``"linf"``, ``"2"``, ``"l2"``, ``2``, ``np.inf`` ..."""
        if isinstance(value, Norm):
            return value
        text = str(value).strip().lower().removeprefix("l").removeprefix("_")
        aliases = {
            "inf": cls.INF,
            "infinity": cls.INF,
            "2": cls.L2,
            "2.0": cls.L2,
            "1": cls.L1,
            "1.0": cls.L1,
        }
        if text not in aliases:
            raise ConfigError(f"unknown norm {value!r}: use inf, 2 or 1")
        return aliases[text]

    @property
    def p(self) -> float:
        return {Norm.INF: np.inf, Norm.L2: 2.0, Norm.L1: 1.0}[self]

    @property
    def label(self) -> str:
        return {Norm.INF: "l_inf", Norm.L2: "l_2", Norm.L1: "l_1"}[self]

    def of(self, x: np.ndarray, axis: int = -1) -> np.ndarray:
        """The norm of non-negative (already weighted) components along ``axis``."""
        x = np.abs(x)
        if self is Norm.INF:
            return x.max(axis=axis)
        if self is Norm.L1:
            return x.sum(axis=axis)
        return np.sqrt((x * x).sum(axis=axis))

    def power(self, x: np.ndarray) -> np.ndarray:
        """Per-component contribution that adds up (``x^p``; for l_inf the value itself)."""
        if self is Norm.L2:
            return x * x
        return x

    def combine(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Combine two contributions: ``max`` for l_inf, ``+`` otherwise."""
        return np.maximum(a, b) if self is Norm.INF else a + b

    def root(self, x: np.ndarray) -> np.ndarray:
        """Undo :meth:`power` on a combined contribution."""
        return np.sqrt(x) if self is Norm.L2 else x


#: Display label of each norm by its value (``"inf"`` -> ``"l_inf"``).
NORM_LABELS = {norm.value: norm.label for norm in Norm}


class WeightsKind(str, Enum):
    """How the per-dimension norm weights were chosen."""

    UNIT = "unit"
    RANGE = "range"
    CUSTOM = "custom"


@dataclass(frozen=True)
class Weights:
    """The norm weights as a user chose them, before they are resolved against a grid."""

    kind: WeightsKind = WeightsKind.UNIT
    """``unit``, ``range`` or ``custom``."""
    values: tuple[float, ...] | None = None
    """The numbers of a ``custom`` choice (one, applied to every dimension, or one each)."""

    @classmethod
    def parse(cls, value) -> Weights:
        """Accept ``None`` (unit), ``"unit"``, ``"range"``, ``"1,2"``, numbers or a :class:`Weights`."""
        if isinstance(value, Weights):
            return value
        if value is None:
            return cls()
        if isinstance(value, str):
            text = value.strip().lower()
            if text in (WeightsKind.UNIT.value, WeightsKind.RANGE.value):
                return cls(WeightsKind(text))
            try:
                value = [float(v) for v in text.split(",")]
            except ValueError:
                raise ConfigError(
                    f"weights {value!r} are neither 'range' nor a comma-separated list of numbers"
                ) from None
        values = tuple(float(v) for v in np.atleast_1d(np.asarray(value, dtype=np.float64)))
        if not values or not all(np.isfinite(v) and v > 0 for v in values):
            raise ConfigError(f"norm weights must be finite and positive, got {list(values)}")
        return cls(WeightsKind.CUSTOM, values)

    def resolve(self, low, high) -> np.ndarray:
        """The weights ``w`` ``(n,)`` for a grid with bounds ``low`` and ``high``."""
        low = np.asarray(low, dtype=np.float64)
        high = np.asarray(high, dtype=np.float64)
        n = len(low)
        if self.kind is WeightsKind.UNIT:
            return np.ones(n)
        if self.kind is WeightsKind.RANGE:
            return high - low
        w = np.asarray(self.values, dtype=np.float64)
        if w.size == 1:
            w = np.full(n, w[0])
        if w.shape != (n,):
            raise ConfigError(f"got {w.size} norm weights for a {n}-dimensional grid")
        return w


@dataclass(frozen=True)
class ThreatModel:
    """What an adversary may do to a state, and how its perturbation is measured."""

    norm: Norm
    """``l_inf``, ``l_2`` or ``l_1``."""
    weights: tuple[float, ...]
    """Per-dimension weights ``w`` (resolved): a perturbation's size is ``||delta / w||_p``."""
    weights_kind: WeightsKind = WeightsKind.UNIT
    """How ``weights`` were chosen."""
    tau: float = 0.0
    """Continuous actions: two actions are the same within this l_inf distance (0 if discrete)."""

    @classmethod
    def build(cls, grid, norm=Norm.INF, weights=None, tau: float = 0.0) -> ThreatModel:
        """Resolve a norm, a weights choice and ``tau`` against ``grid`` (anything with
        ``low_array`` and ``high_array``)."""
        if not (np.isfinite(tau) and tau >= 0):
            raise ConfigError(f"tau must be a finite number >= 0, got {tau}")
        choice = Weights.parse(weights)
        w = choice.resolve(grid.low_array, grid.high_array)
        if not np.isfinite(w).all():
            dims = [int(i) for i in np.flatnonzero(~np.isfinite(w))]
            raise ConfigError(
                f"--weights range needs finite observation bounds, but dimensions {dims} are "
                "unbounded: give the weights as numbers (--weights 1,2,...) or use unit weights"
            )
        return cls(Norm.parse(norm), tuple(float(v) for v in w), choice.kind, float(tau))

    @classmethod
    def for_policy(
        cls, policy, norm=Norm.INF, weights=None, tau: float | None = None
    ) -> ThreatModel:
        """:meth:`build` against ``policy.observation`` (the grid of a layer policy), with ``tau`` read as a command line reads it.

        Discrete actions always get ``tau = 0``; continuous actions get ``tau``, or the policy's
        own tolerance when ``tau`` is ``None``.
        """
        spec = policy.action
        if spec.is_discrete:
            t = 0.0
        else:
            t = spec.tau if tau is None else float(tau)
        return cls.build(getattr(policy, "observation", None) or policy.grid, norm, weights, t)

    @property
    def w(self) -> np.ndarray:
        """The weights as a float64 array ``(n,)``."""
        return np.asarray(self.weights, dtype=np.float64)

    @property
    def units(self) -> str:
        """One phrase saying what an ``eps`` means."""
        if self.weights_kind is WeightsKind.UNIT:
            return f"{self.norm.label} norm of delta in state units (weights 1)"
        if self.weights_kind is WeightsKind.RANGE:
            return f"{self.norm.label} norm of delta / (U - L): a fraction of each grid range"
        return f"{self.norm.label} norm of delta / w with w = {np.round(self.w, 6).tolist()}"

    @property
    def eps_meaning(self) -> str:
        """One sentence saying what a number ``eps`` means (the report's threat model section)."""
        label = self.norm.label
        if self.weights_kind is WeightsKind.UNIT:
            return f"eps is the {label} norm of delta in the state's own units (w = 1)"
        if self.weights_kind is WeightsKind.RANGE:
            return f"eps is the {label} norm of delta / (U - L): a fraction of each dimension's grid range"
        return f"eps is the {label} norm of delta / w with w = {[round(float(w), 6) for w in self.weights]}"

    def to_document(self) -> dict:
        """JSON-ready form (the inverse of :meth:`from_document`)."""
        return {
            "norm": self.norm.value,
            "weights": list(self.weights),
            "weights_kind": self.weights_kind.value,
            "tau": self.tau,
        }

    @classmethod
    def from_document(cls, doc: dict) -> ThreatModel:
        return cls(
            Norm.parse(doc["norm"]),
            tuple(float(v) for v in doc["weights"]),
            WeightsKind(doc.get("weights_kind", "custom")),
            float(doc.get("tau", 0.0)),
        )
