"""Critic attack: minimise the checkpoint's own critic, ``Q(s, pi(s~))``.

Needs a checkpoint carrying a critic network in ``policy.extras['critic']`` (see
:mod:`sarob_audit.attacks.qfunction` for the layouts understood). Gradients go through the
policy's floor with straight-through BPDA; candidates are judged by the critic's value of the
policy's true action at the perturbed state.
"""

from __future__ import annotations

import numpy as np
import torch

from sarob_audit.attacks import gradient
from sarob_audit.attacks.configs import CriticConfig, GradientConfig
from sarob_audit.attacks.interface import AttackContext, Perturbed
from sarob_audit.attacks.qfunction import QFunction, from_extra


def value_objective(q: QFunction, states: np.ndarray) -> gradient.Objective:
    """Maximise ``-Q(s, pi(s~))`` at the true states ``s``; judged with the exact action."""
    s = torch.tensor(np.asarray(states), dtype=torch.float64)  # (B, n)

    def relaxed(out: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return -q.value(s, q.policy_action(out))  # (B,)

    def exact(outs: torch.Tensor) -> torch.Tensor:  # (T, B, m) -> (T, B)
        t, b = outs.shape[:2]
        flat = q.exact_action(outs.reshape(t * b, -1))
        return -q.value(s.repeat(t, 1), flat).reshape(t, b)

    return gradient.Objective(relaxed, exact)


class ValueAttack:
    """Sign-gradient descent on a critic's value of the policy's perturbed action."""

    gradient = True

    def __init__(self, config: GradientConfig, q: QFunction, ctx: AttackContext) -> None:
        self.config = config
        self.q = q
        self.policy = ctx.policy
        self.ball = ctx.ball

    def objective(self, states: np.ndarray, clean_actions: np.ndarray) -> gradient.Objective:
        return value_objective(self.q, states)

    def perturb(self, states, clean_actions, rng) -> Perturbed:
        objective = self.objective(states, clean_actions)
        return Perturbed(
            gradient.search(self.policy, self.ball, states, self.config, objective, rng)
        )


def build(config: CriticConfig, ctx: AttackContext, label: str = "") -> ValueAttack:
    return ValueAttack(config, from_extra(ctx.policy), ctx)
