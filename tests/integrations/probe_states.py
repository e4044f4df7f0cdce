"""Raw states that probe the grid where it is easiest to get wrong."""

from __future__ import annotations

import numpy as np

from sarob_audit import Grid


def boundary_states(grid: Grid, rng: np.random.Generator, count: int) -> np.ndarray:
    """Each coordinate an edge, one ulp either side of it, or beyond the bounds (clamped)."""
    cols = []
    for e in grid.edges:
        picks = rng.choice(e, size=count)
        side = rng.integers(0, 3, size=count)
        vals = np.where(side == 0, np.nextafter(picks, -np.inf), picks)
        vals = np.where(side == 2, np.nextafter(picks, np.inf), vals)
        far = rng.random(count) < 0.1
        vals = np.where(far, np.where(rng.random(count) < 0.5, e[0] - 1.0, e[-1] + 1.0), vals)
        cols.append(vals)
    return np.stack(cols, axis=1)
