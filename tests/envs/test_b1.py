"""B1: one-step dynamics, clipping, termination, seeding (registration: test_control_envs)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from sarob_audit.envs import B1_ID
from sarob_audit.envs.b1 import B1Env, b1_step, in_goal, is_unsafe
from sarob_audit.errors import ConfigError


def _start(state) -> B1Env:
    env = B1Env()
    env.reset(options={"state": state})
    return env


def test_one_step_matches_hand_computation():
    env = _start([0.85, 0.55])
    obs, reward, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
    # x1' = 0.85 + 0.2 * 0.55;  x2' = 0.55 + 0.2 * (0.5 * 0.55**2 - 0.85)
    np.testing.assert_allclose(obs, [0.96, 0.41025], rtol=0, atol=1e-12)
    assert (reward, terminated, truncated) == (-2.0, False, False)
    assert info["unsafe"] is False and info["goal"] is False


def test_actions_outside_the_box_are_clipped():
    clipped = _start([0.5, -0.4]).step(np.array([1.0]))[0]
    beyond = _start([0.5, -0.4]).step(np.array([7.0]))[0]
    np.testing.assert_array_equal(clipped, beyond)
    np.testing.assert_array_equal(clipped, b1_step(np.array([0.5, -0.4]), 1.0))


def test_unsafe_step_terminates_with_the_big_penalty():
    env = _start([1.45, 0.5])  # x1' = 1.45 + 0.1 = 1.55 > 1.5
    _, reward, terminated, truncated, info = env.step(np.array([0.0]))
    assert (reward, terminated, truncated, info["unsafe"]) == (-600.0, True, False, True)


def test_reaching_the_goal_terminates_at_the_step_cost():
    env = _start([0.1, 0.2])  # -> (0.14, 0.18), inside the goal box
    _, reward, terminated, _, info = env.step(np.array([0.0]))
    assert (reward, terminated, info["goal"], info["unsafe"]) == (-2.0, True, True, False)


def test_observation_is_clipped_but_state_is_not():
    env = _start([1.9, 1.0])
    obs, *_ = env.step(np.array([0.0]))
    assert obs[0] == 2.0 and env.state[0] == pytest.approx(2.1)
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize(
    ("state", "unsafe", "goal"),
    [
        ([1.5, -1.5], False, False),
        ([np.nextafter(1.5, 2), 0.0], True, False),
        ([0.0, 0.05], False, True),
        ([0.2, 0.3], False, True),
        ([0.2, 0.31], False, False),
    ],
)
def test_safety_and_goal_boundaries(state, unsafe, goal):
    assert is_unsafe(np.array(state)) is unsafe
    assert in_goal(np.array(state)) is goal


def test_seeded_reset_is_deterministic_and_inside_the_initial_set():
    a, b = B1Env(), B1Env()
    first = [a.reset(seed=s)[0] for s in range(5)]
    again = [b.reset(seed=s)[0] for s in range(5)]
    np.testing.assert_array_equal(first, again)
    assert len({tuple(o) for o in first}) == 5
    arr = np.array(first)
    assert np.all(arr >= [0.8, 0.5]) and np.all(arr <= [0.9, 0.6])


def test_damping_controller_reaches_the_goal_within_the_horizon():
    env = gymnasium.make(B1_ID)
    obs, _ = env.reset(seed=0)
    steps, done = 0, False
    while not done:
        obs, _, terminated, truncated, info = env.step(np.array([-np.sign(obs[1])]))
        steps, done = steps + 1, terminated or truncated
    assert info["goal"] and 40 < steps < 100


@pytest.mark.parametrize("action", [np.array([np.nan]), np.array([0.1, 0.2])])
def test_bad_actions_raise_config_error(action):
    with pytest.raises(ConfigError, match="B1 expects one finite action"):
        _start([0.85, 0.55]).step(action)


def test_bad_reset_state_raises_config_error():
    with pytest.raises(ConfigError, match="two finite numbers"):
        B1Env().reset(options={"state": [1.0, 2.0, 3.0]})
