"""The certifier interface: one strategy of computing certificates, one result type.

A :class:`Certifier` turns checked states ``(B, n)`` into :class:`Certificates` under one
policy and one threat model. Every strategy returns the same type, so the caller (the
:func:`~sarob_audit.certify.certificate.certify` dispatcher, reports, attacks) never asks which
one ran:

* :class:`~sarob_audit.certify.global_certifier.GlobalCertifier`: answers every state from a
  swept action table;
* :class:`~sarob_audit.certify.local_certifier.LocalCertifier`: searches outwards from each
  state's cell, evaluating only the cells it reaches.

Both find, per state, the nearest cell whose action differs (:class:`Found`) and leave the
rest to :func:`assemble`: the witness point, the witness action and the safety margin that keeps
a radius from being optimistic by a rounding error. A new strategy (a bound-based branch and
bound, say) is one more class with a ``certify`` method, registered for its
:class:`~sarob_audit.certify.strategy.Strategy` member in
:data:`sarob_audit.certify.certificate.CERTIFIERS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np

from sarob_audit.backends import Executor, workers
from sarob_audit.certify.strategy import Strategy
from sarob_audit.core.threat import Norm, ThreatModel
from sarob_audit.progress import Progress

#: Most states per unit of work handed to the executor by the per-state strategies (each
#: state's search is independent, so the unit size changes only how often the progress bar
#: moves and how evenly the units fill an executor's workers).
LOCAL_SHARD_STATES = 16

#: Units per worker an executor with several workers gets at least (while states last): one
#: state's branch and bound can take seconds, and a few large units leave a worker idle while
#: another finishes the slowest one.
UNITS_PER_WORKER = 8


@dataclass(frozen=True)
class Certificates:
    """Certificates of a batch of states, all under one threat model."""

    threat: ThreatModel
    """Norm, weights and ``tau`` the radii are measured with (``tau`` is 0 for discrete policies)."""
    strategy: Strategy
    """The strategy that produced them (``global`` or ``local``, never ``auto``)."""
    states: np.ndarray
    """The certified states ``(B, n)``."""
    cells: np.ndarray
    """Each state's cell index ``(B, n)``."""
    actions: np.ndarray
    """Each state's action ``(B,)`` or ``(B, m)``."""
    radius: np.ndarray
    """``eps_bar(s)`` per state ``(B,)``; a sound lower bound where ``exact`` is false."""
    exact: np.ndarray
    """Whether each radius is exact ``(B,)``."""
    witness: np.ndarray
    """Closest point of the nearest differing cell ``(B, n)``; NaN where there is none."""
    witness_cell: np.ndarray
    """Index of that cell ``(B, n)``; -1 where there is none."""
    witness_action: np.ndarray
    """Action at the witness ``(B,)`` or ``(B, m)``; -1 / NaN where there is none."""
    cells_evaluated: np.ndarray
    """Cells looked at per state ``(B,)``."""
    seconds: float
    """Total wall time: the certificates plus the sweep that built the action table, whether
    this call swept or was handed the table (global strategy)."""
    sweep_seconds: float = 0.0
    """Wall time of that sweep (part of ``seconds``; 0 for the local strategy)."""
    upper: np.ndarray | None = None
    """Upper bound of ``eps_bar(s)`` per state ``(B,)``: the distance of a verified witness
    (``inf`` when none was found), so ``radius <= eps_bar(s) <= upper``. Equal to ``radius``
    where ``exact``. Left ``None``, it is filled in: ``radius`` where exact, else the
    witness's distance from the state (rounded up), else ``inf``."""

    def __post_init__(self) -> None:
        if self.upper is None:
            object.__setattr__(self, "upper", _witness_upper(self))

    def __len__(self) -> int:
        return len(self.radius)

    @property
    def norm(self) -> Norm:
        """The norm radii are measured in."""
        return self.threat.norm

    @property
    def weights(self) -> np.ndarray:
        """Per-dimension weights ``w`` ``(n,)``: ``||delta|| = ||delta / w||_p``."""
        return self.threat.w

    @property
    def tau(self) -> float:
        """Continuous actions: tolerance of "same action" (0 for discrete policies)."""
        return self.threat.tau

    @property
    def all_exact(self) -> bool:
        return bool(self.exact.all())

    def certified_fraction(self, eps: float) -> float:
        """Fraction of states whose certificate exceeds ``eps`` (no ``||delta|| <= eps`` flips them)."""
        return float(np.mean(self.radius > eps)) if len(self) else float("nan")

    def acr(self, eps: float) -> float:
        """Certified action rate ACR@eps: the share of states whose certificate's lower bound
        (``radius``) exceeds ``eps`` (SA-DQN, RADIAL-RL). The same number as
        :meth:`certified_fraction`."""
        return self.certified_fraction(eps)

    @property
    def has_witness(self) -> np.ndarray:
        """Whether each state has a witness (plain policies have no cells, so by the point)."""
        return (
            ~np.isnan(self.witness).any(axis=1)
            if self.witness.shape[1]
            else self.witness_cell[:, 0] >= 0
        )

    def summary(self) -> dict:
        r = self.radius
        return {
            "states": len(r),
            "min": float(np.min(r)) if len(r) else None,
            "median": float(np.median(r)) if len(r) else None,
            "mean": float(np.mean(r)) if len(r) else None,
            "exact": self.all_exact,
        }


