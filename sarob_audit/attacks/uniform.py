"""Random noise: a fresh uniform draw from the eps-ball every step (or a random corner).

``corners=true`` draws extreme points instead (box corners for l_inf, the sphere for l_2, the
vertices for l_1), which the literature finds the stronger random attack.
"""

from __future__ import annotations

import numpy as np

from sarob_audit.attacks.configs import RandomConfig
from sarob_audit.attacks.interface import AttackContext, Perturbed


class RandomAttack:
    """Uniform (or extreme-point) noise inside the eps-ball."""

    gradient = False

    def __init__(self, config: RandomConfig, ctx: AttackContext) -> None:
        self.config = config
        self.ball = ctx.ball

    def perturb(self, states, clean_actions, rng) -> Perturbed:
        states = np.asarray(states, dtype=np.float64)
        draw = self.ball.corners if self.config.corners else self.ball.uniform
        u = draw(rng, len(states), self.config.eps)  # (B, n), normalised
        return Perturbed(self.ball.contain(states, states + u * self.ball.weights, self.config.eps))


def build(config: RandomConfig, ctx: AttackContext, label: str = "") -> RandomAttack:
    return RandomAttack(config, ctx)
