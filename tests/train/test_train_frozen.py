"""Freezing the critics while the actor's loss runs through them changes no gradient of the
actor and leaves the critics' own gradients alone."""

from __future__ import annotations

import contextlib

import numpy as np
import torch

from sarob_audit.train import ddpg, sac
from sarob_audit.train.common import ReplayBuffer, frozen


def _batch(policy, rows=32, seed=0):
    grid, rng = policy.grid, np.random.default_rng(seed)
    buffer = ReplayBuffer(rows, grid.n, policy.action.size)
    for _ in range(rows):
        s = rng.uniform(grid.low_array, grid.high_array)
        feats = grid.features(grid.cell_index(s))[0]
        action = rng.uniform(policy.action.low, policy.action.high)
        buffer.add(s, grid.cell_index(s)[0], feats, action, 1.0, feats, False)
    return buffer.batch(np.arange(rows))


def _actor_grads(loss_of, actor, critics, freeze):
    for net in (actor, *critics):
        net.zero_grad(set_to_none=True)
    if freeze:
        with frozen(*critics):
            loss_of().backward()
    else:
        loss_of().backward()
    return [p.grad.clone() for p in actor.parameters()], [
        p.grad for c in critics for p in c.parameters()
    ]


def test_ddpg_actor_gradients_are_the_same_and_the_critic_gets_none():
    cfg = ddpg.DDPGConfig(env_id="Pendulum-v1")
    _, nets = ddpg.make_networks(cfg, 0)
    batch = _batch(ddpg.make_networks(cfg, 0)[0])
    loss = lambda: ddpg.actor_loss(nets, batch, cfg)[0]  # noqa: E731
    plain, critic_plain = _actor_grads(loss, nets.actor, [nets.critic], freeze=False)
    kept, critic_kept = _actor_grads(loss, nets.actor, [nets.critic], freeze=True)
    for a, b in zip(plain, kept):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert all(g is not None for g in critic_plain)  # without freezing the critic gets some
    assert all(g is None for g in critic_kept)
    assert all(p.requires_grad for p in nets.critic.parameters())  # restored


def test_sac_actor_gradients_are_the_same_and_the_critics_get_none():
    cfg = sac.SACConfig(env_id="Pendulum-v1")
    policy, nets = sac.make_networks(cfg, 0)
    batch = _batch(policy)
    critics = [nets.critic1, nets.critic2]

    def loss():
        return sac.actor_loss(nets, batch, cfg, torch.Generator().manual_seed(0))[0]

    plain, _ = _actor_grads(loss, nets.actor, critics, freeze=False)
    kept, critic_kept = _actor_grads(loss, nets.actor, critics, freeze=True)
    for a, b in zip(plain, kept):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert all(g is None for g in critic_kept)


def test_frozen_restores_requires_grad_after_an_error():
    net = torch.nn.Linear(2, 1)
    try:
        with frozen(net, None):
            assert not any(p.requires_grad for p in net.parameters())
            raise RuntimeError("boom")
    except RuntimeError:
        pass
    assert all(p.requires_grad for p in net.parameters())


def _weights(result) -> list[torch.Tensor]:
    return [t.clone() for _, t in sorted(result.policy.net.state_dict().items())]


def test_a_short_run_trains_the_same_weights_with_the_critics_left_unfrozen(monkeypatch):
    """Freezing the critics changes no weight: the same short TD3 run (with the robust term)
    with the critics' parameter gradients computed, as before, gives bit-identical weights."""
    from dataclasses import replace

    from sarob_audit.train.settings import RobustConfig

    robust = RobustConfig(k=0.5, target_radius=0.1, cells_per_state=1, pair_states=16)
    base = ddpg.DDPGConfig(
        env_id="Pendulum-v1", steps=700, learning_starts=300, log_every=10**9, eval_every=0
    )
    cfg = replace(base.as_td3(), robust=robust)
    fast = _weights(ddpg.train(cfg, seed=0))

    @contextlib.contextmanager
    def not_frozen(*modules):
        yield

    monkeypatch.setattr(ddpg, "frozen", not_frozen)
    slow = _weights(ddpg.train(cfg, seed=0))
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
