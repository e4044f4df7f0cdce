"""AbstractionWrapper: observations equal the abstraction layer's output, on boundaries too."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from integrations.probe_states import boundary_states

from sarob_audit import Grid
from sarob_audit.core.layer import AbstractionLayer
from sarob_audit.envs.defaults import default_grid
from sarob_audit.errors import ConfigError, GridError, StateError
from sarob_audit.integrations import AbstractionWrapper, abstract_observation_bounds, resolve_grid


def layer_output(grid: Grid, states: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return AbstractionLayer(grid)(torch.as_tensor(states, dtype=torch.float64)).numpy()


@pytest.mark.parametrize("env_id", ["MountainCar-v0", "CartPole-v1", "Pendulum-v1"])
def test_wrapped_observation_is_the_layer_output(env_id):
    env = AbstractionWrapper(gymnasium.make(env_id))
    grid = default_grid(env_id)
    rng = np.random.default_rng(0)
    states = boundary_states(grid, rng, 300)
    wrapped = np.stack([env.observation(s) for s in states])
    assert wrapped.dtype == np.float32 and wrapped.shape == (300, 2 * grid.n)
    assert np.array_equal(wrapped, layer_output(grid, states))
    assert np.array_equal(wrapped, grid.features(grid.cell_index(states)))
    assert all(env.observation_space.contains(w) for w in wrapped)


def test_one_ulp_below_an_edge_is_the_cell_below():
    grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    env = AbstractionWrapper(gymnasium.make("MountainCar-v0"), grid=grid)
    edge = grid.edges[0][7]  # -0.5 up to float64 rounding of -1.2 + 7 * 0.1
    at = env.observation(np.array([edge, 0.0]))
    below = env.observation(np.array([np.nextafter(edge, -np.inf), 0.0]))
    assert at[0] == np.float32(edge) and at[2] == np.float32(grid.edges[0][8])
    assert below[0] == np.float32(grid.edges[0][6]) and below[2] == np.float32(edge)


def test_grid_of_the_wrong_dimension_is_refused():
    with pytest.raises(ConfigError, match="grid has 1 dimensions but the observations have 2"):
        AbstractionWrapper(gymnasium.make("MountainCar-v0"), grid=Grid([0.0], [1.0], 0.1))


def test_episodes_see_abstract_observations():
    env = AbstractionWrapper(gymnasium.make("MountainCar-v0"))
    raw = gymnasium.make("MountainCar-v0")
    obs, _ = env.reset(seed=3)
    raw_obs, _ = raw.reset(seed=3)
    for _ in range(20):
        assert np.array_equal(obs, env.grid.features(env.grid.cell_index(raw_obs))[0])
        obs, *_ = env.step(2)
        raw_obs, *_ = raw.step(2)


def test_observation_space_is_the_tightest_box_of_the_features():
    grid = Grid([-1.0, 0.0], [1.0, 3.0], [0.5, 1.0])
    low, high = abstract_observation_bounds(grid)
    assert low.tolist() == [-1.0, 0.0, -0.5, 1.0] and high.tolist() == [0.5, 2.0, 1.0, 3.0]
    idx = grid.unravel(np.arange(grid.n_cells))
    feats = grid.features(idx)
    assert np.array_equal(feats.min(axis=0), low) and np.array_equal(feats.max(axis=0), high)


@pytest.mark.parametrize("env_id", ["MountainCar-v0", "CartPole-v1", "MountainCarContinuous-v0"])
def test_gymnasium_env_checker_passes(env_id):
    env = AbstractionWrapper(gymnasium.make(env_id))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker warns that the env is wrapped: it is
        check_env(env, skip_render_check=True)


def test_the_env_can_be_rebuilt_from_its_spec():
    grid = default_grid("MountainCar-v0", granularity=[0.1, 0.01])
    env = AbstractionWrapper(gymnasium.make("MountainCar-v0"), grid=grid)
    again = env.spec.make()
    assert isinstance(again, AbstractionWrapper) and again.grid == grid


def test_bad_inputs_are_refused():
    with pytest.raises(ConfigError, match="1-D Box observation space"):
        AbstractionWrapper(gymnasium.make("FrozenLake-v1"))
    with pytest.raises(ConfigError, match="no default grid for environment 'Acrobot-v1'"):
        AbstractionWrapper(gymnasium.make("Acrobot-v1"))
    env = AbstractionWrapper(gymnasium.make("MountainCar-v0"))
    with pytest.raises(StateError, match="non-finite"):
        env.observation(np.array([np.nan, 0.0]))


def test_resolve_grid_overrides_parts_of_the_default():
    assert resolve_grid("MountainCar-v0") == default_grid("MountainCar-v0")
    assert resolve_grid("CartPole-v1", 0.03, [-0.21] * 4, [0.21] * 4).shape == (14,) * 4
    g = resolve_grid("MountainCar-v0", [0.1, 0.01])
    assert g.shape == (18, 14)
    g = resolve_grid("MountainCar-v0", low=[-1.0, -0.07])
    assert g.low == (-1.0, -0.07) and g.granularity == (0.05, 0.005)
    full = resolve_grid("Acrobot-v1", 0.5, [-1] * 6, [1] * 6)
    assert full.shape == (4,) * 6
    with pytest.raises(ConfigError, match="no default grid"):
        resolve_grid("Acrobot-v1", 0.5)
    with pytest.raises(GridError, match="does not divide"):
        resolve_grid("MountainCar-v0", [0.07, 0.01])
