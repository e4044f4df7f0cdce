"""The finite interval grid that the abstraction layer snaps states to.

Per dimension ``i`` a grid has bounds ``L_i < U_i``, a granularity ``g_i > 0`` and
``K_i = (U_i - L_i) / g_i`` cells (an integer). The cell edges are the float64 numbers

    e_{i,j} = L_i + j * g_i          for j = 0 .. K_i

and they are the single source of truth: the cell index of a value ``x`` is the number of
interior edges ``e_{i,1} .. e_{i,K_i-1}`` that are ``<= x``. This equals
``clip(floor((x - L_i) / g_i), 0, K_i - 1)`` in exact arithmetic and, unlike the floor formula,
agrees with the cell regions used by the certificates on every float, one ulp either side of an
edge included. Values outside the bounds fall into the edge cells, whose regions reach to
infinity on their outer side.

>>> g = Grid([-1.0, 0.0], [1.0, 1.0], [0.5, 0.25])
>>> g.shape, g.n_cells
((4, 4), 16)
>>> g.cell_index([[0.0, 0.3], [-5.0, 0.99]]).tolist()
[[2, 1], [0, 3]]
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sarob_audit.errors import GridError, StateError

#: Relative slack allowed when checking that the granularity divides the bounds.
DIVISIBILITY_RTOL = 1e-9


def _as_vector(values, n: int | None, name: str) -> tuple[float, ...]:
    try:
        raw = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise GridError(f"{name} must be numbers, got {values!r}") from None
    arr = np.atleast_1d(raw)
    if arr.ndim != 1:
        raise GridError(f"{name} must be a number or a 1-D list, got shape {arr.shape}")
    if n is not None and raw.ndim == 0:
        arr = np.full(n, arr[0])
    if n is not None and arr.size != n:
        raise GridError(f"{name} has {arr.size} values but the grid has {n} dimensions")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class Grid:
    """An axis-aligned grid of ``prod(K_i)`` cells over a box.

    Construct with ``Grid(low, high, granularity)``; a scalar granularity applies to every
    dimension. Invalid grids raise :class:`GridError` naming the bad value.
    """

    low: tuple[float, ...]
    """Lower bound ``L_i`` of each dimension."""
    high: tuple[float, ...]
    """Upper bound ``U_i`` of each dimension."""
    granularity: tuple[float, ...]
    """Cell width ``g_i`` of each dimension."""

    def __init__(self, low, high, granularity) -> None:
        lo = _as_vector(low, None, "low")
        hi = _as_vector(high, len(lo), "high")
        gr = _as_vector(granularity, len(lo), "granularity")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)
        object.__setattr__(self, "granularity", gr)
        self._validate()

    def _validate(self) -> None:
        for i, (lo, hi, g) in enumerate(zip(self.low, self.high, self.granularity)):
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise GridError(
                    f"dimension {i} has infinite bounds [{lo}, {hi}]: choose finite bounds "
                    "for the grid (for example from observed states)"
                )
            if not np.isfinite(g) or g <= 0:
                raise GridError(f"granularity of dimension {i} must be positive, got {g}")
            if not lo < hi:
                raise GridError(f"dimension {i} needs low < high, got [{lo}, {hi}]")
            k = (hi - lo) / g
            if abs(k - round(k)) > DIVISIBILITY_RTOL * max(1.0, k) or round(k) < 1:
                raise GridError(
                    f"granularity {g} does not divide the bounds [{lo}, {hi}] of dimension {i} "
                    f"({k:.6g} cells): pick a granularity that gives a whole number of cells"
                )

    # ----------------------------------------------------------------- shape
    @property
    def n(self) -> int:
        """Number of dimensions."""
        return len(self.low)

    @property
    def obs_shape(self) -> tuple[int, ...]:
        """The shape of one observation the grid abstracts: ``(n,)`` for vector states.

        States are batched as ``(B, *obs_shape)``; an image grid would have ``(C, H, W)``.
        """
        return (self.n,)

    @property
    def is_image(self) -> bool:
        """Whether observations are images (:class:`~sarob_audit.core.image.ImageGrid`)."""
        return False

    @property
    def axis_edges(self) -> tuple[np.ndarray, ...]:
        """The edges of each index along axis 1 of a batch of states: one per dimension here,
        one per channel for an image grid (the layer reads these)."""
        return self.edges

    @cached_property
    def shape(self) -> tuple[int, ...]:
        """Cells per dimension, ``K_i``."""
        return tuple(
            int(round((h - lo) / g)) for lo, h, g in zip(self.low, self.high, self.granularity)
        )

    @property
    def n_cells(self) -> int:
        """Total number of cells, ``prod(K_i)`` (a Python int, exact for huge grids)."""
        total = 1
        for k in self.shape:
            total *= k
        return total

    @cached_property
    def edges(self) -> tuple[np.ndarray, ...]:
        """Per dimension the float64 edges ``L_i + j * g_i``, ``j = 0 .. K_i``."""
        return tuple(
            lo + np.arange(k + 1, dtype=np.float64) * g
            for lo, g, k in zip(self.low, self.granularity, self.shape)
        )

    @cached_property
    def intervals(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Per dimension the region ``[lo_j, hi_j)`` of every cell index ``j``, each ``(K_i,)``.

        These are the edges ``e_{i,j}``, ``e_{i,j+1}``, except that the edge cells reach to
        ``-inf`` and ``+inf`` on their outer side (states outside the bounds are clamped).
        """
        out = []
        for e in self.edges:
            lo, hi = e[:-1].copy(), e[1:].copy()
            lo[0], hi[-1] = -np.inf, np.inf
            out.append((lo, hi))
        return tuple(out)

    @property
    def low_array(self) -> np.ndarray:
        return np.asarray(self.low)

    @property
    def high_array(self) -> np.ndarray:
        return np.asarray(self.high)

    @property
    def granularity_array(self) -> np.ndarray:
        return np.asarray(self.granularity)

    # ------------------------------------------------------------ validation
    def check_states(self, states) -> np.ndarray:
        """Return ``states`` as a float64 ``(B, *obs_shape)`` array (one observation becomes a
        batch of one), or raise :class:`StateError`."""
        arr = np.asarray(states, dtype=np.float64)
        obs = self.obs_shape
        if arr.shape == obs:
            arr = arr[None]
        if arr.shape[1:] != obs:
            raise StateError(
                f"states have shape {tuple(np.shape(states))} but the grid has {self.n} "
                f"dimensions: expected (B, {', '.join(map(str, obs))})"
            )
        bad = ~np.isfinite(arr)
        if bad.any():
            row, *col = np.argwhere(bad)[0]
            where = col[0] if len(col) == 1 else tuple(col)
            raise StateError(
                f"state {row} has a non-finite value {arr[(row, *col)]} in dimension {where}"
            )
        return arr

    # ------------------------------------------------------------ cell maths
    def cell_index(self, states) -> np.ndarray:
        """Cell index ``k_i(s)`` of each state, ``(B, n)`` int64.

        ``k_i`` counts the interior edges that are ``<= s_i``, so an edge value belongs to the
        cell above it and states outside the bounds land in the edge cells.
        """
        s = self.check_states(states)
        idx = np.empty(s.shape, dtype=np.int64)
        for i, e in enumerate(self.edges):
            idx[:, i] = np.searchsorted(e[1:-1], s[:, i], side="right")
        return idx

    def ravel(self, idx: np.ndarray) -> np.ndarray:
        """Flat (C-order) cell numbers of ``(B, n)`` indices."""
        return np.ravel_multi_index(tuple(np.asarray(idx).T), self.shape)

    def unravel(self, flat) -> np.ndarray:
        """``(B, n)`` indices of flat cell numbers."""
        return np.stack(np.unravel_index(np.asarray(flat, dtype=np.int64), self.shape), axis=-1)

    def cell_box(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Finite bounds ``[L + k g, L + (k + 1) g]`` of cells, each ``(B, n)`` float64."""
        idx = np.asarray(idx, dtype=np.int64)
        lo = np.empty(idx.shape, dtype=np.float64)
        hi = np.empty(idx.shape, dtype=np.float64)
        for i, e in enumerate(self.edges):
            lo[..., i] = e[idx[..., i]]
            hi[..., i] = e[idx[..., i] + 1]
        return lo, hi

    def cell_region(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The set of states that map to each cell, as ``[lo, hi)`` bounds ``(B, n)``.

        Edge cells reach to ``-inf`` / ``+inf`` on their outer side (states are clamped).
        """
        idx = np.asarray(idx, dtype=np.int64)
        lo, hi = self.cell_box(idx)
        shape = np.asarray(self.shape)
        lo[idx == 0] = -np.inf
        hi[idx == shape - 1] = np.inf
        return lo, hi

    def cell_centre(self, idx: np.ndarray) -> np.ndarray:
        """Centre of each cell's finite box, ``(B, n)`` float64."""
        lo, hi = self.cell_box(idx)
        return (lo + hi) / 2

    def features(self, idx: np.ndarray) -> np.ndarray:
        """The layer's output for cells ``(B, n)``: ``(L + k g, L + (k + 1) g)``, all lower
        bounds then all upper bounds, float32 ``(B, 2n)``.

        This is the one home of the formula: the layer, the sweep and the robust loss all
        build their network inputs here, so they feed the network the same floats.
        """
        lo, hi = self.cell_box(idx)
        return np.concatenate([lo, hi], axis=-1).astype(np.float32)

    # --------------------------------------------------------- serialisation
    def to_dict(self) -> dict:
        return {
            "low": list(self.low),
            "high": list(self.high),
            "granularity": list(self.granularity),
        }

    @classmethod
    def from_cells(cls, low, high, cells) -> Grid:
        """The grid of ``K_i`` cells per dimension over ``[L, U]``: ``g_i = (U_i - L_i) / K_i``.

        A specification often gives cell counts, and ``(U - L) / K`` is not always the decimal
        one would type (``(0.6 - -1.2) / 18`` is ``0.09999999999999999`` in float64, not
        ``0.1``): computing ``g`` here gives exactly ``K`` cells, with the edges ``L + j g``
        every other part uses. Train and import with the same counts so the edges agree.

        >>> Grid.from_cells([-1.2, -0.07], [0.6, 0.07], [18, 14]).shape
        (18, 14)

        Raises:
            GridError: If a count is not a whole number >= 1, or the bounds are invalid.
        """
        lo = np.atleast_1d(np.asarray(low, dtype=np.float64))
        hi = np.atleast_1d(np.asarray(high, dtype=np.float64))
        raw = np.atleast_1d(np.asarray(cells, dtype=object))
        counts = []
        for i, k in enumerate(raw):
            if isinstance(k, bool) or not isinstance(k, (int, np.integer, float, np.floating)):
                raise GridError(f"cells of dimension {i} must be a whole number >= 1, got {k!r}")
            if not (np.isfinite(k) and float(k) == int(k) and int(k) >= 1):
                raise GridError(f"cells of dimension {i} must be a whole number >= 1, got {k!r}")
            counts.append(int(k))
        if len(counts) == 1:
            counts *= lo.size
        if len(counts) != lo.size or hi.size != lo.size:
            raise GridError(
                f"cells has {len(counts)} values but the grid has {lo.size} dimensions "
                f"({hi.size} upper bounds)"
            )
        return cls(lo, hi, (hi - lo) / np.asarray(counts, dtype=np.float64))

    @classmethod
    def from_dict(cls, data: dict) -> Grid:
        if isinstance(data, dict) and "obs_shape" in data:
            from sarob_audit.core.image import ImageGrid

            return ImageGrid.from_dict(data)
        try:
            return cls(data["low"], data["high"], data["granularity"])
        except (KeyError, TypeError) as exc:
            raise GridError(f"grid description is missing a field: {exc}") from None

    def describe(self) -> str:
        """One line such as ``2-D grid 18x14 = 252 cells``."""
        return f"{self.n}-D grid {'x'.join(map(str, self.shape))} = {self.n_cells:,} cells"
