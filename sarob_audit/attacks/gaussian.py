"""Gaussian noise: i.i.d. ``N(0, sigma^2)`` per dimension per step, scaled by the norm weights.

The observation the policy sees is ``s + sigma * w * z`` with ``z ~ N(0, I)``, so with
``--weights range`` ``sigma`` is a fraction of each grid range, and with unit weights it is in
state units. ``sigma`` is a standard deviation, not a bound: the measured perturbation norms are
reported as they are. ``sigma = 0`` leaves every observation unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sarob_audit.attacks.interface import AttackContext, Perturbed
from sarob_audit.attacks.settings import non_negative, setting


@dataclass(frozen=True, kw_only=True)
class GaussianConfig:
    """Gaussian noise settings."""

    sigma: float = setting(parse=non_negative, help="standard deviation, in units of the weights")
    """Standard deviation of the noise, per dimension, in units of the norm weights."""


class GaussianAttack:
    """Adds fresh Gaussian noise to every observation."""

    gradient = False

    def __init__(self, config: GaussianConfig, ctx: AttackContext) -> None:
        self.sigma = config.sigma
        self.weights = ctx.threat.weights

    def perturb(self, states, clean_actions, rng) -> Perturbed:
        noise = rng.standard_normal(states.shape) * (self.sigma * self.weights)  # (B, n)
        return Perturbed(np.asarray(states, dtype=np.float64) + noise)


def build(config: GaussianConfig, ctx: AttackContext, label: str = "") -> GaussianAttack:
    return GaussianAttack(config, ctx)
