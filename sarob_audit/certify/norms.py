"""Weighted l_p norms and the distance from a state to a cell region.

Perturbations are measured as ``||delta|| = || delta / w ||_p`` with per-dimension weights
``w > 0``. The distance from a state ``s`` to a box ``[lo, hi)`` is

    dist_p(s, box) = || max(0, lo - s, s - hi) / w ||_p

which is the norm of the smallest perturbation that moves ``s`` into the box's closure: the box
is a product of intervals, so clamping each coordinate minimises every term at once.
"""

from __future__ import annotations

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


def resolve_weights(weights, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Per-dimension norm weights: ``None`` (all 1), ``"range"`` (``U - L``), or numbers."""
    n = len(low)
    if weights is None:
        return np.ones(n)
    if isinstance(weights, str):
        if weights.strip().lower() == "range":
            return np.asarray(high, dtype=np.float64) - np.asarray(low, dtype=np.float64)
        try:
            weights = [float(v) for v in weights.split(",")]
        except ValueError:
            raise ConfigError(
                f"weights {weights!r} are neither 'range' nor a comma-separated list of numbers"
            ) from None
    w = np.atleast_1d(np.asarray(weights, dtype=np.float64))
    if w.size == 1:
        w = np.full(n, w[0])
    if w.shape != (n,):
        raise ConfigError(f"got {w.size} norm weights for a {n}-dimensional grid")
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ConfigError(f"norm weights must be finite and positive, got {w.tolist()}")
    return w


def box_distance(
    states: np.ndarray, lo: np.ndarray, hi: np.ndarray, w: np.ndarray, norm: Norm
) -> np.ndarray:
    """``dist_p(s, [lo, hi))`` for broadcastable ``(..., n)`` arrays (infinite bounds allowed)."""
    gap = np.maximum(0.0, np.maximum(lo - states, states - hi)) / w  # (..., n)
    return norm.of(gap)
