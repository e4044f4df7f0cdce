"""The always-on consistency check: no attack may beat a certificate.

At every attacked step where the action changed, the true state's exact certificate
``eps_bar(s)`` is computed with the run's norm and weights (global strategy, reusing the run's
swept action table) and compared with the perturbation size ``||s~ - s||``. A change with
``||s~ - s|| < eps_bar(s)`` contradicts Definition 1, so it is a bug in the certificate or in the
attack: it is recorded as a violation, shown in every output, and raised as
:class:`~sarob_audit.errors.ConsistencyError`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sarob_audit.attacks.ball import Ball
from sarob_audit.attacks.document import RowCheck, Violation
from sarob_audit.certify.certificate import Strategy, certify
from sarob_audit.certify.strategy import DEFAULT_CELL_BUDGET, CertifyOptions
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.policy import AbstractPolicy, is_plain
from sarob_audit.core.threat import ThreatModel

#: Violations kept in full per attack (all are counted).
MAX_KEPT = 10


def certificate_radii(
    policy: AbstractPolicy,
    threat: ThreatModel,
    table: ActionTable | None,
    cell_budget: int = DEFAULT_CELL_BUDGET,
):
    """``states (B, n) -> radius (B,)``: exact certificates with the run's threat model (for a
    plain policy the sound lower bounds of its certified intervals; without a table, the local
    search's, exact or a lower bound after ``cell_budget`` cells)."""
    if is_plain(policy):
        return PlainRadii(policy, threat)
    strategy = Strategy.GLOBAL if table is not None else Strategy.LOCAL
    options = CertifyOptions(strategy, cell_budget=cell_budget)

    def radii(states: np.ndarray) -> np.ndarray:
        certs = certify(policy, states, threat, options, table=table)
        return certs.radius

    return radii


@dataclass(frozen=True)
class PlainRadii:
    """Lower bounds of a plain policy's certified intervals, for the consistency check.

    ``within(states, sizes)`` answers the check's question directly and cheaply: it bounds the
    network on the ball of radius ``size`` around each state (the perturbation that changed the
    action lies in it); a proof there would be a bug, and is returned as a radius just above
    ``size``. Otherwise it returns the largest radius in ``[0, size]`` the bisection proves.
    """

    policy: object
    threat: ThreatModel

    def __call__(self, states: np.ndarray) -> np.ndarray:
        certs = certify(self.policy, states, self.threat, CertifyOptions(Strategy.PLAIN))
        return certs.radius

    def within(self, states: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        from sarob_audit.certify.plain_certifier import PlainCertifier

        return PlainCertifier(self.policy, self.threat).lower_within(states, sizes)


@dataclass
class ConsistencyCheck:
    """Accumulates the comparison over a run; call it on every step batch."""

    threat: ThreatModel
    """Norm and weights perturbations are measured in."""
    radii: Callable[[np.ndarray], np.ndarray]
    """Certificates of a batch of states (see :func:`certificate_radii`)."""
    differs: Callable[[np.ndarray, np.ndarray], np.ndarray]
    """Which attacked actions differ from the clean ones."""
    steps: int = 0
    checked: int = 0
    violations: int = 0
    examples: list[Violation] = field(default_factory=list)
    min_margin: float = float("inf")

    def __call__(self, states, perturbed, clean, attacked) -> None:
        self.steps += len(states)
        changed = np.flatnonzero(self.differs(attacked, clean))
        if not len(changed):
            return
        ball = Ball(self.threat.norm, self.threat.w.reshape(np.shape(states)[1:]))
        size = ball.size(perturbed[changed] - states[changed])
        within = getattr(self.radii, "within", None)
        radius = (
            within(states[changed], size) if within is not None else self.radii(states[changed])
        )
        self.checked += len(changed)
        self.min_margin = min(self.min_margin, float(np.min(size - radius)))
        bad = np.flatnonzero(size < radius)
        self.violations += len(bad)
        for k in bad[: max(0, MAX_KEPT - len(self.examples))]:
            i = changed[k]
            self.examples.append(
                Violation(states[i].copy(), perturbed[i].copy(), float(size[k]), float(radius[k]))
            )

    def fresh(self) -> ConsistencyCheck:
        """The same check with nothing counted yet (one per block of episodes)."""
        return ConsistencyCheck(self.threat, self.radii, self.differs)

    def merge(self, other: ConsistencyCheck) -> None:
        """Add what ``other`` counted (blocks merge in order, so the examples keep that order)."""
        self.steps += other.steps
        self.checked += other.checked
        self.violations += other.violations
        self.min_margin = min(self.min_margin, other.min_margin)
        self.examples.extend(other.examples[: max(0, MAX_KEPT - len(self.examples))])

    def result(self) -> RowCheck:
        """The verdict of the run, as the attack document records it."""
        return RowCheck(
            self.steps,
            self.checked,
            self.violations,
            self.min_margin,
            tuple(self.examples),
        )
