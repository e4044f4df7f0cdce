"""RS attack: minimise a learned Robust Sarsa critic, ``Q_RS(s, pi(s~))``.

The critic is trained on the victim's own rollouts the first time and cached (see
:mod:`sarob_audit.attacks.rs_critic`); then each step takes sign-gradient steps through the
policy's floor (BPDA) that lower ``Q_RS`` of the action taken at the perturbed state, judging
candidates by ``Q_RS`` of the policy's true action.
"""

from __future__ import annotations

from sarob_audit.attacks import rs_critic
from sarob_audit.attacks.configs import RSConfig
from sarob_audit.attacks.critic import ValueAttack
from sarob_audit.attacks.interface import AttackContext


def build(config: RSConfig, ctx: AttackContext, label: str = "rs") -> ValueAttack:
    q = rs_critic.obtain(ctx.policy, config.training(), ctx, label)
    return ValueAttack(config, q, ctx)
