"""The SAC trainer: a short in-process run whose checkpoint carries its critic in DDPG's layout,
the squashed-Gaussian log-probability, determinism, and the train command with --algo sac."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sarob_audit import load, save
from sarob_audit.attacks.qfunction import Layout, StateInput, from_extra
from sarob_audit.cli.app import app
from sarob_audit.core.checkpoint import policy_sha256
from sarob_audit.errors import ConfigError
from sarob_audit.train.sac import SACConfig, export_policy, make_networks, train

SHORT = SACConfig(
    env_id="sarob_audit/B1-v0",
    steps=200,
    learning_starts=60,
    batch_size=32,
    log_every=100,
    action_tau=0.05,
)


def test_short_run_saves_loads_and_acts_with_its_critic(tmp_path):
    result = train(SHORT, seed=0)
    policy = result.policy
    assert result.algo == "sac" and not policy.action.is_discrete and policy.action.tau == 0.05
    assert policy.arch["sizes"] == [4, 64, 64, 1]  # the mean head alone
    assert [row.step for row in result.history] == [100, 200]
    assert result.history[-1].exploration > 0  # the entropy temperature
    back = load(save(policy, tmp_path / "b1.pt"))
    states = np.random.default_rng(0).uniform(-2, 2, size=(30, 2))
    np.testing.assert_allclose(back.act(states), policy.act(states))
    assert np.all(np.abs(back.act(states)) <= 1.0)
    # The critic attack reads it as Q(layer features, raw action).
    q = from_extra(back)
    assert (q.state_input, q.layout) == (StateInput.FEATURES, Layout.STATE_ACTION)
    s = torch.from_numpy(states)
    value = q.value(s, torch.from_numpy(back.act(states)).float())
    assert value.shape == (30,) and torch.isfinite(value).all()


def test_saved_policy_acts_by_the_trained_mean_head():
    policy, nets = make_networks(SHORT, seed=4)
    x = torch.from_numpy(policy.grid.features(np.array([[10, 20], [70, 3]])))
    saved = export_policy(nets, policy, SHORT)
    with torch.no_grad():
        want = nets.action.to_actions(nets.heads(nets.actor(x))[0])
        got = saved.action.to_actions(saved.net(x))
    torch.testing.assert_close(got, want, rtol=0, atol=1e-5)


def test_log_probability_matches_a_change_of_variables():
    policy, nets = make_networks(SHORT, seed=1)
    x = torch.from_numpy(policy.grid.features(np.array([[40, 50]])))
    out = nets.actor(x)
    a, logp = nets.sample(out, torch.Generator().manual_seed(3))
    mean, log_std = nets.heads(out)
    u = torch.atanh(a)  # B1's actions lie in [-1, 1]: a = tanh(u)
    normal = torch.distributions.Normal(mean, log_std.exp())
    want = (normal.log_prob(u) - torch.log(1 - a.pow(2) + 1e-6)).sum(dim=1)
    torch.testing.assert_close(logp, want, rtol=1e-4, atol=1e-4)


def test_same_seed_same_weights():
    assert policy_sha256(train(SHORT, seed=5).policy) == policy_sha256(train(SHORT, seed=5).policy)


def test_robust_run_logs_surrogate_and_eq6():
    result = train(replace(SHORT, action_tau=0.0).with_robust(k=0.5, target_radius=0.15), seed=0)
    last = result.history[-1]
    assert last.robust_pairs > 0 and last.loss_surrogate > 0 and np.isfinite(last.eq6)


@pytest.mark.parametrize(
    "changes,message",
    [
        ({"env_id": "CartPole-v1"}, "SAC needs continuous"),
        ({"polyak": 0.0}, "polyak must lie in"),
        ({"alpha": 0.0}, "alpha must be positive"),
    ],
)
def test_bad_options_are_named(changes, message):
    with pytest.raises(ConfigError, match=message):
        train(replace(SHORT, **changes), seed=0)


def test_train_command_with_algo_sac(tmp_path):
    out = tmp_path / "s.pt"
    result = CliRunner().invoke(
        app,
        [
            "train",
            "--env",
            "sarob_audit/B1-v0",
            "--algo",
            "sac",
            "--robust-k",
            "0.5",
            "--steps",
            "200",
            "--eval-episodes",
            "1",
            "--out",
            str(out),
            "-q",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output
    policy = load(out)
    assert policy.info["algo"] == "sac" and "critic" in policy.extras
    assert policy.info["final_metrics"]["step"] == 200
