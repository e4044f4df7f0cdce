"""Sweep every cell of a grid once and keep its action: the action table.

Because the network after the abstraction layer only sees cell bounds, one forward pass per
cell gives the policy's action on the whole (unbounded) state space. Cells are visited in
C order, in chunks, so memory stays bounded by the chunk size whatever the grid size.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import AbstractPolicy, ActionSpec
from sarob_audit.errors import GridTooLargeError
from sarob_audit.progress import Progress, null_progress

#: Largest grid the global strategy sweeps by default.
MAX_SWEEP_CELLS = 200_000_000

#: Cells per forward pass.
DEFAULT_CHUNK = 1 << 16

#: Grids with fewer cells are swept on one torch thread: their few small forward passes cost
#: less than waking and synchronising a thread pool (see ``benchmarks/bench_certify.py``).
SINGLE_THREAD_CELLS = 50_000


@dataclass(frozen=True)
class ActionTable:
    """The action of every cell of a grid."""

    grid: Grid
    """The grid that was swept."""
    action: ActionSpec
    """How the actions are to be read (discrete or continuous, ``tau``)."""
    actions: np.ndarray
    """Discrete: int array shaped ``grid.shape``. Continuous: float32 ``grid.shape + (m,)``."""
    seconds: float
    """Wall time of the sweep."""

    def lookup(self, idx: np.ndarray) -> np.ndarray:
        """Actions of cells given by ``(B, n)`` indices."""
        return self.actions[tuple(np.asarray(idx).T)]

    @property
    def flat(self) -> np.ndarray:
        """Actions in flat cell order: ``(N,)`` or ``(N, m)``."""
        if self.action.is_discrete:
            return self.actions.reshape(-1)
        return self.actions.reshape(self.grid.n_cells, -1)


def check_sweepable(grid: Grid, limit: int = MAX_SWEEP_CELLS) -> None:
    """Raise :class:`GridTooLargeError` when the grid is too large to sweep."""
    if grid.n_cells > limit:
        raise GridTooLargeError(
            f"grid has {grid.n_cells:.3g} cells (limit {limit:.3g}): "
            "use --strategy local or a coarser --granularity"
        )


@contextlib.contextmanager
def threads_for(n_cells: int) -> Iterator[None]:
    """One torch thread while evaluating fewer than :data:`SINGLE_THREAD_CELLS` cells."""
    before = torch.get_num_threads()
    if n_cells < SINGLE_THREAD_CELLS and before > 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


def cell_features_range(grid: Grid, start: int, stop: int) -> torch.Tensor:
    """Layer output ``(stop - start, 2n)`` for the flat cells ``start .. stop - 1`` (C order)."""
    return torch.from_numpy(grid.features(grid.unravel(np.arange(start, stop))))


def _blocks(grid: Grid, chunk: int):
    """Split C-ordered cells into blocks: a fixed prefix of leading indices times all trailing cells.

    Yields ``(start, leading_index_tuple, split)``; the trailing cells (dimensions ``split ..``)
    number at most ``chunk`` unless a single last dimension is larger.
    """
    split, trailing = grid.n, 1
    while split > 0 and trailing * grid.shape[split - 1] <= chunk:
        split -= 1
        trailing *= grid.shape[split]
    split = min(split, grid.n - 1)  # always at least the last dimension in the block
    trailing = int(np.prod(grid.shape[split:]))
    lead_shape = grid.shape[:split]
    for b, lead in enumerate(np.ndindex(*lead_shape) if lead_shape else [()]):
        yield b * trailing, lead, split


def sweep(
    policy: AbstractPolicy,
    *,
    chunk: int = DEFAULT_CHUNK,
    limit: int = MAX_SWEEP_CELLS,
    progress: Progress | None = None,
) -> ActionTable:
    """The action of every cell, shaped like the grid.

    The layer's output for a block of cells is built once for the trailing dimensions and
    reused for every prefix of leading indices; only the leading columns change. The network
    sees exactly the float32 values the layer emits for those cells.

    Args:
        policy: an abstract policy (its network is evaluated on each cell's bounds).
        chunk: cells per forward pass (about); memory is ``O(chunk)``.
        limit: refuse grids with more cells than this (:class:`GridTooLargeError`).
        progress: optional progress reporter (see :mod:`sarob_audit.progress`).
    """
    grid = policy.grid
    check_sweepable(grid, limit)
    progress = progress or null_progress()
    n, dims = grid.n_cells, grid.n
    spec = policy.action
    if spec.is_discrete:
        out = np.empty(n, dtype=np.int8 if spec.size <= 127 else np.int32)
    else:
        out = np.empty((n, spec.size), dtype=np.float32)
    t0 = time.perf_counter()
    block = None
    with threads_for(n), torch.inference_mode(), progress.task("sweeping cells", total=n) as bar:
        for start, lead, split in _blocks(grid, chunk):
            if block is None:  # trailing-dimension features, shared by every block
                sub = Grid(grid.low[split:], grid.high[split:], grid.granularity[split:])
                tail = cell_features_range(sub, 0, sub.n_cells)  # (P, 2 (n - split))
                block = torch.empty(len(tail), 2 * dims, dtype=torch.float32)
                m = dims - split
                block[:, split:dims] = tail[:, :m]
                block[:, dims + split :] = tail[:, m:]
            if lead:  # the leading columns: this block's fixed leading indices
                head = torch.from_numpy(grid.features(np.array([lead + (0,) * (dims - split)])))
                block[:, :split] = head[0, :split]
                block[:, dims : dims + split] = head[0, dims : dims + split]
            stop = start + len(block)
            out[start:stop] = spec.to_actions(policy.net(block)).numpy()
            bar.advance(stop - start)
    seconds = time.perf_counter() - t0
    shape = grid.shape if spec.is_discrete else (*grid.shape, spec.size)
    return ActionTable(grid, spec, out.reshape(shape), seconds)
