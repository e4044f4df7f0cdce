"""The observation box of a policy without an abstraction layer.

A plain network reads the raw observation, so instead of a grid it has an observation box: the
shape of one observation and, optionally, bounds per dimension (``-inf`` / ``+inf`` where the
environment sets none). The bounds are used only where a command needs them (``--weights
range``); states outside them are still valid inputs. :class:`ObservationBox` has the parts of
:class:`~sarob_audit.core.grid.Grid`'s surface that do not involve cells (``n``, ``obs_shape``,
``low_array``, ``high_array``, ``check_states``, ``to_dict``, ``describe``), so code that only
needs the observations' shape takes either. Image frames ``(C, H, W)`` (a plain CNN on raw
pixels) have one bound for every pixel, like any other dimension; the description stores bounds
that are the same everywhere as one number.

>>> box = ObservationBox.vector(2, low=[-1, None], high=[1, None])
>>> box.describe(), box.bounded
('2-D observations (no grid), bounds low [-1.0, -inf] high [1.0, inf]', False)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sarob_audit.errors import CheckpointError, ConfigError, StateError


def _bound(value, n: int, fill: float, name: str) -> tuple[float, ...]:
    if value is None:
        return (fill,) * n
    vals = [fill if v is None else float(v) for v in np.atleast_1d(np.asarray(value, dtype=object))]
    if len(vals) == 1 and n > 1:
        vals = vals * n
    if len(vals) != n or any(np.isnan(v) for v in vals):
        raise ConfigError(f"observation {name} bounds need {n} numbers, got {value!r}")
    return tuple(vals)


@dataclass(frozen=True)
class ObservationBox:
    """Shape and optional bounds of the observations a plain network reads."""

    shape: tuple[int, ...]
    """One observation's shape: ``(n,)`` for vectors, ``(C, H, W)`` for image frames."""
    low: tuple[float, ...]
    """Lower bound per dimension (``-inf`` where unbounded)."""
    high: tuple[float, ...]
    """Upper bound per dimension (``+inf`` where unbounded)."""

    def __post_init__(self) -> None:
        if len(self.shape) not in (1, 3) or min(self.shape) < 1:
            raise ConfigError(
                f"plain policies read vectors (n,) or image frames (C, H, W), got {self.shape}"
            )
        if len(self.low) != self.n or len(self.high) != self.n:
            raise ConfigError("observation bounds need one number per dimension")
        if any(lo > hi for lo, hi in zip(self.low, self.high)):
            raise ConfigError(f"observation bounds need low <= high, got {self.low}, {self.high}")

    @classmethod
    def vector(cls, n: int, low=None, high=None) -> ObservationBox:
        """``n``-D observations with optional bounds (``None`` entries are unbounded)."""
        n = int(n)
        return cls((n,), _bound(low, n, -np.inf, "low"), _bound(high, n, np.inf, "high"))

    @classmethod
    def frames(cls, shape, low=None, high=None) -> ObservationBox:
        """Image frames of ``shape`` ``(C, H, W)``, bounds one number or one per pixel."""
        shape = tuple(int(v) for v in shape)
        if len(shape) != 3:
            raise ConfigError(f"image frames have a shape (C, H, W), got {shape}")
        n = int(np.prod(shape))
        return cls(shape, _bound(low, n, -np.inf, "low"), _bound(high, n, np.inf, "high"))

    @property
    def is_image(self) -> bool:
        """Whether the observations are image frames ``(C, H, W)``."""
        return len(self.shape) == 3

    @property
    def n(self) -> int:
        return int(np.prod(self.shape))

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return self.shape

    @property
    def low_array(self) -> np.ndarray:
        return np.asarray(self.low, dtype=np.float64)

    @property
    def high_array(self) -> np.ndarray:
        return np.asarray(self.high, dtype=np.float64)

    @property
    def bounded(self) -> bool:
        """Whether every dimension has finite bounds."""
        return bool(np.isfinite(self.low_array).all() and np.isfinite(self.high_array).all())

    def check_states(self, states) -> np.ndarray:
        """``states`` as float64 ``(B, *shape)`` (one observation becomes a batch of one)."""
        arr = np.asarray(states, dtype=np.float64)
        if arr.shape == self.shape:
            arr = arr[None]
        if arr.ndim != 1 + len(self.shape) or arr.shape[1:] != self.shape:
            what = (
                f"{'x'.join(map(str, self.shape))} frames"
                if self.is_image
                else f"{self.n}-D observations"
            )
            raise StateError(
                f"states have shape {tuple(np.shape(states))} but the policy reads {what}: "
                f"expected (B, {', '.join(map(str, self.shape))})"
            )
        flat = arr.reshape(len(arr), self.n)
        bad = ~np.isfinite(flat)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            value = flat[row, col]
            raise StateError(f"state {row} has a non-finite value {value} in dimension {col}")
        return arr

    def to_dict(self) -> dict:
        """JSON-safe form; unbounded entries are ``None``."""

        def out(v):
            vals = [None if not np.isfinite(x) else float(x) for x in v]
            return vals[:1] if self.is_image and len(set(vals)) == 1 else vals

        return {"shape": list(self.shape), "low": out(self.low), "high": out(self.high)}

    @classmethod
    def from_dict(cls, data: dict) -> ObservationBox:
        try:
            shape = tuple(int(v) for v in data["shape"])
            if len(shape) == 3:
                return cls.frames(shape, data.get("low"), data.get("high"))
            if len(shape) != 1:
                raise ConfigError(f"plain policies read vectors or frames, got shape {shape}")
            return cls.vector(shape[0], data.get("low"), data.get("high"))
        except (KeyError, TypeError, ValueError, ConfigError) as exc:
            raise CheckpointError(f"invalid observation description {data!r}: {exc}") from None

    def describe(self) -> str:
        if self.is_image:
            text = f"{'x'.join(map(str, self.shape))} frames (no grid)"
            lo, hi = self.low_array, self.high_array
            if (lo == lo[0]).all() and (hi == hi[0]).all() and np.isfinite([lo[0], hi[0]]).all():
                text += f", pixel values in [{lo[0]:g}, {hi[0]:g}]"
            return text
        text = f"{self.n}-D observations (no grid)"
        if np.isfinite(self.low_array).any() or np.isfinite(self.high_array).any():
            text += f", bounds low {list(self.low)} high {list(self.high)}"
        return text
