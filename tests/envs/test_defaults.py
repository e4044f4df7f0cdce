"""Default grids and make_env: every default builds, covers its env, and errors are one line."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from sarob_audit.core.grid import Grid
from sarob_audit.envs import DEFAULTS, default_grid, env_defaults, make_env
from sarob_audit.errors import ConfigError, GridError

IDS = sorted(DEFAULTS)
#: The MuJoCo systems (the [mujoco] extra): 4-D InvertedPendulum sweeps, the others do not.
MUJOCO = ("InvertedPendulum-v5", "Reacher-v5", "Hopper-v5", "Ant-v5")
HIGH_DIM = {"Reacher-v5": 10, "Hopper-v5": 11, "Ant-v5": 27}


def test_table_has_the_expected_environments():
    assert set(IDS) == {
        "MountainCar-v0",
        "MountainCarContinuous-v0",
        "CartPole-v1",
        "Pendulum-v1",
        "sarob_audit/B1-v0",
        "sarob_audit/ACC-v0",
        *MUJOCO,
    }


@pytest.mark.parametrize("env_id", [i for i in IDS if i not in HIGH_DIM])
def test_default_grid_builds_with_a_sweepable_size(env_id):
    grid = default_grid(env_id)
    assert isinstance(grid, Grid)
    assert 500 <= grid.n_cells <= 200_000
    assert env_defaults(env_id).grid == grid


@pytest.mark.parametrize("env_id", sorted(HIGH_DIM))
def test_high_dimensional_grids_have_16_cells_a_dimension_and_go_local(env_id):
    from sarob_audit.certify.certificate import Strategy, resolve_strategy

    grid = default_grid(env_id)
    assert grid.n == HIGH_DIM[env_id] and set(grid.shape) == {16}
    assert resolve_strategy(grid, Strategy.AUTO) is not Strategy.GLOBAL


def test_ant_is_made_with_its_27_dimensional_observation_by_default():
    assert env_defaults("Ant-v5").make_kwargs == (("include_cfrc_ext_in_observation", False),)
    assert make_env("Ant-v5").observation_space.shape == (27,)
    # an explicit option still wins over the default one
    assert make_env("Ant-v5", include_cfrc_ext_in_observation=True).observation_space.shape == (
        105,
    )


@pytest.mark.parametrize("env_id", MUJOCO)
def test_mujoco_bounds_cover_random_rollouts(env_id):
    """At least 99.5% of the states of a few seeded random episodes lie inside the grid."""
    grid = default_grid(env_id)
    env = make_env(env_id)
    env.action_space.seed(0)
    seen = []
    for seed in range(10 if env_id != "InvertedPendulum-v5" else 30):
        obs, _ = env.reset(seed=seed)
        for _ in range(300):
            seen.append(obs)
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                break
    seen = np.array(seen, dtype=np.float64)
    inside = np.all((seen >= grid.low_array) & (seen <= grid.high_array), axis=1)
    assert len(seen) >= 100 and inside.mean() >= 0.995, (len(seen), inside.mean())


def test_hopper_bounds_cover_a_hopping_policy():
    """At least 99.5% of the states of seeded episodes of the bundled plain Hopper model (a
    trained hopping policy, no layer) lie inside Hopper's grid: the layer need not clamp them."""
    from sarob_audit import load
    from sarob_audit.envs.rollout import collect_states
    from sarob_audit.models import resolve_model

    grid = default_grid("Hopper-v5")
    states = collect_states(
        load(resolve_model("hopper-ddpg-plain")), "Hopper-v5", episodes=3, seed=0
    ).states
    inside = np.all((states >= grid.low_array) & (states <= grid.high_array), axis=1)
    assert len(states) >= 1000 and inside.mean() >= 0.995, (len(states), inside.mean())