def _witness_upper(certs: Certificates) -> np.ndarray:
    radius = np.asarray(certs.radius, dtype=np.float64)
    upper = np.full(radius.shape, np.inf)
    if not len(radius):
        return upper
    has = ~np.isnan(certs.witness).any(axis=1)
    if has.any():
        d = certs.threat.norm.of((certs.witness[has] - certs.states[has]) / certs.threat.w, axis=1)
        upper[has] = d * (1 + 8 * certs.states.shape[1] * np.finfo(np.float64).eps)
    upper = np.maximum(upper, radius)  # the witness distance is never below a sound radius
    exact = np.asarray(certs.exact, dtype=bool)
    upper[exact] = radius[exact]
    return upper


class Certifier(Protocol):
    """One strategy of computing certificates (see the module docstring)."""

    strategy: Strategy
    """The strategy it implements (never ``auto``)."""

    def certify(
        self, states: np.ndarray, *, executor: Executor, progress: Progress
    ) -> Certificates:
        """Certificates of checked ``(B, n)`` states; units of work go through ``executor``.

        ``seconds`` covers this call and, where a table was swept for it, that sweep.
        """
        ...


@dataclass(frozen=True)
class Found:
    """Per state, the nearest differing cell a strategy found."""

    radius: np.ndarray
    """Distance to it ``(B,)`` (``inf`` if none), before the safety margin; where ``exact`` is
    false a sound lower bound instead."""
    exact: np.ndarray
    """Whether ``radius`` is exact ``(B,)``."""
    evaluated: np.ndarray
    """Cells looked at per state ``(B,)``."""
    cell: np.ndarray
    """Index of the nearest differing cell ``(B, n)``; -1 where none was found."""

    @staticmethod
    def gather(parts: list[Found], n_dims: int) -> Found:
        """The shards of a batch, in order, as one (no shards: no states)."""
        if not parts:
            empty = np.zeros(0, dtype=np.int64)
            return Found(
                np.empty(0), np.ones(0, dtype=bool), empty, np.empty((0, n_dims), np.int64)
            )
        return Found(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Found)))


def shards(n_states: int, size: int) -> list[slice]:
    """Consecutive slices of at most ``size`` states covering ``0 .. n_states - 1``."""
    return [slice(a, min(a + size, n_states)) for a in range(0, n_states, size)]


def shard_states(n_states: int, n_workers: int) -> int:
    """States per unit: :data:`LOCAL_SHARD_STATES`, fewer where that would give an executor's
    workers under :data:`UNITS_PER_WORKER` units each."""
    if n_workers <= 1:
        return LOCAL_SHARD_STATES
    return max(1, min(LOCAL_SHARD_STATES, n_states // (UNITS_PER_WORKER * n_workers)))


def search_in_shards(certifier, states: np.ndarray, search_shard, *, executor, progress):
    """The per-state searches' one loop: the cells and actions of ``states`` and, in order,
    what ``search_shard(certifier, (states, actions))`` returned for each shard of
    :func:`shard_states` states, run by ``executor``. ``certifier`` has ``policy``,
    ``strategy``, ``threat`` and ``cell_actions``."""
    cells = certifier.policy.grid.cell_index(states)
    actions = certifier.cell_actions(cells)
    size = shard_states(len(states), workers(executor))
    units = [(states[p], actions[p]) for p in shards(len(states), size)]
    label = f"certifying ({certifier.strategy.value}, {certifier.threat.norm.label})"
    with progress.task(label, total=len(states)) as bar:
        sizes = [len(u[0]) for u in units]
        parts = executor.map(search_shard, units, shared=certifier, bar=bar, sizes=sizes)
    return cells, actions, parts


def certificates_of(certifier, states, cells, actions, found: Found) -> Certificates:
    """:func:`assemble` with a per-state certifier's own grid, spec, threat, strategy and
    ``cell_actions`` (what follows :func:`search_in_shards`)."""
    return assemble(
        certifier.policy.grid,
        certifier.spec,
        certifier.threat,
        certifier.strategy,
        states,
        cells,
        actions,
        found,
        certifier.cell_actions,
    )


def witness_points(grid, states: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Per row, the state clamped into ``[lo, nextafter(hi, -inf)]`` of its cell ``(M, n)``."""
    lo, hi = grid.cell_region(cells)
    top = np.nextafter(hi, -np.inf)  # the largest float still inside [lo, hi)
    return np.minimum(np.maximum(states, lo), top)


def assemble(
    grid,
    spec,
    threat: ThreatModel,
    strategy: Strategy,
    states: np.ndarray,
    cells: np.ndarray,
    actions: np.ndarray,
    found: Found,
    cell_actions: Callable[[np.ndarray], np.ndarray],
) -> Certificates:
    """:class:`Certificates` from what a strategy found (``seconds`` left 0 for the caller).

    Finite radii are rounded down by a relative ``8 n 2^-52`` so that float rounding can never
    make them optimistic; witnesses are the closest points of the nearest differing cells and
    their actions come from ``cell_actions``, in one batch.
    """
    b, n = states.shape
    radius = found.radius.copy()
    finite = np.isfinite(radius)
    radius[finite] *= 1.0 - 8 * n * np.finfo(np.float64).eps  # never optimistic
    witness = np.full((b, n), np.nan)
    if spec.is_discrete:
        w_action = np.full(actions.shape, -1, dtype=actions.dtype)
    else:
        w_action = np.full(actions.shape, np.nan)
    has = found.cell[:, 0] >= 0
    if has.any():
        witness[has] = witness_points(grid, states[has], found.cell[has])
        w_action[has] = cell_actions(found.cell[has])
    return Certificates(
        threat=threat,
        strategy=strategy,
        states=states,
        cells=cells,
        actions=actions,
        radius=radius,
        exact=found.exact,
        witness=witness,
        witness_cell=found.cell,
        witness_action=w_action,
        cells_evaluated=found.evaluated,
        seconds=0.0,
    )
