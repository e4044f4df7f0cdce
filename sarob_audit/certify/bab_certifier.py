"""The bab strategy: branch and bound over boxes of cells, for grids too large to sweep.

Each state's search (:func:`~sarob_audit.certify.box_search.search_state`) first evaluates the
cells nearest to it (the local strategy's outward search), then discharges whole boxes of cells
whose sound bounds (:class:`~sarob_audit.bounds.cells.PolicyBounds`) prove the state's action,
splits the others and enumerates small ones. It finishes with the exact certificate and its
witness, or, when a per-state budget (cells, boxes, seconds) runs out first, with a certified
interval

    radius <= eps_bar(s) <= upper,

``radius`` sound (every cell nearer has the state's action), ``upper`` the distance of the
nearest verified differing cell found (``inf`` if none) and ``exact`` false. States are
independent, so they go to the executor in shards of
:data:`~sarob_audit.certify.certifier.LOCAL_SHARD_STATES`, exactly as the local strategy's do;
every shard shares the certifier (policy, bounds and threat model).

The seconds budget is the one that depends on the machine: a state it stops may stop elsewhere
on another run. The cell and box budgets are deterministic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from sarob_audit.backends import Executor
from sarob_audit.bounds.cells import PolicyBounds
from sarob_audit.certify.box_search import SearchBudget, SearchOptions, search_state
from sarob_audit.certify.certifier import Certificates, Found, certificates_of, search_in_shards
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.certify.sweep import threads_for
from sarob_audit.core.policy import AbstractPolicy, ActionSpec
from sarob_audit.core.threat import ThreatModel
from sarob_audit.progress import Progress


def search_options(options: CertifyOptions) -> SearchOptions:
    """The branch and bound's settings for ``options``' per-state budgets."""
    budget = SearchBudget(options.cell_budget, options.box_budget, options.seconds_budget)
    return SearchOptions(budget=budget)


@dataclass(frozen=True)
class BabCertifier:
    """Certificates, or certified intervals where a budget stops, by branch and bound.

    Building one lowers the network for the bounds, so a layer they do not support raises
    :class:`~sarob_audit.errors.BoundsError` (naming it) before any state is searched.
    """

    policy: AbstractPolicy
    """The policy whose network is bounded over boxes and evaluated on single cells."""
    spec: ActionSpec
    """How actions are compared (the threat model's ``tau`` for continuous actions)."""
    threat: ThreatModel
    """Norm, weights and ``tau``."""
    options: SearchOptions
    """Per-state budgets and the search's settings."""
    strategy: Strategy = Strategy.BAB
    bounds: PolicyBounds = field(init=False, repr=False)
    """The network lowered and folded once for bounding boxes of cells."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "bounds", PolicyBounds(self.policy))

    def cell_actions(self, idx: np.ndarray) -> np.ndarray:
        """Actions of cells ``(M, n)``, on one torch thread for the searches' small batches."""
        with threads_for(len(idx)):
            return self.policy.cell_actions(idx)

    def search(self, state: np.ndarray, action: np.ndarray) -> tuple[Found, np.ndarray]:
        """One state's search ``(n,)``: what it found and its upper bound ``(1,)``."""
        with threads_for(0):
            out = search_state(
                self.bounds, self.threat, self.spec, state, action, self.options, self.cell_actions
            )
        return Found(out.radius, out.exact, out.evaluated, out.cell), out.upper

    def certify(
        self, states: np.ndarray, *, executor: Executor, progress: Progress
    ) -> Certificates:
        t0 = time.perf_counter()
        grid = self.policy.grid
        cells, actions, parts = search_in_shards(
            self, states, search_shard, executor=executor, progress=progress
        )
        found = Found.gather([p[0] for p in parts], grid.n)
        certs = certificates_of(self, states, cells, actions, found)
        upper = np.concatenate([p[1] for p in parts]) if parts else np.empty(0)
        return replace(certs, upper=_upper(certs, upper), seconds=time.perf_counter() - t0)


def _upper(certs: Certificates, searched: np.ndarray) -> np.ndarray:
    """The upper bounds as reported: the witness's own distance (``certs.upper``, rounded up),
    never below the search's distance of that cell nor the sound radius; the radius where exact.
    """
    upper = np.maximum(np.maximum(certs.upper, searched), certs.radius)
    return np.where(certs.exact, certs.radius, upper)


def search_shard(
    certifier: BabCertifier, unit: tuple[np.ndarray, np.ndarray]
) -> tuple[Found, np.ndarray]:
    """One shard of states ``(b, n)`` and their actions, searched one state at a time."""
    states, actions = unit
    parts = [certifier.search(s, a) for s, a in zip(states, actions)]
    found = Found.gather([p[0] for p in parts], states.shape[1])
    upper = np.concatenate([p[1] for p in parts]) if parts else np.empty(0)
    return found, upper
