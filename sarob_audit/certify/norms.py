"""Weighted l_p norms and the distance from a state to a cell region.

Perturbations are measured as ``||delta|| = || delta / w ||_p`` with per-dimension weights
``w > 0``. The distance from a state ``s`` to a box ``[lo, hi)`` is

    dist_p(s, box) = || max(0, lo - s, s - hi) / w ||_p

The per-dimension term ``max(0, lo - s, s - hi) / w`` is :func:`axis_gap`, the one place it is
written: both certificate searches, the certificate map's tests and the robust training loss
measure distances with it, so they agree on every float.

which is the norm of the smallest perturbation that moves ``s`` into the box's closure: the box
is a product of intervals, so clamping each coordinate minimises every term at once.
"""

from __future__ import annotations

import numpy as np

from sarob_audit.core.threat import NORM_LABELS, Norm, Weights

__all__ = ["NORM_LABELS", "Norm", "axis_gap", "box_distance", "resolve_weights"]


def resolve_weights(weights, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Per-dimension norm weights: ``None`` (all 1), ``"range"`` (``U - L``), or numbers."""
    return Weights.parse(weights).resolve(low, high)


def axis_gap(states, lo, hi, w=1.0) -> np.ndarray:
    """``max(0, lo - s, s - hi) / w``: how far ``s`` lies outside ``[lo, hi)``, weighted.

    All arguments broadcast (infinite bounds allowed: an unbounded side contributes 0).

    >>> axis_gap(np.array([0.0, 0.5, 3.0]), 0.25, 1.0, 0.5).tolist()
    [0.5, 0.0, 4.0]
    """
    return np.maximum(0.0, np.maximum(lo - states, states - hi)) / w


def box_distance(
    states: np.ndarray, lo: np.ndarray, hi: np.ndarray, w: np.ndarray, norm: Norm
) -> np.ndarray:
    """``dist_p(s, [lo, hi))`` for broadcastable ``(..., n)`` arrays (infinite bounds allowed)."""
    return norm.of(axis_gap(states, lo, hi, w))  # norm over the last axis of (..., n)
