"""The global strategy: every state answered from a swept action table.

The table (:func:`sarob_audit.certify.sweep.sweep`) holds the action of every cell, so the
certificate of a state is a search of the table alone: :class:`~sarob_audit.certify.search.
TableSearch` bounds whole blocks of cells at once and reads only the blocks that can still hold
the nearest differing cell. States go to the executor in shards of
:attr:`TableSearch.batch` states (which bounds the search's working memory); the search itself is
shared by every shard.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from sarob_audit.backends import Executor
from sarob_audit.certify.certifier import Certificates, Found, assemble, shards
from sarob_audit.certify.search import TableSearch
from sarob_audit.certify.strategy import Strategy
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.policy import ActionSpec
from sarob_audit.core.threat import ThreatModel
from sarob_audit.progress import Progress


def search_shard(search: TableSearch, unit: tuple[np.ndarray, np.ndarray]) -> Found:
    """One shard of states ``(b, n)`` and their actions: the nearest differing cells."""
    states, actions = unit
    out = search.nearest(states, actions)
    return Found(out.radius, np.ones(len(states), dtype=bool), out.evaluated, out.cell)


@dataclass(frozen=True)
class GlobalCertifier:
    """Certificates from a swept action table."""

    table: ActionTable
    """The action table of the policy (its ``seconds`` count into every result's)."""
    spec: ActionSpec
    """How actions are compared (the threat model's ``tau`` for continuous actions)."""
    threat: ThreatModel
    """Norm, weights and ``tau``."""
    strategy: Strategy = Strategy.GLOBAL

    def certify(
        self, states: np.ndarray, *, executor: Executor, progress: Progress
    ) -> Certificates:
        t0 = time.perf_counter()
        grid, table = self.table.grid, self.table
        cells = grid.cell_index(states)
        actions = table.lookup(cells)
        search = TableSearch(table, self.spec, self.threat.norm, self.threat.w)
        parts = shards(len(states), search.batch)
        units = [(states[p], actions[p]) for p in parts]
        label = f"certifying ({self.strategy.value}, {self.threat.norm.label})"
        with progress.task(label, total=len(states)) as bar:
            found = executor.map(
                search_shard, units, shared=search, bar=bar, sizes=[len(u[0]) for u in units]
            )
        found = Found.gather(found, grid.n)
        certs = assemble(
            grid, self.spec, self.threat, self.strategy, states, cells, actions, found, table.lookup
        )
        seconds = time.perf_counter() - t0 + table.seconds
        return replace(certs, seconds=seconds, sweep_seconds=table.seconds)
