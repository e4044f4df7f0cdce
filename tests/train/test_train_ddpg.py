"""The DDPG trainer: a short in-process run with its critic attached, determinism, and what the
robust term does to the actor's gradient (nothing at k = 1, something at k < 1)."""

import numpy as np
import pytest
import torch

from sarob_audit import load, save
from sarob_audit.core.checkpoint import policy_sha256
from sarob_audit.errors import ConfigError
from sarob_audit.train.ddpg import DDPGConfig, ReplayBuffer, actor_loss, make_networks, train
from sarob_audit.train.robust import CertificateGuide

SHORT = DDPGConfig(
    env_id="sarob_audit/B1-v0",
    steps=200,
    learning_starts=60,
    batch_size=32,
    log_every=100,
    action_tau=0.05,
)


def test_short_run_returns_actor_with_critic(tmp_path):
    result = train(SHORT, seed=0)
    policy = result.policy
    assert policy.env_id == "sarob_audit/B1-v0" and not policy.action.is_discrete
    assert policy.action.tau == 0.05
    assert policy.arch["sizes"] == [4, 64, 64, 1]
    critic = policy.extras["critic"]
    assert critic.arch["sizes"] == [5, 64, 64, 1]
    assert "cell features" in critic.info["inputs"]
    assert [row.step for row in result.history] == [100, 200]
    back = load(save(policy, tmp_path / "b1.pt"))  # the critic survives a checkpoint round trip
    x = torch.from_numpy(policy.grid.features(np.array([[50, 60]])))
    a = torch.tensor([[0.3]])
    with torch.no_grad():
        q1 = critic.module(torch.cat([x, a], 1))
        q2 = back.extras["critic"].module(torch.cat([x, a], 1))
    assert torch.allclose(q1, q2)


def test_same_seed_same_weights():
    assert policy_sha256(train(SHORT, seed=5).policy) == policy_sha256(train(SHORT, seed=5).policy)


def test_robust_settings_are_ignored_at_k_one():
    other = SHORT.with_robust(k=1.0, target_radius=0.2, cells_per_state=6)
    assert policy_sha256(train(other, seed=2).policy) == policy_sha256(train(SHORT, seed=2).policy)


def _batch_and_pairs(config, seed=0):
    policy, nets = make_networks(config, seed)
    with torch.no_grad():
        nets.actor[1].weight.mul_(8.0)  # a rough actor, so that neighbouring cells differ
    grid = policy.grid
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(128, grid.n, 1)
    for _ in range(128):
        s, s2 = rng.uniform(-1.5, 1.5, 2), rng.uniform(-1.5, 1.5, 2)
        cell = grid.cell_index(s)[0]
        buf.add(
            s,
            cell,
            grid.features(cell[None])[0],
            rng.uniform(-1, 1, 1),
            -2.0,
            grid.features(grid.cell_index(s2))[0],
            False,
        )
    idx = np.arange(64)
    guide = CertificateGuide(policy, config.robust)
    pairs = guide.targets(buf.states[idx], buf.cells[idx])
    return nets, buf.batch(idx), guide.cell_features(pairs.cells), torch.from_numpy(pairs.rows)


def _grads(module, loss):
    module.zero_grad()
    loss.backward()
    return torch.cat([p.grad.reshape(-1).clone() for p in module.parameters()])


def test_k_one_leaves_the_actor_gradient_untouched():
    config = SHORT.with_robust(k=1.0, target_radius=0.15)
    nets, batch, px, rows = _batch_and_pairs(config)
    assert len(rows) > 0
    loss, nominal, surrogate = actor_loss(nets, batch, config, px, rows)
    assert surrogate is None and loss is nominal
    plain = actor_loss(nets, batch, config)[0]
    assert torch.equal(_grads(nets.actor, loss), _grads(nets.actor, plain))


def test_robust_term_changes_the_actor_gradient():
    config = SHORT.with_robust(k=0.5, target_radius=0.15)
    nets, batch, px, rows = _batch_and_pairs(config)
    loss, nominal, surrogate = actor_loss(nets, batch, config, px, rows)
    assert surrogate.item() > 0
    g = _grads(nets.actor, loss)
    g_nominal = _grads(nets.actor, 0.5 * actor_loss(nets, batch, config)[0])
    g_surrogate = _grads(nets.actor, actor_loss(nets, batch, config, px, rows)[2])
    assert not torch.allclose(g, g_nominal)
    assert torch.allclose(g, g_nominal + 0.5 * g_surrogate, atol=1e-6)


@pytest.mark.parametrize(
    "changes,message",
    [
        ({"env_id": "MountainCar-v0"}, "DDPG needs continuous"),
        ({"polyak": 0.0}, "polyak must lie in"),
        ({"action_tau": -1.0}, "action_tau must be >= 0"),
    ],
)
def test_bad_options_are_named(changes, message):
    from dataclasses import replace

    with pytest.raises(ConfigError, match=message):
        train(replace(SHORT, **changes), seed=0)
