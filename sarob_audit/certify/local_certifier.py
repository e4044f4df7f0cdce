"""The local strategy: an outward search from each state's cell, evaluating cells on demand.

For grids too large to sweep. Each state's search (:func:`~sarob_audit.certify.search.
nearest_differing`) evaluates the network on the cells it reaches, in batches, and stops at the
first round that meets a differing cell; when the next round would exceed the cell budget it
settles for a sound lower bound marked ``exact=False``. States are independent, so they go to
the executor in shards of :data:`~sarob_audit.certify.certifier.LOCAL_SHARD_STATES`; every shard
shares the policy and the threat model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from sarob_audit.backends import Executor
from sarob_audit.certify.certifier import Certificates, Found, certificates_of, search_in_shards
from sarob_audit.certify.search import axis_distances, nearest_differing
from sarob_audit.certify.strategy import Strategy
from sarob_audit.certify.sweep import threads_for
from sarob_audit.core.policy import AbstractPolicy, ActionSpec
from sarob_audit.core.threat import ThreatModel
from sarob_audit.progress import Progress

#: Each round of a local search evaluates at least this many cells (one forward pass).
MIN_BATCH = 64


@dataclass(frozen=True)
class LocalCertifier:
    """Certificates by budgeted outward searches, with no action table."""

    policy: AbstractPolicy
    """The policy whose network evaluates the cells the searches reach."""
    spec: ActionSpec
    """How actions are compared (the threat model's ``tau`` for continuous actions)."""
    threat: ThreatModel
    """Norm, weights and ``tau``."""
    budget: int
    """Most cells evaluated per state before settling for a lower bound."""
    strategy: Strategy = Strategy.LOCAL

    def cell_actions(self, idx: np.ndarray) -> np.ndarray:
        """Actions of cells ``(M, n)``, on one torch thread for the searches' small batches."""
        with threads_for(len(idx)):
            return self.policy.cell_actions(idx)

    def search(self, state: np.ndarray, action: np.ndarray) -> Found:
        """The nearest differing cell of one state ``(n,)`` (as a one-row :class:`Found`)."""
        dists = axis_distances(self.policy.grid, state, self.threat.w)

        def differs(idx):
            return self.spec.differs(
                self.cell_actions(idx), np.broadcast_to(action, (len(idx), *action.shape))
            )

        out = nearest_differing(
            dists, self.threat.norm, differs, budget=self.budget, min_batch=MIN_BATCH
        )
        cell = np.full((1, len(state)), -1, dtype=np.int64)
        if out.cell is not None:
            cell[0] = out.cell
        return Found(
            np.array([out.radius]),
            np.array([out.exact]),
            np.array([out.evaluated], dtype=np.int64),
            cell,
        )

    def certify(
        self, states: np.ndarray, *, executor: Executor, progress: Progress
    ) -> Certificates:
        t0 = time.perf_counter()
        grid = self.policy.grid
        cells, actions, found = search_in_shards(
            self, states, search_shard, executor=executor, progress=progress
        )
        found = Found.gather(found, grid.n)
        certs = certificates_of(self, states, cells, actions, found)
        return replace(certs, seconds=time.perf_counter() - t0)


def search_shard(certifier: LocalCertifier, unit: tuple[np.ndarray, np.ndarray]) -> Found:
    """One shard of states ``(b, n)`` and their actions, searched one state at a time."""
    states, actions = unit
    return Found.gather([certifier.search(s, a) for s, a in zip(states, actions)], states.shape[1])
