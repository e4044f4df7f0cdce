"""Sweep every cell of a grid once and keep its action: the action table.

Because the network after the abstraction layer only sees cell bounds, one forward pass per
cell gives the policy's action on the whole (unbounded) state space. Cells are visited in
C order, in chunks, so memory stays bounded by the chunk size whatever the grid size.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from sarob_audit.backends import Executor, LocalExecutor
from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import AbstractPolicy, ActionSpec, batch_stable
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


def _blocks(grid: Grid, chunk: int) -> tuple[int, list[tuple[int, ...]]]:
    """Split C-ordered cells into blocks: a fixed prefix of leading indices times all trailing cells.

    Returns ``(split, leads)``: block ``b`` holds the flat cells ``b * T .. (b + 1) * T - 1``
    with leading indices ``leads[b]`` (dimensions ``0 .. split - 1``) and every combination of
    the trailing dimensions ``split ..``, ``T`` cells in all; ``T`` is at most ``chunk`` unless
    a single last dimension is larger.
    """
    split, trailing = grid.n, 1
    while split > 0 and trailing * grid.shape[split - 1] <= chunk:
        split -= 1
        trailing *= grid.shape[split]
    split = min(split, grid.n - 1)  # always at least the last dimension in the block
    lead_shape = grid.shape[:split]
    return split, list(np.ndindex(*lead_shape)) if lead_shape else [()]


@dataclass(frozen=True)
class SweepJob:
    """What every block of a sweep shares (sent once to wherever the blocks run)."""

    policy: AbstractPolicy
    """The policy whose network is evaluated."""
    split: int
    """Dimensions ``0 .. split - 1`` are fixed per block; the others vary inside it."""
    tail: torch.Tensor
    """The layer's output ``(T, 2n)`` of one block with its leading columns still to fill."""


def _sweep_job(policy: AbstractPolicy, split: int) -> SweepJob:
    """The trailing-dimension features, built once and reused by every block."""
    grid, dims = policy.grid, policy.grid.n
    sub = Grid(grid.low[split:], grid.high[split:], grid.granularity[split:])
    tail = cell_features_range(sub, 0, sub.n_cells)  # (T, 2 (n - split))
    block = torch.zeros(len(tail), 2 * dims, dtype=torch.float32)
    m = dims - split
    block[:, split:dims] = tail[:, :m]
    block[:, dims + split :] = tail[:, m:]
    return SweepJob(policy, split, block)


_SCRATCH = threading.local()


def _scratch(job: SweepJob) -> torch.Tensor:
    """A writable copy of ``job.tail``, one per thread and job, reused by its blocks.

    Every block overwrites all of its leading columns and none of the others, so the copy
    never carries anything from one block into the next; it saves copying the whole block.
    """
    held = getattr(_SCRATCH, "held", None)
    if held is None or held[0] is not job:
        held = (job, job.tail.clone())
        _SCRATCH.held = held
    return held[1]


def sweep_block(job: SweepJob, lead: tuple[int, ...]) -> np.ndarray:
    """Actions ``(T,)`` or ``(T, m)`` of the block with leading indices ``lead``, in C order."""
    grid, dims, split = job.policy.grid, job.policy.grid.n, job.split
    block = job.tail
    if lead:  # the leading columns: this block's fixed leading indices
        block = _scratch(job)
        head = torch.from_numpy(grid.features(np.array([lead + (0,) * (dims - split)])))
        block[:, :split] = head[0, :split]
        block[:, dims : dims + split] = head[0, dims : dims + split]
    with torch.inference_mode():
        return job.policy.action.to_actions(batch_stable(job.policy.net, block)).numpy()


#: Blocks handed to the executor at a time: their results are written into the table before the
#: next group runs, so memory stays bounded by the group whatever the grid size.
BLOCKS_PER_MAP = 64


def sweep(
    policy: AbstractPolicy,
    *,
    chunk: int = DEFAULT_CHUNK,
    limit: int = MAX_SWEEP_CELLS,
    progress: Progress | None = None,
    executor: Executor | None = None,
) -> ActionTable:
    """The action of every cell, shaped like the grid.

    The cells are cut into blocks (:func:`sweep_block`, one forward pass each) that go through
    ``executor`` and are gathered in C order. The layer's output for a block is built once for
    the trailing dimensions and reused for every prefix of leading indices; only the leading
    columns change. The network sees exactly the float32 values the layer emits for those cells.

    Args:
        policy: an abstract policy (its network is evaluated on each cell's bounds).
        chunk: cells per forward pass (about); memory is ``O(chunk)``.
        limit: refuse grids with more cells than this (:class:`GridTooLargeError`).
        progress: optional progress reporter (see :mod:`sarob_audit.progress`).
        executor: where the blocks run (default :class:`~sarob_audit.backends.LocalExecutor`).
    """
    grid = policy.grid
    check_sweepable(grid, limit)
    progress = progress or null_progress()
    executor = executor or LocalExecutor()
    n = grid.n_cells
    spec = policy.action
    if spec.is_discrete:
        out = np.empty(n, dtype=np.int8 if spec.size <= 127 else np.int32)
    else:
        out = np.empty((n, spec.size), dtype=np.float32)
    t0 = time.perf_counter()
    split, leads = _blocks(grid, chunk)
    job = _sweep_job(policy, split)
    size = len(job.tail)
    with threads_for(n), progress.task("sweeping cells", total=n) as bar:
        for first in range(0, len(leads), BLOCKS_PER_MAP):
            group = leads[first : first + BLOCKS_PER_MAP]
            done = executor.map(sweep_block, group, shared=job, bar=bar, sizes=[size] * len(group))
            for b, actions in enumerate(done, start=first):
                out[b * size : (b + 1) * size] = actions
    _SCRATCH.__dict__.pop("held", None)  # let the policy go (blocks run here left it there)
    seconds = time.perf_counter() - t0
    shape = grid.shape if spec.is_discrete else (*grid.shape, spec.size)
    return ActionTable(grid, spec, out.reshape(shape), seconds)
