"""PGD: projected gradient ascent that pushes the policy away from its clean action.

Discrete policies: maximise the cross-entropy of ``softmax(Q(s~))`` against the clean argmax
action ``a``, ``J(s~) = -log softmax(Q(s~))_a``. Continuous policies: maximise the squared action
distance ``J(s~) = ||(pi(s~) - pi(s)) / r||_2^2`` with ``r`` the half-range of each action
dimension. Both go through the floor with straight-through BPDA (see
:mod:`sarob_audit.attacks.gradient`); iterates whose true action differs rank first.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from sarob_audit.attacks import gradient
from sarob_audit.attacks.configs import PGDConfig
from sarob_audit.attacks.interface import AttackContext, Perturbed
from sarob_audit.core.policy import ActionSpec


def action_change_objective(spec: ActionSpec, clean_actions: np.ndarray) -> gradient.Objective:
    """The PGD objective for a batch whose clean actions are ``clean_actions``."""
    if spec.is_discrete:
        target = torch.tensor(np.asarray(clean_actions), dtype=torch.int64)  # (B,)

        def cross_entropy(out: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
            return F.cross_entropy(out, target, reduction="none")  # (B,)

        def judge(outs: torch.Tensor) -> torch.Tensor:  # (T, B, k) -> (T, B)
            # cross-entropy = logsumexp(out) - out[target], without flattening T and B
            t, b, _ = outs.shape
            picked = outs.gather(2, target.expand(t, b)[..., None])[..., 0]  # (T, B)
            ce = torch.logsumexp(outs, dim=2) - picked
            return torch.where(outs.argmax(dim=2) != target, ce + gradient.CHANGED_BONUS, ce)

        return gradient.Objective(cross_entropy, judge)
    clean = torch.tensor(np.asarray(clean_actions), dtype=torch.float32)  # (B, m)
    half = (torch.as_tensor(spec.high) - torch.as_tensor(spec.low)).to(torch.float32) / 2

    def distance(out: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return (((spec.to_actions(out) - clean) / half) ** 2).sum(dim=-1)

    def judge_continuous(outs: torch.Tensor) -> torch.Tensor:
        a = spec.to_actions(outs)  # (T, B, m)
        changed = (a - clean).abs().amax(dim=-1) > spec.tau
        return distance(outs, None) + gradient.CHANGED_BONUS * changed

    return gradient.Objective(distance, judge_continuous)


class PGDAttack:
    """PGD with random start, restarts, BPDA and the best iterate kept."""

    gradient = True

    def __init__(self, config: PGDConfig, ctx: AttackContext) -> None:
        self.config = config
        self.policy = ctx.policy
        self.spec = ctx.policy.action.with_tau(ctx.threat.tau)
        self.ball = ctx.ball

    def perturb(self, states, clean_actions, rng) -> Perturbed:
        objective = action_change_objective(self.spec, clean_actions)
        return Perturbed(
            gradient.search(self.policy, self.ball, states, self.config, objective, rng)
        )


def build(config: PGDConfig, ctx: AttackContext, label: str = "") -> PGDAttack:
    return PGDAttack(config, ctx)