def test_a_missing_mujoco_extra_is_one_line_naming_the_install_command(monkeypatch):
    def missing(*args, **kwargs):
        raise gymnasium.error.DependencyNotInstalled("No module named 'mujoco'")

    monkeypatch.setattr(gymnasium, "make", missing)
    with pytest.raises(ConfigError) as info:
        make_env("Hopper-v5")
    message = str(info.value)
    assert 'pip install -e ".[mujoco]"' in message and "\n" not in message


@pytest.mark.parametrize("env_id", IDS)
def test_defaults_match_the_environment(env_id):
    d = env_defaults(env_id)
    env = make_env(env_id)
    assert env.observation_space.shape == (len(d.low),)
    assert d.state_labels is None or len(d.state_labels) == len(d.low)
    assert d.bounds_source.strip()
    if isinstance(env.action_space, gymnasium.spaces.Discrete):
        assert d.algorithm == "dqn"
        assert d.action_labels is not None and len(d.action_labels) == env.action_space.n
    else:
        assert d.algorithm in ("ddpg", "sac", "ppo") and d.action_labels is None


@pytest.mark.parametrize("env_id", IDS)
def test_reset_observations_lie_inside_the_grid(env_id):
    grid = default_grid(env_id)
    env = make_env(env_id)
    obs = np.array([env.reset(seed=s)[0] for s in range(20)], dtype=np.float64)
    assert np.all(obs >= grid.low_array) and np.all(obs <= grid.high_array)


@pytest.mark.parametrize("env_id", IDS)
def test_a_finite_observation_space_is_covered_by_the_grid(env_id):
    space = make_env(env_id).observation_space
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        pytest.skip(f"{env_id} has unbounded observation dimensions")
    grid = default_grid(env_id)
    # Compare in the space's dtype: float32(-0.07) lies a hair below the float64 bound -0.07
    # (such a value is clamped into the edge cell, which is what the layer does anyway).
    low, high = grid.low_array.astype(space.dtype), grid.high_array.astype(space.dtype)
    assert np.all(low <= space.low) and np.all(high >= space.high)


def test_cartpole_bounds_cover_random_rollouts():
    grid = default_grid("CartPole-v1")
    env = make_env("CartPole-v1")
    env.action_space.seed(0)
    seen = []
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            seen.append(obs)
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            done = terminated or truncated
    inside = np.all(
        (np.array(seen) >= grid.low_array) & (np.array(seen) <= grid.high_array), axis=1
    )
    assert inside.mean() >= 0.995


def test_granularity_override_scalar_and_per_dimension():
    assert default_grid("Pendulum-v1", granularity=0.5).shape == (4, 4, 32)
    assert default_grid("MountainCar-v0", granularity=[0.1, 0.01]).shape == (18, 14)


def test_granularity_that_does_not_divide_raises_grid_error():
    with pytest.raises(GridError, match="does not divide"):
        default_grid("MountainCar-v0", granularity=[0.07, 0.005])


def test_unknown_environment_names_the_id_and_the_known_ones():
    with pytest.raises(ConfigError) as info:
        make_env("Nope-v0")
    message = str(info.value)
    assert "'Nope-v0'" in message and "MountainCar-v0" in message and "\n" not in message


def test_unknown_environment_suggests_a_close_id():
    with pytest.raises(ConfigError, match="did you mean 'CartPole-v1'"):
        make_env("CartPole-v9")


def test_registered_env_without_defaults_is_made_but_has_no_default_grid():
    assert make_env("Acrobot-v1").observation_space.shape == (6,)
    with pytest.raises(ConfigError, match="no default grid for environment 'Acrobot-v1': pass"):
        default_grid("Acrobot-v1")


def test_bad_make_options_raise_config_error():
    with pytest.raises(ConfigError, match="rejected the options"):
        make_env("sarob_audit/ACC-v0", wheels=4)


def test_our_environments_are_made_through_make_env():
    env = make_env("sarob_audit/ACC-v0", substeps=2)
    assert env.unwrapped.substeps == 2
    assert make_env("sarob_audit/B1-v0").spec.id == "sarob_audit/B1-v0"
