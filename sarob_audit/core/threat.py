"""The threat model: how a perturbation is measured, built once at the edge and passed everywhere.

A perturbation ``delta`` of a state has size ``||delta / w||_p`` for a norm ``p`` (l_inf, l_2 or
l_1) and per-dimension weights ``w > 0``. The weights are chosen by kind:

* ``unit``: ``w = 1``, so ``eps`` is in the state's own units;
* ``range``: ``w = U - L`` of the grid, so ``eps`` is a fraction of each dimension's range;
* ``std``: ``w`` = the per-dimension standard deviation of the states the policy visits, as
  recorded in its checkpoint (``policy.info["state_std"]``: by ``train`` from its training
  rollouts, by ``import`` from seeded rollouts), so ``eps`` is in units of each dimension's
  state std, SA-DDPG's convention for MuJoCo budgets;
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
    STD = "std"
    CUSTOM = "custom"


#: Smallest weight a recorded state std resolves to (a dimension that never moved).
STD_FLOOR = 1e-8

#: How to record a state std, for the error when a checkpoint has none.
STD_HINT = (
    "train it with `sarob-audit train` (which records the std of its training states) or "
    "re-import it with `sarob-audit import` (which records it from seeded rollouts)"
)


def recorded_std(policy) -> tuple[float, ...] | None:
    """The per-dimension state std a checkpoint records (``policy.info["state_std"]``), or
    ``None`` when it records none."""
    info = getattr(policy, "info", None) or {}
    entry = info.get("state_std")
    if not isinstance(entry, dict) or "values" not in entry:
        return None
    return tuple(float(v) for v in entry["values"])


@dataclass(frozen=True)
class Weights:
    """The norm weights as a user chose them, before they are resolved against a grid."""

    kind: WeightsKind = WeightsKind.UNIT
    """``unit``, ``range``, ``std`` or ``custom``."""
    values: tuple[float, ...] | None = None
    """The numbers of a ``custom`` choice (one, applied to every dimension, or one each); for
    ``std`` the recorded std once a policy supplied it (``None`` before)."""

    @classmethod
    def parse(cls, value) -> Weights:
        """Accept ``None`` (unit), ``"unit"``, ``"range"``, ``"std"``, ``"1,2"``, numbers or a
        :class:`Weights`."""
        if isinstance(value, Weights):
            return value
        if value is None:
            return cls()
        if isinstance(value, str):
            text = value.strip().lower()
            if text in (WeightsKind.UNIT.value, WeightsKind.RANGE.value, WeightsKind.STD.value):
                return cls(WeightsKind(text))
            try:
                value = [float(v) for v in text.split(",")]
            except ValueError:
                raise ConfigError(
                    f"weights {value!r} are neither 'range', 'std' nor a comma-separated list "
                    "of numbers"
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
        if self.kind is WeightsKind.STD and self.values is None:
            raise ConfigError(
                f"--weights std needs a checkpoint that records its state std: {STD_HINT}"
            )
        w = np.asarray(self.values, dtype=np.float64)
        if self.kind is WeightsKind.STD:
            w = np.maximum(w, STD_FLOOR)
        if w.size == 1:
            w = np.full(n, w[0])
        if w.shape != (n,):
            what = "recorded state stds" if self.kind is WeightsKind.STD else "norm weights"
            raise ConfigError(f"got {w.size} {what} for a {n}-dimensional grid")
        return w

    def for_policy(self, policy) -> Weights:
        """This choice with a ``std`` resolved from ``policy``'s recorded state std.

        Raises:
            ConfigError: For ``std`` when the checkpoint records none (naming how to record it).
        """
        if self.kind is not WeightsKind.STD or self.values is not None:
            return self
        std = recorded_std(policy)
        if std is None:
            raise ConfigError(f"--weights std: this checkpoint records no state std; {STD_HINT}")
        return Weights(WeightsKind.STD, std)


@dataclass(frozen=True)
class DefaultThreat:
    """The threat model a checkpoint records for itself: what a command uses when neither its
    command line nor a suite names a norm or weights.

    >>> DefaultThreat.from_dict({"norm": "inf", "weights": "range"}).to_dict()
    {'norm': 'inf', 'weights': 'range'}
    """

    norm: Norm = Norm.INF
    """The norm of certificates and attack budgets."""
    weights: Weights = Weights()
    """The norm weights, before they are resolved against the grid."""

    def to_dict(self) -> dict:
        w = self.weights
        text = w.kind.value if w.values is None else ",".join(repr(v) for v in w.values)
        return {"norm": self.norm.value, "weights": text}

    @classmethod
    def from_dict(cls, doc: dict) -> DefaultThreat:
        if not isinstance(doc, dict) or set(doc) - {"norm", "weights"}:
            raise ConfigError(f"a default threat model has a norm and weights, got {doc!r}")
        return cls(Norm.parse(doc.get("norm", "inf")), Weights.parse(doc.get("weights")))

    @property
    def describe(self) -> str:
        """``l_inf, range weights``."""
        return f"{self.norm.label}, {self.to_dict()['weights']} weights"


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
        space = getattr(policy, "observation", None) or policy.grid
        return cls.build(space, norm, Weights.parse(weights).for_policy(policy), t)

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
        if self.weights_kind is WeightsKind.STD:
            return (
                f"{self.norm.label} norm of delta / std: in units of each dimension's state std "
                "(SA-DDPG's convention)"
            )
        return f"{self.norm.label} norm of delta / w with w = {np.round(self.w, 6).tolist()}"

    @property
    def eps_meaning(self) -> str:
        """One sentence saying what a number ``eps`` means (the report's threat model section)."""
        label = self.norm.label
        if self.weights_kind is WeightsKind.UNIT:
            return f"eps is the {label} norm of delta in the state's own units (w = 1)"
        if self.weights_kind is WeightsKind.RANGE:
            return f"eps is the {label} norm of delta / (U - L): a fraction of each dimension's grid range"
        if self.weights_kind is WeightsKind.STD:
            return (
                f"eps is the {label} norm of delta / std, in units of each dimension's state std "
                f"(SA-DDPG's convention), std = {[round(float(w), 6) for w in self.weights]}"
            )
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
