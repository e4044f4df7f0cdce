"""Models that stable-baselines3 itself trained on abstract observations, imported and compared.

Each model trains for a few hundred steps on ``AbstractionWrapper`` observations, is saved with
``model.save``, imported with ``sarob-audit import sb3`` and loaded back; the imported policy's
``act(raw_state)`` must equal sb3's ``predict(wrapped_state, deterministic=True)`` on states
that include cell edges, one ulp either side of them, and states outside the grid.
"""

from __future__ import annotations

import hashlib

import gymnasium
import numpy as np
import pytest
import torch
from integrations.probe_states import boundary_states
from typer.testing import CliRunner

from sarob_audit import load
from sarob_audit.cli.app import app
from sarob_audit.envs.defaults import default_grid
from sarob_audit.integrations import AbstractionWrapper

sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed")

runner = CliRunner()


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def run(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


def probe_states(grid, seed: int, count: int = 300) -> np.ndarray:
    """Boundary probes plus uniform states over (and a little beyond) the grid."""
    rng = np.random.default_rng(seed)
    span = grid.high_array - grid.low_array
    uniform = rng.uniform(
        grid.low_array - 0.05 * span, grid.high_array + 0.05 * span, (count, grid.n)
    )
    return np.concatenate([boundary_states(grid, rng, count), uniform])


def wrapped(env: AbstractionWrapper, states: np.ndarray) -> np.ndarray:
    return np.stack([env.observation(s) for s in states])


def import_zip(path, env_id, tmp_path, *extra):
    out = tmp_path / f"{path.stem}.pt"
    result = run("import", "sb3", path, "--env", env_id, *extra, "--out", out)
    assert result.exit_code == 0, result.output
    return load(out), result


def test_dqn_mountaincar(tmp_path):
    env = AbstractionWrapper(gymnasium.make("MountainCar-v0"))
    model = sb3.DQN(
        "MlpPolicy",
        env,
        learning_starts=100,
        buffer_size=2000,
        seed=0,
        policy_kwargs=dict(net_arch=[32, 32]),
    )
    model.learn(600)
    model.save(tmp_path / "dqn.zip")
    policy, result = import_zip(tmp_path / "dqn.zip", "MountainCar-v0", tmp_path)

    states = probe_states(env.grid, seed=1)
    want, _ = model.predict(wrapped(env, states), deterministic=True)
    got = policy.act(states)
    assert np.array_equal(got, want)
    assert len(np.unique(want)) >= 2  # the comparison sees more than one action
    q_sb3 = model.q_net(torch.as_tensor(wrapped(env, states))).detach().numpy()
    np.testing.assert_allclose(policy.q_values(states), q_sb3, rtol=1e-5, atol=1e-6)

    info = policy.info
    assert info["algorithm"] == "DQN" and info["sb3_version"] == sb3.__version__
    assert info["source_sha256"] == hashlib.sha256((tmp_path / "dqn.zip").read_bytes()).hexdigest()
    assert (
        info["command"].startswith("sarob-audit import sb3 ")
        and "--env MountainCar-v0" in info["command"]
    )
    assert info["activation"] == "relu" and "DQN default" in info["activation_source"]
    assert policy.arch == {"type": "mlp", "sizes": [4, 32, 32, 3], "activation": "relu"}
    assert policy.grid == default_grid("MountainCar-v0") and policy.env_id == "MountainCar-v0"
    assert f"DQN (stable-baselines3 {sb3.__version__})" in result.stdout


def test_ppo_cartpole_custom_grid_and_activation(tmp_path):
    grid = default_grid("CartPole-v1", granularity=[0.8, 1.0, 0.07, 0.5])
    env = AbstractionWrapper(gymnasium.make("CartPole-v1"), grid=grid)
    model = sb3.PPO(
        "MlpPolicy",
        env,
        n_steps=128,
        batch_size=64,
        n_epochs=2,
        seed=0,
        policy_kwargs=dict(net_arch=dict(pi=[24, 16], vf=[8]), activation_fn=torch.nn.ReLU),
    )
    model.learn(256)
    model.save(tmp_path / "ppo.zip")

    refused = run(
        "import", "sb3", tmp_path / "ppo.zip", "--env", "CartPole-v1", "--out", tmp_path / "x.pt"
    )
    assert refused.exit_code == 3 and "--granularity" in refused.output
    # trained with cells of 0.8 in dimension 0: its lower bounds stop at 1.6, the default grid's
    # (cells of 0.4) reach 2.0
    assert "observation 0 (the lower bound of grid dimension 0) is declared in [-2.4, 1.6]" in (
        refused.output
    )
    assert "gives it the value 2" in refused.output
    assert not (tmp_path / "x.pt").exists()

    policy, _ = import_zip(
        tmp_path / "ppo.zip", "CartPole-v1", tmp_path, "--granularity", "0.8,1,0.07,0.5"
    )
    states = probe_states(grid, seed=2)
    want, _ = model.predict(wrapped(env, states), deterministic=True)
    assert np.array_equal(policy.act(states), want)
    assert len(np.unique(want)) == 2
    assert policy.arch == {"type": "mlp", "sizes": [8, 24, 16, 2], "activation": "relu"}
    assert "readable copy" in policy.info["activation_source"]


def test_ppo_continuous_with_squashed_gsde(tmp_path):
    env = AbstractionWrapper(gymnasium.make("MountainCarContinuous-v0"))
    model = sb3.PPO(
        "MlpPolicy",
        env,
        n_steps=128,
        batch_size=64,
        n_epochs=1,
        seed=0,
        use_sde=True,
        policy_kwargs=dict(squash_output=True, net_arch=[16]),
    )
    model.learn(128)
    with torch.no_grad():  # spread the means over the whole tanh range
        model.policy.action_net.weight.normal_(0.0, 3.0, generator=torch.Generator().manual_seed(0))
    model.save(tmp_path / "ppo_sde.zip")
    policy, _ = import_zip(tmp_path / "ppo_sde.zip", "MountainCarContinuous-v0", tmp_path)

    states = probe_states(env.grid, seed=3)
    want, _ = model.predict(wrapped(env, states), deterministic=True)
    got = policy.act(states)
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-6)
    assert want.min() < -0.5 and want.max() > 0.5
    assert policy.action.low == (-1.0,) and policy.info["activation"] == "tanh"


