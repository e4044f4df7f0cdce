"""What every attack shares: the kinds, the build context, and the interface one attack implements.

An attack is built once per run from its settings (:func:`sarob_audit.attacks.catalog.build`)
and then asked, at every step of every episode, to perturb a batch of observations::

    perturbed = attack.perturb(states, clean_actions, rng)   # states (B, n) -> Perturbed

The episode runner then acts on ``perturbed.states`` with the policy's true forward pass, so
whatever an attack does internally, the numbers reported are what the policy really did.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from sarob_audit.attacks.ball import Ball
from sarob_audit.attacks.kinds import AttackKind as AttackKind  # re-exported for the attacks
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.policy import AbstractPolicy, observation_of
from sarob_audit.core.threat import ThreatModel
from sarob_audit.progress import Progress, null_progress


@dataclass(frozen=True)
class Perturbed:
    """What an attack returns for a batch of observations."""

    states: np.ndarray
    """The observations the policy will see ``(B, n)`` float64."""
    exact: np.ndarray | None = None
    """Cell attack only: whether each choice came from a complete enumeration ``(B,)``."""


class Attack(Protocol):
    """One configured attack, ready to perturb observations."""

    gradient: bool
    """Whether it follows input gradients (and therefore goes through the floor with BPDA)."""

    def perturb(
        self, states: np.ndarray, clean_actions: np.ndarray, rng: np.random.Generator
    ) -> Perturbed:
        """Perturb ``(B, n)`` true observations whose unperturbed actions are ``clean_actions``."""
        ...


@dataclass
class AttackContext:
    """What building an attack may need besides its own settings."""

    policy: AbstractPolicy
    """The victim."""
    threat: ThreatModel
    """Norm, weights and tolerance of the run."""
    table: ActionTable | None
    """The swept action table, when the grid was small enough to sweep."""
    make_env: Callable[[], Any] | None = None
    """Makes one environment of the victim (for attacks that learn from rollouts)."""
    progress: Progress = field(default_factory=null_progress)
    """Progress reporter for long preparation (critic training)."""
    notes: list[str] = field(default_factory=list)
    """Messages attacks leave for the report while being built (e.g. a reused critic)."""
    artifacts: dict[str, dict] = field(default_factory=dict)
    """JSON-safe facts attacks record while being built, by attack label (e.g. the critic cache)."""
    timing: dict[str, float] = field(default_factory=dict)
    """Seconds spent preparing, by attack label."""
    memo: dict[str, Any] = field(default_factory=dict)
    """Things built once per run and shared by attacks (e.g. RS critics by cache key)."""

    @property
    def ball(self) -> Ball:
        """The perturbation ball of the threat model (norm and weights, shaped like one
        observation: frames of a plain CNN have a weight per pixel)."""
        shape = observation_of(self.policy).obs_shape
        return Ball(self.threat.norm, self.threat.w.reshape(shape))

    def actions(self, states: np.ndarray) -> np.ndarray:
        """The victim's true actions of ``(B, n)`` states (table lookup when swept)."""
        if self.table is not None:
            return self.table.lookup(self.policy.grid.cell_index(states))
        return self.policy.act(states)
