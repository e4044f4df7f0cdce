"""MAD: maximise the action deviation ``sum(((mu(s~) - mu(s)) / sigma_bar)^2)`` (continuous only).

``mu`` is the policy's tanh-squashed action and ``sigma_bar`` the per-dimension scale of the
deviation; deterministic policies have no action noise, so ``sigma_bar`` defaults to 1 (raw
action units) and may be set with ``sigma=``. Gradients go through the floor with BPDA. On a
discrete policy the attack is refused: PGD is its discrete counterpart.
"""

from __future__ import annotations

import numpy as np
import torch

from sarob_audit.attacks import gradient
from sarob_audit.attacks.configs import MADConfig
from sarob_audit.attacks.interface import AttackContext, Perturbed
from sarob_audit.core.policy import AbstractPolicy, ActionSpec
from sarob_audit.errors import ConfigError


def require_continuous(policy: AbstractPolicy, option: str) -> None:
    if policy.action.is_discrete:
        raise ConfigError(
            f"{option} works on continuous-action policies only; this model is discrete "
            f"({policy.action.size} actions): use --pgd or --cell"
        )


def deviation(
    spec: ActionSpec, out: torch.Tensor, clean: torch.Tensor, sigma: float
) -> torch.Tensor:
    """``sum(((mu(s~) - mu(s)) / sigma)^2)`` over the last axis: ``(..., B, m) -> (..., B)``."""
    return (((spec.to_actions(out) - clean) / sigma) ** 2).sum(dim=-1)


def mad_objective(spec: ActionSpec, clean_actions: np.ndarray, sigma: float) -> gradient.Objective:
    clean = torch.tensor(np.asarray(clean_actions), dtype=torch.float32)  # (B, m)

    def dev(out: torch.Tensor, x: torch.Tensor | None = None) -> torch.Tensor:
        return deviation(spec, out, clean, sigma)

    return gradient.Objective(dev, dev)


class MADAttack:
    """Maximal action deviation with BPDA and the best iterate kept."""

    gradient = True

    def __init__(self, config: MADConfig, ctx: AttackContext) -> None:
        require_continuous(ctx.policy, "--mad")
        self.config = config
        self.policy = ctx.policy
        self.ball = ctx.ball

    def perturb(self, states, clean_actions, rng) -> Perturbed:
        objective = mad_objective(self.policy.action, clean_actions, self.config.sigma)
        return Perturbed(
            gradient.search(self.policy, self.ball, states, self.config, objective, rng)
        )


def build(config: MADConfig, ctx: AttackContext, label: str = "") -> MADAttack:
    return MADAttack(config, ctx)
