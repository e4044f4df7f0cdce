"""Gradient masking: the floor's true input gradient is zero; BPDA sees through it."""

from __future__ import annotations

import numpy as np
import torch

from sarob_audit.attacks import parse
from sarob_audit.attacks.gradient import input_gradient
from sarob_audit.attacks.interface import AttackContext
from sarob_audit.attacks.pgd import PGDAttack
from sarob_audit.certify import certify, sweep
from sarob_audit.certify.norms import Norm
from sarob_audit.core.threat import ThreatModel


def _states(policy, count=400, seed=0):
    rng = np.random.default_rng(seed)
    g = policy.grid
    return rng.uniform(g.low_array, g.high_array, size=(count, g.n))


def _ctx(policy, norm=Norm.INF):
    threat = ThreatModel(norm, (1.0,) * policy.grid.n)
    return AttackContext(policy, threat, sweep(policy))


def test_straight_through_forward_is_exactly_the_true_forward(bumpy):
    x = torch.as_tensor(_states(bumpy, 100), dtype=torch.float64)
    with torch.no_grad():
        assert torch.equal(bumpy(x, straight_through=True), bumpy(x))


def test_without_bpda_the_input_gradient_is_zero_and_with_it_not(bumpy):
    x = torch.as_tensor(_states(bumpy, 50), dtype=torch.float64)

    def score(out):
        return torch.nn.functional.cross_entropy(out, out.argmax(1), reduction="none")

    masked = input_gradient(bumpy, x, score, bpda=False)
    seen = input_gradient(bumpy, x, score, bpda=True)
    assert torch.count_nonzero(masked) == 0
    assert torch.count_nonzero(seen) > 0.9 * seen.numel()


def test_pgd_with_bpda_changes_actions_where_the_certificate_is_below_eps(bumpy):
    eps = 0.05
    ctx = _ctx(bumpy)
    s = _states(bumpy)
    radius = certify(bumpy, s, ThreatModel.for_policy(bumpy, "inf"), table=ctx.table).radius
    weak = radius < eps / 2  # comfortably inside the budget
    assert weak.sum() > 50
    clean = ctx.actions(s[weak])

    def rate(settings: str):
        attack = PGDAttack(parse("pgd", f"eps={eps},{settings}")[0].config, ctx)
        adv = attack.perturb(s[weak], clean, np.random.default_rng(0)).states
        return np.mean(ctx.actions(adv) != clean), adv

    masked, _ = rate("steps=20,bpda=false")
    single, _ = rate("steps=20")
    best, adv = rate("steps=20,restarts=5")
    assert masked < single - 0.3  # without BPDA only the random start counts
    assert best >= 0.9
    assert (ctx.ball.size(adv - s[weak]) <= eps).all()


def test_pgd_never_changes_an_action_inside_the_certificate(bumpy):
    eps = 0.05
    ctx = _ctx(bumpy)
    s = _states(bumpy)
    radius = certify(bumpy, s, ThreatModel.for_policy(bumpy, "inf"), table=ctx.table).radius
    safe = radius > eps
    attack = PGDAttack(parse("pgd", f"eps={eps},steps=20,restarts=2")[0].config, ctx)
    clean = ctx.actions(s[safe])
    adv = attack.perturb(s[safe], clean, np.random.default_rng(1)).states
    assert (ctx.actions(adv) == clean).all()


def test_bounded_memory_tracking_keeps_the_same_best_iterate(bumpy, monkeypatch):
    import sarob_audit.attacks.gradient as gradient

    ctx = _ctx(bumpy)
    s = _states(bumpy, 200)
    clean = ctx.actions(s)
    attack = PGDAttack(parse("pgd", "eps=0.05,steps=10,restarts=2")[0].config, ctx)
    kept_all = attack.perturb(s, clean, np.random.default_rng(0)).states
    monkeypatch.setattr(gradient, "_KEEP_ALL_BYTES", 0)
    running = attack.perturb(s, clean, np.random.default_rng(0)).states
    np.testing.assert_array_equal(kept_all, running)
