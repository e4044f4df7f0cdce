"""The grid of an image observation: the vector rule applied to every pixel, per channel.

An observation of shape ``(C, H, W)`` is quantised element by element with the rule of
:mod:`sarob_audit.core.grid`: channel ``c`` has bounds ``L_c < U_c`` and granularity ``g_c``
(on the observation's own scale: 0-256 for Atari frames, so the paper's granularity 8/256 is
``g = 8``), ``K_c = (U_c - L_c) / g_c`` cells and the float64 edges ``e_{c,j} = L_c + j g_c``.
The cell index of a pixel is the number of interior edges of its channel that are ``<= x``, so
values outside the bounds fall into the edge cells and every float, one ulp either side of an
edge included, gets the index the certificates use.

The edges are kept once per channel (``K_c + 1`` floats), never per pixel: all pixels of a
channel share them, which gives the same indices as per-pixel edge arrays would.

The layer emits ``(2C, H, W)``: the C channels of cell lower bounds, then the C channels of
upper bounds (the vector layer's ``(lowers, uppers)`` with the channel axis as the one split).

>>> g = ImageGrid((1, 2, 2), 0.0, 256.0, 8.0)
>>> g.cell_index([[[[0.0, 7.99], [8.0, 300.0]]]]).tolist()
[[[[0, 0], [1, 31]]]]
>>> g.features(g.cell_index([[[[0.0, 7.99], [8.0, 300.0]]]])).shape
(1, 2, 2, 2)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sarob_audit.core.grid import Grid, _as_vector
from sarob_audit.errors import GridError, StateError

#: Bounds of a raw 8-bit frame: 256 levels, so ``g = 8`` gives the paper's 32 cells (8/256).
PIXEL_LOW, PIXEL_HIGH = 0.0, 256.0


@dataclass(frozen=True, init=False)
class ImageGrid(Grid):
    """A grid over ``(C, H, W)`` observations with one ``(L, U, g)`` per channel.

    ``low``, ``high`` and ``granularity`` are per channel (a scalar applies to every channel).
    The vector-only parts of :class:`Grid` (per-dimension edges, a cell count to sweep) raise
    :class:`GridError`: an image grid has ``prod(K_c^(H W))`` cells, which nothing sweeps.
    """

    frame: tuple[int, int, int]
    """The observation shape ``(C, H, W)``."""

    def __init__(self, frame, low=PIXEL_LOW, high=PIXEL_HIGH, granularity=8.0) -> None:
        try:
            shape = tuple(int(v) for v in frame)
        except (TypeError, ValueError):
            raise GridError(f"an image grid needs a (C, H, W) shape, got {frame!r}") from None
        if len(shape) != 3 or min(shape) < 1:
            raise GridError(
                f"an image grid needs a (C, H, W) shape of positive sizes, got {frame!r}"
            )
        c = shape[0]
        object.__setattr__(self, "frame", shape)
        object.__setattr__(self, "low", _as_vector(low, c, "low"))
        object.__setattr__(self, "high", _as_vector(high, c, "high"))
        object.__setattr__(self, "granularity", _as_vector(granularity, c, "granularity"))
        if len(self.low) != c:
            raise GridError(f"low has {len(self.low)} values but the frame has {c} channels")
        self._validate()

    # ----------------------------------------------------------------- shape
    @property
    def channels(self) -> int:
        return self.frame[0]

    @property
    def n(self) -> int:
        """Number of elements of one observation, ``C * H * W``."""
        c, h, w = self.frame
        return c * h * w

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return self.frame

    @property
    def is_image(self) -> bool:
        return True

    @cached_property
    def channel_cells(self) -> tuple[int, ...]:
        """Cells per channel, ``K_c``."""
        return tuple(
            int(round((h - lo) / g)) for lo, h, g in zip(self.low, self.high, self.granularity)
        )

    @cached_property
    def channel_edges(self) -> tuple[np.ndarray, ...]:
        """Per channel the float64 edges ``L_c + j * g_c``, ``j = 0 .. K_c``."""
        return tuple(
            lo + np.arange(k + 1, dtype=np.float64) * g
            for lo, g, k in zip(self.low, self.granularity, self.channel_cells)
        )

    @property
    def axis_edges(self) -> tuple[np.ndarray, ...]:
        """The edges of each index along axis 1 of a batch: one array per channel."""
        return self.channel_edges

    def _vector_only(self, what: str):
        return GridError(
            f"{what} needs a vector grid; this model observes {self.describe()} "
            "(image certificates and attacks work per frame)"
        )

    @property
    def shape(self):  # type: ignore[override]
        raise self._vector_only("a per-dimension cell count")

    @property
    def n_cells(self):  # type: ignore[override]
        raise self._vector_only("a cell count (a sweep of the whole grid)")

    @property
    def edges(self):  # type: ignore[override]
        raise self._vector_only("per-dimension edges")

    @property
    def intervals(self):  # type: ignore[override]
        raise self._vector_only("per-dimension cell regions")

    def ravel(self, idx):
        raise self._vector_only("flat cell numbers")

    def unravel(self, flat):
        raise self._vector_only("flat cell numbers")

    # ------------------------------------------------------------ validation
    def check_states(self, states) -> np.ndarray:
        """``states`` as float64 ``(B, C, H, W)`` (one frame becomes a batch of one), or raise
        :class:`StateError` naming the expected shape."""
        arr = np.asarray(states, dtype=np.float64)
        if arr.shape == self.frame:
            arr = arr[None]
        if arr.ndim != 4 or arr.shape[1:] != self.frame:
            c, h, w = self.frame
            raise StateError(
                f"frames have shape {tuple(np.shape(states))} but the model observes "
                f"{c}x{h}x{w} frames: expected (B, {c}, {h}, {w}) or ({c}, {h}, {w})"
            )
        bad = ~np.isfinite(arr)
        if bad.any():
            where = tuple(int(v) for v in np.argwhere(bad)[0])
            raise StateError(f"frame {where[0]} has a non-finite value at (c, y, x) = {where[1:]}")
        return arr

    # ------------------------------------------------------------ cell maths
    def cell_index(self, states) -> np.ndarray:
        """``(B, C, H, W)`` int64: per pixel the number of its channel's interior edges ``<= x``."""
        s = self.check_states(states)
        idx = np.empty(s.shape, dtype=np.int64)
        for c, e in enumerate(self.channel_edges):
            idx[:, c] = np.searchsorted(e[1:-1], s[:, c], side="right")
        return idx

    def cell_box(self, idx) -> tuple[np.ndarray, np.ndarray]:
        """Finite bounds ``[L + k g, L + (k + 1) g]`` of cell indices ``(B, C, H, W)``."""
        idx = np.asarray(idx, dtype=np.int64)
        lo = np.empty(idx.shape, dtype=np.float64)
        hi = np.empty(idx.shape, dtype=np.float64)
        for c, e in enumerate(self.channel_edges):
            lo[:, c] = e[idx[:, c]]
            hi[:, c] = e[idx[:, c] + 1]
        return lo, hi

    def cell_region(self, idx) -> tuple[np.ndarray, np.ndarray]:
        """The pixel values mapping to each cell, ``[lo, hi)``; edge cells reach to infinity."""
        idx = np.asarray(idx, dtype=np.int64)
        lo, hi = self.cell_box(idx)
        top = np.asarray(self.channel_cells).reshape(1, -1, 1, 1) - 1
        lo[idx == 0] = -np.inf
        hi[idx == top] = np.inf
        return lo, hi

    def features(self, idx) -> np.ndarray:
        """The layer's output ``(B, 2C, H, W)`` float32: lower-bound channels, then upper."""
        lo, hi = self.cell_box(idx)
        return np.concatenate([lo, hi], axis=1).astype(np.float32)

    # ------------------------------------------------- 8-bit frames, by table
    @cached_property
    def _byte_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per channel, for each of the 256 byte values: its cell index and that cell's
        ``(lo, hi)`` features, computed by :meth:`cell_index` and :meth:`cell_box` themselves."""
        levels = np.tile(np.arange(256.0).reshape(1, 1, 256, 1), (1, self.channels, 1, 1))
        idx = ImageGrid((self.channels, 256, 1), self.low, self.high, self.granularity)
        cells = idx.cell_index(levels)
        lo, hi = idx.cell_box(cells)
        return (
            cells[0, :, :, 0],
            lo[0, :, :, 0].astype(np.float32),
            hi[0, :, :, 0].astype(np.float32),
        )

    def byte_index(self, frames: np.ndarray) -> np.ndarray:
        """:meth:`cell_index` of ``uint8`` frames ``(B, C, H, W)``, looked up in a 256-entry
        table per channel (the same numbers, without a search per pixel)."""
        cells = self._byte_tables[0]
        out = np.empty(frames.shape, dtype=np.int64)
        for c in range(self.channels):
            np.take(cells[c], frames[:, c], out=out[:, c])
        return out

    def byte_features(self, frames: np.ndarray) -> np.ndarray:
        """``features(cell_index(frames))`` of ``uint8`` frames ``(B, C, H, W)`` by table lookup:
        the layer's output, bit for bit, without a search per pixel (training acts and learns on
        every frame)."""
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[1:] != self.frame:
            raise StateError(f"byte frames must be uint8 (B, {', '.join(map(str, self.frame))})")
        _, lo, hi = self._byte_tables
        b, c, h, w = frames.shape
        out = np.empty((b, 2 * c, h, w), dtype=np.float32)
        for k in range(c):
            np.take(lo[k], frames[:, k], out=out[:, k])
            np.take(hi[k], frames[:, k], out=out[:, c + k])
        return out

    # --------------------------------------------------------- serialisation
    def to_dict(self) -> dict:
        return {"obs_shape": list(self.frame), **super().to_dict()}

    @classmethod
    def from_dict(cls, data: dict) -> ImageGrid:
        try:
            return cls(data["obs_shape"], data["low"], data["high"], data["granularity"])
        except (KeyError, TypeError) as exc:
            raise GridError(f"image grid description is missing a field: {exc}") from None

    def describe(self) -> str:
        c, h, w = self.frame
        cells = "/".join(str(k) for k in self.channel_cells)
        return f"{c}x{h}x{w} image grid, {cells} cells per pixel"
