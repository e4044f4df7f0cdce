"""Check the observation box a model was trained with against the grid it is imported on.

A network trained on abstract observations of a grid sees, at feature ``f`` (``f < n``: the
lower bound of dimension ``i = f``; ``f >= n``: the upper bound of dimension ``i = f - n``),
only the values

    lower half:  e_{i,0} .. e_{i,K_i - 1}        upper half:  e_{i,1} .. e_{i,K_i}

of the grid's edges ``e_{i,j} = L_i + j g_i`` (as float32). :class:`AbstractionWrapper` declares
the tightest box around them, ``[L, U - g]`` and ``[L + g, U]``; a hand-written wrapper often
declares ``[L, U]`` for both halves, or something looser still. Any box that *contains* the
layer's range is consistent with the grid. A declared box contradicts the grid when

* it leaves out a value the layer gives a feature (a bound inside the range), or
* one of its bounds lies strictly between the grid's last value for the feature and the grid's
  outer bound (for a lower-bound feature, strictly between ``U - g`` and ``U``): no wrapper of
  this grid produces or bounds a value there, while a wrapper whose cells have width ``U - b``
  declares exactly that bound ``b``. This is what a model trained on a finer grid looks like.

The comparison allows float32 rounding (a few float32 ulps of the dimension's scale).

>>> from sarob_audit.core.grid import Grid
>>> grid = Grid([0.0], [1.0], 0.25)
>>> check_declared_box([0.0, 0.0], [1.0, 1.0], grid, "m.zip").matches_exactly
False
>>> check_declared_box([0.0, 0.25], [0.75, 1.0], grid, "m.zip").matches_exactly
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sarob_audit.core.grid import Grid
from sarob_audit.errors import ConfigError
from sarob_audit.integrations.wrapper import abstract_observation_bounds

#: Relative slack (of each dimension's scale) for float32 rounding of declared bounds.
BOUND_RTOL = 1e-6

_FIX = "pass the grid of training (--granularity or --cells, and --low/--high)"


@dataclass(frozen=True)
class BoxCheck:
    """The outcome of comparing a declared observation box with a grid (refusals raise)."""

    matches_exactly: bool
    """Whether the box is the grid's :class:`AbstractionWrapper` box (up to float32 rounding)."""
    looser: tuple[int, ...]
    """Features whose declared interval is wider than the layer's range."""

    def describe(self) -> str:
        """One phrase for the provenance."""
        if self.matches_exactly:
            return "match the grid's AbstractionWrapper observation space"
        return (
            f"contain the grid's feature range (looser at features {list(self.looser)}): no "
            "declared bound contradicts the grid, but a looser box cannot confirm its granularity"
        )


def _feature_name(f: int, n: int) -> str:
    half, i = ("lower", f) if f < n else ("upper", f - n)
    return f"observation {f} (the {half} bound of grid dimension {i})"


def check_declared_box(low, high, grid: Grid, source: str) -> BoxCheck:
    """Accept a declared ``(2n,)`` box that contains the layer's range; refuse a contradiction.

    Args:
        low: Declared lower bounds of the ``2n`` observations.
        high: Declared upper bounds of the ``2n`` observations.
        grid: The grid the model is imported on.
        source: The model's name, for messages.

    Raises:
        ConfigError: Naming the first feature, its declared bound and the grid's value that
            contradict each other.
    """
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    want_low, want_high = (b.astype(np.float64) for b in abstract_observation_bounds(grid))
    n, looser = grid.n, []
    for f in range(2 * n):
        i = f % n
        tol = BOUND_RTOL * max(abs(grid.low[i]), abs(grid.high[i]), grid.granularity[i])
        lo, hi, t_lo, t_hi = low[f], high[f], want_low[f], want_high[f]
        name = _feature_name(f, n)
        if lo > t_lo + tol or hi < t_hi - tol:
            value = t_lo if lo > t_lo + tol else t_hi
            raise ConfigError(
                f"{source}: {name} is declared in [{lo:.6g}, {hi:.6g}], but this grid's layer "
                f"gives it the value {value:.6g}: the model was trained on another grid or "
                "another feature order (sarob-audit's: all lower bounds, then all upper "
                f"bounds): {_FIX}"
            )
        if grid.low[i] + tol < lo < t_lo - tol:
            raise ConfigError(
                f"{source}: {name} is declared at least {lo:.6g}, between this grid's bound "
                f"{grid.low[i]:.6g} and its smallest value there {t_lo:.6g}: the wrapper of "
                f"training had cells of width {lo - grid.low[i]:.6g} there, this grid "
                f"{grid.granularity[i]:.6g}: {_FIX}"
            )
        if t_hi + tol < hi < grid.high[i] - tol:
            raise ConfigError(
                f"{source}: {name} is declared at most {hi:.6g}, between this grid's largest "
                f"value there {t_hi:.6g} and its bound {grid.high[i]:.6g}: the wrapper of "
                f"training had cells of width {grid.high[i] - hi:.6g} there, this grid "
                f"{grid.granularity[i]:.6g}: {_FIX}"
            )
        if lo < t_lo - tol or hi > t_hi + tol:
            looser.append(f)
    return BoxCheck(not looser, tuple(looser))
