"""The DDPG trainer: a short in-process run with its critic attached, determinism, and what the
robust term does to the actor's gradient (nothing at k = 1, something at k < 1)."""

from dataclasses import replace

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


def test_td3_options_twin_critics_delayed_actor_and_smoothed_targets(monkeypatch):
    from sarob_audit.train import ddpg as ddpg_mod

    td3 = SHORT.as_td3()
    assert (td3.twin_critics, td3.policy_delay, td3.target_noise) == (True, 2, 0.2)
    _, nets = make_networks(td3, seed=0)
    assert len(nets.critics()) == 2 and nets.critic2_target is not None
    calls = {"actor": 0, "critic": 0}
    actor_loss_fn, critic_loss_fn = ddpg_mod.actor_loss, ddpg_mod.critic_loss

    def count(name, fn):
        def wrapped(*a, **k):
            calls[name] += 1
            return fn(*a, **k)

        return wrapped

    monkeypatch.setattr(ddpg_mod, "actor_loss", count("actor", actor_loss_fn))
    monkeypatch.setattr(ddpg_mod, "critic_loss", count("critic", critic_loss_fn))
    result = train(td3, seed=1)
    # updates every train_frequency = 2 steps, gradient_steps = 2 each, from step 60
    assert calls["critic"] == 140 and calls["actor"] == 70
    assert policy_sha256(result.policy) == policy_sha256(train(td3, seed=1).policy)
    assert policy_sha256(result.policy) != policy_sha256(train(SHORT, seed=1).policy)


def test_td3_target_is_the_smaller_critic_at_the_clipped_noisy_target_action():
    from sarob_audit.train.ddpg import critic_loss, critic_value

    cfg = replace(SHORT.as_td3(), target_noise=0.0)
    _, nets = make_networks(cfg, seed=0)
    buffer = ReplayBuffer(8, 2, 1)
    rng = np.random.default_rng(0)
    grid = make_networks(cfg, seed=0)[0].grid
    for _ in range(8):
        s = rng.uniform(-2, 2, 2)
        cell = grid.cell_index(s)[0]
        feats = grid.features(cell[None])[0]
        buffer.add(s, cell, feats, rng.uniform(-1, 1, 1), 1.0, feats, False)
    batch = buffer.batch(np.arange(8))
    with torch.no_grad():
        a = nets.action.to_actions(nets.actor_target(batch.next_x))
        q = torch.min(
            critic_value(nets.critic_target, batch.next_x, a),
            critic_value(nets.critic2_target, batch.next_x, a),
        )
        y = batch.rewards + cfg.gamma * q
        want = sum(
            torch.nn.functional.mse_loss(critic_value(c, batch.x, batch.actions), y)
            for c in (nets.critic, nets.critic2)
        )
    assert torch.allclose(critic_loss(nets, batch, cfg), want)


def test_plain_run_reads_raw_observations_and_repeats_with_its_seed():
    """plain=True: the actor reads the n raw values, the checkpoint is a plain policy whose
    critic reads raw observations too, and the same seed gives the same weights."""
    from sarob_audit.core.policy import PlainPolicy

    config = replace(SHORT, plain=True)
    policy, nets = make_networks(config, seed=0)
    assert isinstance(policy, PlainPolicy) and nets.actor[1].in_features == 2
    result = train(config, seed=0)
    saved = result.policy
    assert isinstance(saved, PlainPolicy) and saved.arch["sizes"] == [2, 64, 64, 1]
    assert "raw observation" in saved.extras["critic"].info["inputs"]
    states = np.array([[10.0, 3.0], [80.0, -2.0]])
    assert np.all(np.isfinite(saved.act(states)))
    again = train(config, seed=0).policy
    assert policy_sha256(again) == policy_sha256(saved)


def test_plain_run_validates_and_keeps_its_best_weights():
    """Validation episodes run on a plain policy too (it has no grid to ask about images)."""
    config = replace(SHORT, plain=True, eval_every=SHORT.steps // 2, eval_episodes=1)
    result = train(config, seed=0)
    assert [step for step, _ in result.validation] == [SHORT.steps // 2, SHORT.steps]
    assert result.selected_step in (SHORT.steps // 2, SHORT.steps)
