"""Gaussian noise: i.i.d. ``N(0, sigma^2)`` per dimension per step, scaled by the norm weights.

The observation the policy sees is ``s + sigma * w * z`` with ``z ~ N(0, I)``, so with
``--weights range`` ``sigma`` is a fraction of each grid range, and with unit weights it is in
state units. ``sigma`` is a standard deviation, not a bound: the measured perturbation norms are
reported as they are. ``sigma = 0`` leaves every observation unchanged.
"""

from __future__ import annotations

import numpy as np

from sarob_audit.attacks.configs import GaussianConfig
from sarob_audit.attacks.interface import AttackContext, Perturbed


class GaussianAttack:
    """Adds fresh Gaussian noise to every observation."""

    gradient = False

    def __init__(self, config: GaussianConfig, ctx: AttackContext) -> None:
        self.sigma = config.sigma
        self.weights = ctx.threat.w

    def perturb(self, states, clean_actions, rng) -> Perturbed:
        noise = rng.standard_normal(states.shape) * (self.sigma * self.weights)  # (B, n)
        return Perturbed(np.asarray(states, dtype=np.float64) + noise)


def build(config: GaussianConfig, ctx: AttackContext, label: str = "") -> GaussianAttack:
    return GaussianAttack(config, ctx)