def test_plain_continuous_ppo_is_refused(tmp_path):
    env = AbstractionWrapper(gymnasium.make("MountainCarContinuous-v0"))
    model = sb3.PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0)
    model.save(tmp_path / "ppo_box.zip")
    result = run(
        "import",
        "sb3",
        tmp_path / "ppo_box.zip",
        "--env",
        "MountainCarContinuous-v0",
        "--out",
        tmp_path / "x.pt",
    )
    assert result.exit_code == 3
    assert "clipped to the action bounds" in result.output and "squash_output=True" in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_model_trained_on_raw_observations_is_a_plain_policy_and_refuses_a_grid(tmp_path):
    model = sb3.DQN("MlpPolicy", gymnasium.make("MountainCar-v0"), buffer_size=100, seed=0)
    model.save(tmp_path / "raw.zip")
    result = run(
        "import", "sb3", tmp_path / "raw.zip", "--env", "MountainCar-v0", "--cells", "4",
        "--out", tmp_path / "x.pt",
    )  # fmt: skip
    assert result.exit_code == 3
    assert "reads the 2 raw observation values, so it is imported as a plain policy" in (
        result.output
    )
    assert len(result.output.strip().splitlines()) == 1
    out = tmp_path / "plain.pt"
    result = run("import", "sb3", tmp_path / "raw.zip", "--env", "MountainCar-v0", "--out", out)
    assert result.exit_code == 0 and "none (a plain policy)" in result.output
    assert load(out).kind == "plain"


def test_other_algorithms_are_refused(tmp_path):
    model = sb3.A2C(
        "MlpPolicy", AbstractionWrapper(gymnasium.make("CartPole-v1")), n_steps=8, seed=0
    )
    model.save(tmp_path / "a2c.zip")
    result = run(
        "import", "sb3", tmp_path / "a2c.zip", "--env", "CartPole-v1", "--out", tmp_path / "x.pt"
    )
    assert result.exit_code == 3 and "A2C" in result.output and "only DQN and PPO" in result.output


def test_sb3_env_checker_accepts_the_wrapper():
    from stable_baselines3.common.env_checker import check_env

    check_env(AbstractionWrapper(gymnasium.make("CartPole-v1")), warn=False)
