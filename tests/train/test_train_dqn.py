"""The DQN trainer: a short in-process run, determinism, and what the robust term does to the
gradient (nothing at k = 1, something at k < 1)."""

import numpy as np
import pytest
import torch

from sarob_audit.core.checkpoint import policy_sha256
from sarob_audit.errors import ConfigError
from sarob_audit.train.common import TrainResult, fold_normalizer, normalized_mlp
from sarob_audit.train.dqn import DQNConfig, ReplayBuffer, dqn_loss, make_policy, train
from sarob_audit.train.robust import CertificateGuide

SHORT = DQNConfig(steps=200, learning_starts=50, train_frequency=4, log_every=100, batch_size=32)


def test_short_run_returns_a_policy_and_logs():
    result = train(SHORT, seed=0)
    assert isinstance(result, TrainResult)
    assert result.policy.env_id == "MountainCar-v0"
    assert result.policy.arch["sizes"] == [4, 64, 64, 3]
    assert [row.step for row in result.history] == [100, 200]
    final = result.final
    assert np.isfinite(final["loss_nominal"]) and final["loss_surrogate"] == 0.0
    assert final["median_certificate"] > 0
    assert result.policy.act([[-0.5, 0.0]]).shape == (1,)


def test_same_seed_same_weights_other_seed_other_weights():
    a, b, c = train(SHORT, seed=3), train(SHORT, seed=3), train(SHORT, seed=4)
    assert policy_sha256(a.policy) == policy_sha256(b.policy)
    assert policy_sha256(a.policy) != policy_sha256(c.policy)


def test_robust_run_is_deterministic_and_differs_from_nominal():
    robust = SHORT.with_robust(k=0.5, target_radius=0.02, margin=0.5)
    a, b = train(robust, seed=1), train(robust, seed=1)
    assert policy_sha256(a.policy) == policy_sha256(b.policy)
    assert policy_sha256(a.policy) != policy_sha256(train(SHORT, seed=1).policy)
    assert sum(row.robust_pairs for row in a.history) > 0


def test_robust_settings_are_ignored_at_k_one():
    """With k = 1 the run is nominal DQN whatever the robust settings say."""
    other = SHORT.with_robust(k=1.0, target_radius=0.03, margin=2.0, cells_per_state=5)
    assert policy_sha256(train(other, seed=2).policy) == policy_sha256(train(SHORT, seed=2).policy)


def _batch_and_pairs(config, seed=0):
    """A filled buffer, one batch, and its robust pairs under a freshly initialised network."""
    policy = make_policy(config, seed)
    with torch.no_grad():
        policy.net[1].weight.mul_(6.0)  # rough action boundaries so that pairs exist
    grid = policy.grid
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(256, grid.n)
    for _ in range(256):
        s = rng.uniform(grid.low_array, grid.high_array)
        s2 = rng.uniform(grid.low_array, grid.high_array)
        cell = grid.cell_index(s)[0]
        buf.add(
            s,
            cell,
            grid.features(cell[None])[0],
            int(rng.integers(3)),
            -1.0,
            grid.features(grid.cell_index(s2))[0],
            False,
        )
    idx = np.arange(64)
    guide = CertificateGuide(policy, config.robust)
    pairs = guide.targets(buf.states[idx], buf.cells[idx])
    return (
        policy,
        buf.batch(idx),
        guide.cell_features(pairs.cells),
        torch.from_numpy(pairs.state_actions),
    )


def _grads(policy, loss):
    policy.net.zero_grad()
    loss.backward()
    return torch.cat([p.grad.reshape(-1).clone() for p in policy.net.parameters()])


def test_k_one_leaves_the_nominal_gradient_untouched():
    config = SHORT.with_robust(k=1.0, target_radius=0.03, margin=0.5)
    policy, batch, px, pa = _batch_and_pairs(config)
    assert len(pa) > 0
    target = policy.clone().net
    loss, nominal, surrogate = dqn_loss(policy.net, target, batch, config, policy.action, px, pa)
    assert surrogate is None and loss is nominal
    plain, _, _ = dqn_loss(policy.net, target, batch, config, policy.action)
    assert torch.equal(_grads(policy, loss), _grads(policy, plain))


def test_robust_term_changes_the_gradient():
    config = SHORT.with_robust(k=0.5, target_radius=0.03, margin=0.5)
    policy, batch, px, pa = _batch_and_pairs(config)
    target = policy.clone().net
    loss, nominal, surrogate = dqn_loss(policy.net, target, batch, config, policy.action, px, pa)
    assert surrogate.item() > 0
    assert loss.item() == pytest.approx(0.5 * nominal.item() + 0.5 * surrogate.item(), rel=1e-6)
    g_robust = _grads(policy, loss)
    plain, _, _ = dqn_loss(policy.net, target, batch, config, policy.action)
    g_nominal = _grads(policy, 0.5 * plain)
    assert not torch.allclose(g_robust, g_nominal)
    g_surrogate = _grads(
        policy, dqn_loss(policy.net, target, batch, config, policy.action, px, pa)[2]
    )
    assert torch.allclose(g_robust, g_nominal + 0.5 * g_surrogate, atol=1e-6)


def test_folding_the_normaliser_keeps_the_function():
    config = DQNConfig()
    policy = make_policy(config, 0)
    grid = policy.grid
    net = normalized_mlp(grid, [4, 64, 64, 3], "relu", seed=5)
    plain = fold_normalizer(
        net,
        policy.arch
        if policy.arch
        else {"type": "mlp", "sizes": [4, 64, 64, 3], "activation": "relu"},
    )
    x = torch.from_numpy(grid.features(grid.unravel(np.arange(grid.n_cells))))
    assert torch.allclose(net(x), plain(x), atol=1e-5)


@pytest.mark.parametrize(
    "changes,message",
    [
        ({"steps": 0}, "steps must be positive"),
        ({"gamma": 1.5}, "gamma must lie in"),
        ({"epsilon_end": -0.1}, "epsilon_end must lie in"),
        ({"env_id": "Pendulum-v1"}, "DQN needs discrete actions"),
        ({"env_id": "NoSuchEnv-v9"}, "unknown environment"),
    ],
)
def test_bad_options_are_named(changes, message):
    from dataclasses import replace

    with pytest.raises(ConfigError, match=message):
        train(replace(SHORT, **changes), seed=0)
