"""One random stream per episode, so that an attack's draws do not depend on how episodes batch.

The episode runner advances several episodes in lockstep and hands the attack one ``(B, n)``
batch per time step together with a random generator. If that generator were one stream for
the whole batch, row ``j``'s noise would depend on which other episodes shared its batch: on
the block size, and on when the others ended. :class:`RowStreams` instead looks like a
``numpy.random.Generator`` whose every draw has the batch's rows as its first axis and takes
row ``j`` from episode ``j``'s own stream::

    draw[j] = streams[j].<method>(..., size=size[1:])

so an episode's draws depend only on its own stream and its own steps, whatever block it runs
in and wherever. Attacks need no change: they call ``rng.standard_normal((B, n))``,
``rng.uniform(-eps, eps, size=(B, n))``, ``rng.choice([-1.0, 1.0], size=B)`` and the like. A
draw that is not one value (or one array) per row, or whose parameters are arrays, is refused:
it would have no per-episode meaning.

>>> import numpy as np
>>> a, b = np.random.default_rng([0, 0]), np.random.default_rng([0, 1])
>>> both = RowStreams([a, b]).standard_normal((2, 3))
>>> bool(np.array_equal(both[1], np.random.default_rng([0, 1]).standard_normal(3)))
True
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


class RowStreams:
    """A generator-like view of one stream per batch row (see the module docstring)."""

    def __init__(self, streams: Sequence[np.random.Generator]) -> None:
        self._streams = list(streams)

    def __len__(self) -> int:
        return len(self._streams)

    def _draw(self, method: str, size: Any, *params: Any, **options: Any) -> np.ndarray:
        rest = self._rest(method, size)
        if any(np.ndim(p) for p in params):
            raise ValueError(f"{method}: per-episode draws take scalar parameters only")
        return np.stack([getattr(g, method)(*params, size=rest, **options) for g in self._streams])

    def standard_normal(self, size=None, **options) -> np.ndarray:
        return self._draw("standard_normal", size, **options)

    def normal(self, loc=0.0, scale=1.0, size=None) -> np.ndarray:
        return self._draw("normal", size, loc, scale)

    def uniform(self, low=0.0, high=1.0, size=None) -> np.ndarray:
        return self._draw("uniform", size, low, high)

    def exponential(self, scale=1.0, size=None) -> np.ndarray:
        return self._draw("exponential", size, scale)

    def random(self, size=None, **options) -> np.ndarray:
        return self._draw("random", size, **options)

    def integers(self, low, high=None, size=None, **options) -> np.ndarray:
        return self._draw("integers", size, low, high, **options)

    def choice(self, a, size=None, **options) -> np.ndarray:
        if np.ndim(a) > 1:
            raise ValueError("choice: per-episode draws choose from a 1-D sequence")
        return np.stack(
            [
                np.asarray(g.choice(a, size=self._rest("choice", size), **options))
                for g in self._streams
            ]
        )

    def _rest(self, method: str, size: Any) -> tuple[int, ...] | None:
        """``size`` without its row axis (checked as :meth:`_draw` does)."""
        shape = (int(size),) if np.ndim(size) == 0 and size is not None else size
        if shape is None or len(shape) == 0 or shape[0] != len(self._streams):
            raise ValueError(
                f"{method}: a per-episode draw needs size with one row per episode "
                f"({len(self._streams)}), got size={size!r}"
            )
        return tuple(shape[1:]) or None
