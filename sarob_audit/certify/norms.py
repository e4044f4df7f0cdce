"""Weighted l_p norms and the distance from a state to a cell region.

Perturbations are measured as ``||delta|| = || delta / w ||_p`` with per-dimension weights
``w > 0``. The distance from a state ``s`` to a box ``[lo, hi)`` is

    dist_p(s, box) = || max(0, lo - s, s - hi) / w ||_p

which is the norm of the smallest perturbation that moves ``s`` into the box's closure: the box
is a product of intervals, so clamping each coordinate minimises every term at once.
"""

from __future__ import annotations

import numpy as np

from sarob_audit.core.threat import NORM_LABELS, Norm, Weights

__all__ = ["NORM_LABELS", "Norm", "box_distance", "resolve_weights"]


def resolve_weights(weights, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Per-dimension norm weights: ``None`` (all 1), ``"range"`` (``U - L``), or numbers."""
    return Weights.parse(weights).resolve(low, high)


def box_distance(
    states: np.ndarray, lo: np.ndarray, hi: np.ndarray, w: np.ndarray, norm: Norm
) -> np.ndarray:
    """``dist_p(s, [lo, hi))`` for broadcastable ``(..., n)`` arrays (infinite bounds allowed)."""
    gap = np.maximum(0.0, np.maximum(lo - states, states - hi)) / w  # (..., n)
    return norm.of(gap)
