"""The PPO trainer: short in-process runs for discrete and continuous actions, a checkpoint round
trip, determinism, GAE against a hand computation, and the train command with --algo ppo."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sarob_audit import load, save
from sarob_audit.cli.app import app
from sarob_audit.core.checkpoint import policy_sha256
from sarob_audit.core.policy import ActionSpec
from sarob_audit.errors import ConfigError
from sarob_audit.train.ppo import PPOConfig, Rollout, export_policy, make_networks, train

DISCRETE = PPOConfig(env_id="CartPole-v1", steps=256, num_steps=128, log_every=128)
CONTINUOUS = PPOConfig(
    env_id="sarob_audit/B1-v0", steps=200, num_steps=64, log_every=100, action_tau=0.05
)


def test_discrete_run_saves_loads_and_acts(tmp_path):
    result = train(DISCRETE, seed=0)
    policy = result.policy
    assert result.algo == "ppo" and policy.action.is_discrete and policy.action.size == 2
    assert policy.arch["sizes"] == [8, 64, 64, 2] and policy.extras == {}
    assert [row.step for row in result.history] == [128, 256]
    assert np.isfinite(result.history[-1].loss_nominal)
    back = load(save(policy, tmp_path / "cp.pt"))
    states = np.random.default_rng(0).uniform(-2, 2, size=(50, 4))
    assert np.array_equal(back.act(states), policy.act(states))
    with torch.no_grad():  # the saved policy acts by the argmax of its logits
        logits = policy.net(torch.from_numpy(policy.grid.features(policy.grid.cell_index(states))))
    assert np.array_equal(policy.act(states), logits.argmax(dim=1).numpy())


def test_continuous_run_acts_by_the_squashed_mean(tmp_path):
    result = train(CONTINUOUS, seed=0)
    policy = result.policy
    assert not policy.action.is_discrete and policy.action.tau == 0.05
    assert policy.arch["sizes"] == [4, 64, 64, 1]
    # V(s) is not a Q(s, a): it is not offered to critic attacks as one.
    assert "critic" not in policy.extras
    assert [row.step for row in result.history] == [100, 200]
    back = load(save(policy, tmp_path / "b1.pt"))
    states = np.random.default_rng(1).uniform(-2, 2, size=(20, 2))
    acts = back.act(states)
    assert acts.shape == (20, 1) and np.all(np.abs(acts) <= 1.0)
    np.testing.assert_allclose(acts, policy.act(states))


def test_saved_policy_is_the_trained_actor_mean():
    policy, nets = make_networks(CONTINUOUS, seed=2)
    with torch.no_grad():
        nets.actor[-1].weight.mul_(100.0)  # away from the near-zero initial outputs
    x = torch.from_numpy(policy.grid.features(np.array([[10, 20], [70, 3], [99, 99]])))
    saved = export_policy(policy, CONTINUOUS)
    with torch.no_grad():
        want = nets.action.to_actions(nets.distribution(nets.actor(x)).mean)
        got = saved.action.to_actions(saved.net(x))
    torch.testing.assert_close(got, want, rtol=0, atol=1e-5)


def test_same_seed_same_weights():
    assert policy_sha256(train(DISCRETE, seed=3).policy) == policy_sha256(
        train(DISCRETE, seed=3).policy
    )


def test_robust_settings_are_ignored_at_k_one():
    other = DISCRETE.with_robust(k=1.0, target_radius=0.2, cells_per_state=5)
    assert policy_sha256(train(other, seed=1).policy) == policy_sha256(
        train(DISCRETE, seed=1).policy
    )


def test_robust_run_logs_surrogate_and_eq6():
    result = train(DISCRETE.with_robust(k=0.5, target_radius=0.05), seed=0)
    last = result.history[-1]
    assert last.robust_pairs > 0 and last.loss_surrogate > 0
    assert np.isfinite(last.eq6) and last.median_certificate >= 0


def test_gae_matches_a_hand_computation():
    buf = Rollout(3, 1, ActionSpec.discrete(2))
    buf.rewards[:] = [1.0, 2.0, 3.0]
    buf.values[:] = [0.5, 0.25, 1.0]
    buf.ends[:] = [0.0, 1.0, 0.0]  # the episode ends after step 1
    g, lam = 0.9, 0.5
    d2 = 3.0 + g * 4.0 - 1.0  # bootstraps from next_value = 4
    d1 = 2.0 - 0.25  # no bootstrap across the end
    d0 = 1.0 + g * 0.25 - 0.5
    want = [d0 + g * lam * d1, d1, d2]
    np.testing.assert_allclose(buf.advantages(3, 4.0, g, lam), want, rtol=1e-6)


@pytest.mark.parametrize(
    "changes,message",
    [
        ({"env_id": "CartPole-v1", "action_tau": 0.1}, "action_tau applies to continuous"),
        ({"num_minibatches": 500}, "num_minibatches .500. exceeds num_steps"),
        ({"gae_lambda": 1.5}, "gae_lambda must lie in"),
        ({"clip_coef": -0.1}, "clip_coef must be >= 0"),
    ],
)
def test_bad_options_are_named(changes, message):
    with pytest.raises(ConfigError, match=message):
        train(replace(DISCRETE, **changes), seed=0)


def test_train_command_with_algo_ppo(tmp_path):
    out = tmp_path / "p.pt"
    result = CliRunner().invoke(
        app,
        [
            "train",
            "--env",
            "Pendulum-v1",
            "--algo",
            "ppo",
            "--robust-k",
            "0.5",
            "--action-tau",
            "0.1",
            "--steps",
            "300",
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
    assert policy.info["algo"] == "ppo" and policy.info["robust_k"] == 0.5
    assert policy.action.tau == 0.1 and policy.info["config"]["num_steps"] == 2048
    assert policy.info["final_metrics"]["step"] == 300
