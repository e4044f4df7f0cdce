"""collect_states: shapes, bookkeeping, determinism and errors, with tiny fake policies."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import ActionSpec
from sarob_audit.envs import Rollout, collect_states, default_grid, make_env
from sarob_audit.errors import ConfigError


class PumpPolicy:
    """Mountain Car: push in the direction of the velocity (pumps energy, reaches the flag)."""

    grid = default_grid("MountainCar-v0")
    action = ActionSpec.discrete(3)

    def act(self, states):
        return np.where(np.asarray(states)[:, 1] >= 0, 2, 0).astype(np.int64)


class DampPolicy:
    """B1: ``u = -sign(x2)``, returned as a ``(B, 1)`` float32 array like a real policy."""

    grid = default_grid("sarob_audit/B1-v0")
    action = ActionSpec.continuous([-1.0], [1.0])

    def __init__(self):
        self.calls = 0

    def act(self, states):
        self.calls += 1
        return -np.sign(np.asarray(states)[:, 1:2]).astype(np.float32)


def _replay(policy, env_id, seed, max_steps=None):
    """The same episode by hand, for comparison."""
    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=seed)
    seen, total, done = [], 0.0, False
    while not done and (max_steps is None or len(seen) < max_steps):
        seen.append(np.asarray(obs, dtype=np.float64))
        action = policy.act(seen[-1][None])[0]
        obs, reward, terminated, truncated, _ = env.step(
            int(action) if policy.action.is_discrete else action
        )
        total += reward
        done = terminated or truncated
    return np.array(seen), total


def test_mountain_car_rollout_bookkeeping():
    r = collect_states(PumpPolicy(), "MountainCar-v0", episodes=3, seed=5)
    assert isinstance(r, Rollout) and r.seeds == (5, 6, 7) and r.n_episodes == 3
    assert r.states.dtype == np.float64 and r.states.shape == (r.lengths.sum(), 2)
    assert r.episode.tolist() == np.repeat([0, 1, 2], r.lengths).tolist()
    np.testing.assert_array_equal(r.returns, -r.lengths)  # -1 per step
    assert np.all(r.lengths < 200)  # the pump reaches the flag before the time limit
    for i, seed in enumerate(r.seeds):
        states, total = _replay(PumpPolicy(), "MountainCar-v0", seed)
        np.testing.assert_array_equal(r.episode_states(i), states)
        assert r.returns[i] == total
    assert r.mean_return == pytest.approx(r.returns.mean())


def test_b1_rollout_matches_a_hand_loop_and_passes_continuous_actions():
    policy = DampPolicy()
    r = collect_states(policy, "sarob_audit/B1-v0", episodes=2, seed=0)
    assert policy.calls == r.lengths.sum()  # one act call per step
    for i in range(2):
        states, total = _replay(DampPolicy(), "sarob_audit/B1-v0", i)
        np.testing.assert_array_equal(r.episode_states(i), states)
        assert r.returns[i] == pytest.approx(total)
    np.testing.assert_array_equal(r.returns, -2.0 * r.lengths)  # goal reached, never unsafe


def test_same_seed_same_rollout_different_seed_different_rollout():
    a = collect_states(DampPolicy(), "sarob_audit/B1-v0", episodes=2, seed=3)
    b = collect_states(DampPolicy(), "sarob_audit/B1-v0", episodes=2, seed=3)
    c = collect_states(DampPolicy(), "sarob_audit/B1-v0", episodes=2, seed=4)
    for name in ("states", "episode", "returns", "lengths"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.seeds == b.seeds
    assert not np.array_equal(a.states[0], c.states[0])


def test_max_steps_caps_every_episode():
    r = collect_states(PumpPolicy(), "MountainCar-v0", episodes=2, seed=0, max_steps=7)
    assert r.lengths.tolist() == [7, 7] and r.returns.tolist() == [-7.0, -7.0]
    np.testing.assert_array_equal(
        r.episode_states(1), _replay(PumpPolicy(), "MountainCar-v0", 1, 7)[0]
    )


def test_arrays_are_read_only():
    r = collect_states(PumpPolicy(), "MountainCar-v0", episodes=1, seed=0, max_steps=3)
    with pytest.raises(ValueError):
        r.states[0, 0] = 1.0


def test_first_state_of_each_episode_is_its_seeded_reset():
    r = collect_states(PumpPolicy(), "MountainCar-v0", episodes=3, seed=10, max_steps=2)
    env = make_env("MountainCar-v0")
    for i, seed in enumerate(r.seeds):
        np.testing.assert_array_equal(r.episode_states(i)[0], env.reset(seed=seed)[0])


@pytest.mark.parametrize(("episodes", "max_steps"), [(0, None), (True, None), (2, 0), (2, 1.5)])
def test_bad_counts_raise_config_error(episodes, max_steps):
    with pytest.raises(ConfigError, match="positive integer"):
        collect_states(
            PumpPolicy(), "MountainCar-v0", episodes=episodes, seed=0, max_steps=max_steps
        )


def test_policy_of_the_wrong_dimension_raises_config_error():
    class ThreeD(PumpPolicy):
        grid = Grid([0, 0, 0], [1, 1, 1], 0.5)

    with pytest.raises(ConfigError, match="expects 3-D states but 'MountainCar-v0'"):
        collect_states(ThreeD(), "MountainCar-v0", episodes=1, seed=0)


def test_discrete_policy_on_a_continuous_env_raises_config_error():
    class DiscreteB1(PumpPolicy):
        grid = default_grid("sarob_audit/B1-v0")

    with pytest.raises(ConfigError, match="discrete actions but 'sarob_audit/B1-v0'"):
        collect_states(DiscreteB1(), "sarob_audit/B1-v0", episodes=1, seed=0)


def test_unknown_env_raises_config_error():
    with pytest.raises(ConfigError, match="'Nope-v0'"):
        collect_states(PumpPolicy(), "Nope-v0", episodes=1, seed=0)


class _Recording:
    """An executor that runs units here and records them (a stand-in for a remote backend)."""

    def __init__(self):
        self.units = []

    def map(self, fn, units, *, shared=None, bar=None, sizes=None):
        self.units.append(list(units))
        return [fn(shared, u) for u in reversed(units)][::-1]  # any order, results in order


@pytest.mark.parametrize("block", [1, 2, 3])
def test_blocks_of_episodes_give_the_same_rollout(block):
    whole = collect_states(PumpPolicy(), "MountainCar-v0", episodes=3, seed=4, max_steps=40)
    executor = _Recording()
    parts = collect_states(
        PumpPolicy(),
        "MountainCar-v0",
        episodes=3,
        seed=4,
        max_steps=40,
        executor=executor,
        block=block,
    )
    assert [len(u) for u in executor.units[0]] == [block] * (3 // block) + [3 % block] * (
        3 % block > 0
    )
    np.testing.assert_array_equal(parts.states, whole.states)
    np.testing.assert_array_equal(parts.returns, whole.returns)
    np.testing.assert_array_equal(parts.episode, whole.episode)
    assert parts.seeds == whole.seeds == (4, 5, 6)


def test_block_must_be_positive():
    with pytest.raises(ConfigError, match="block must be a positive number of episodes, got 0"):
        collect_states(PumpPolicy(), "MountainCar-v0", episodes=2, seed=0, block=0)
