"""RS+MAD: minimise ``(1 - r) Q_RS(s, pi(s~)) - r * MAD(s~)`` (continuous only).

Combines the RS critic's value (see :mod:`sarob_audit.attacks.rs`) with the MAD action deviation
(see :mod:`sarob_audit.attacks.mad`) with a small weight ``ratio = r``.
"""

from __future__ import annotations

import numpy as np
import torch

from sarob_audit.attacks import gradient, rs_critic
from sarob_audit.attacks.configs import RSMADConfig
from sarob_audit.attacks.critic import ValueAttack
from sarob_audit.attacks.interface import AttackContext
from sarob_audit.attacks.mad import deviation, require_continuous


class RSMADAttack(ValueAttack):
    """RS critic value traded off against MAD's action deviation."""

    def objective(self, states: np.ndarray, clean_actions: np.ndarray) -> gradient.Objective:
        q, r = self.q, self.config.ratio
        s = torch.tensor(np.asarray(states), dtype=torch.float64)  # (B, n)
        clean = torch.tensor(np.asarray(clean_actions), dtype=torch.float32)  # (B, m)

        def score(out: torch.Tensor, x: torch.Tensor | None = None) -> torch.Tensor:
            return r * deviation(q.spec, out, clean, 1.0) - (1 - r) * q.value(
                s, q.policy_action(out)
            )

        def judge(outs: torch.Tensor) -> torch.Tensor:  # (T, B, m) -> (T, B)
            t, b = outs.shape[:2]
            value = q.value(s.repeat(t, 1), q.exact_action(outs.reshape(t * b, -1)))
            return r * deviation(q.spec, outs, clean, 1.0) - (1 - r) * value.reshape(t, b)

        return gradient.Objective(score, judge)


def build(config: RSMADConfig, ctx: AttackContext, label: str = "rs-mad") -> RSMADAttack:
    require_continuous(ctx.policy, "--rs-mad")
    q = rs_critic.obtain(ctx.policy, config.training(), ctx, label)
    return RSMADAttack(config, q, ctx)
