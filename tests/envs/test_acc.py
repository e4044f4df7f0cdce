"""ACC: dynamics, safety termination, seeding (registration: test_control_envs)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sarob_audit.envs import ACC_ID
from sarob_audit.envs.acc import (
    OBS_HIGH,
    OBS_LOW,
    AccEnv,
    acc_derivative,
    acc_step,
    is_unsafe,
    observe,
    safe_distance,
)
from sarob_audit.errors import ConfigError

S0 = [100.0, 32.0, 0.0, 10.0, 30.0, 0.0]


def test_one_euler_step_matches_hand_computation():
    env = AccEnv(substeps=1)
    env.reset(options={"state": S0})
    obs, reward, terminated, truncated, info = env.step(np.array([0.5]))  # a_ego = 1.5
    # h = 0.1: x += h v, v += h g, g += h (-2 g + 2 a - 1e-4 v^2)
    expected = [103.2, 32.0, 0.1 * (-4.0 - 0.1024), 13.0, 30.0, 0.1 * (3.0 - 0.09)]
    np.testing.assert_allclose(env.state, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(obs, [30.0, 90.2, 2.0], rtol=0, atol=1e-12)
    # D_goal = 10 + 1.4 * 30 + 10 = 62; |90.2 - 62| / 50 = 0.564; effort 0.1 * 0.25
    assert reward == pytest.approx(-0.564 - 0.025, abs=1e-12)
    assert (terminated, truncated, info["unsafe"]) == (False, False, False)
    assert info["safety_margin"] == pytest.approx(90.2 - 52.0)


def test_substeps_converge_to_the_exact_flow():
    s0 = np.array([100.0, 32.0, -1.0, 10.0, 30.0, 0.5])
    exact = solve_ivp(
        lambda t, y: acc_derivative(y, 3.0), (0.0, 0.1), s0, rtol=1e-12, atol=1e-12
    ).y[:, -1]
    err_1 = np.abs(acc_step(s0, 3.0, substeps=1) - exact).max()
    err_10 = np.abs(acc_step(s0, 3.0) - exact).max()
    assert err_10 < 5e-3 and err_10 < err_1 / 8


def test_unsafe_step_terminates_with_the_big_penalty():
    gap = safe_distance(30.0)  # exactly safe now, closing at 10 m/s
    env = AccEnv()
    env.reset(options={"state": [10.0 + gap, 20.0, 0.0, 10.0, 30.0, 0.0]})
    _, reward, terminated, truncated, info = env.step(np.array([0.0]))
    assert (reward, terminated, truncated, info["unsafe"]) == (-100.0, True, False, True)
    assert info["safety_margin"] < 0


def test_safety_boundary_is_inclusive():
    at = np.array([10.0 + safe_distance(30.0), 30.0, 0.0, 10.0, 30.0, 0.0])
    below = at.copy()
    below[0] = np.nextafter(at[0], 0.0)
    assert not is_unsafe(at) and is_unsafe(below)


def test_seeded_reset_is_deterministic_and_inside_the_initial_set():
    a, b = AccEnv(), AccEnv()
    first, states = [], []
    for seed in range(5):
        first.append(a.reset(seed=seed)[0])
        states.append(a.state)
    again = [b.reset(seed=seed)[0] for seed in range(5)]
    np.testing.assert_array_equal(first, again)
    assert len({tuple(o) for o in first}) == 5
    s = np.array(states)
    assert np.all(s >= [90, 32, 0, 10, 30, 0]) and np.all(s <= [110, 32.2, 0, 11, 30.2, 0])


def test_seeded_episodes_are_deterministic():
    def episode(seed):
        env = gymnasium.make(ACC_ID)
        obs, _ = env.reset(seed=seed)
        trace, done = [obs], False
        while not done:
            u = np.array([np.clip((obs[1] - 20 - 1.4 * obs[0]) / 10 + obs[2] / 2, -1, 1)])
            obs, _, terminated, truncated, _ = env.step(u)
            trace.append(obs)
            done = terminated or truncated
        return np.array(trace)

    np.testing.assert_array_equal(episode(7), episode(7))
    assert len(episode(7)) == 51  # a safe controller lasts the 50-step horizon


@pytest.mark.parametrize("policy", ["brake", "coast", "random"])
def test_reachable_states_stay_inside_the_observation_bounds(policy):
    rng = np.random.default_rng(0)
    actions = {"brake": lambda: -1.0, "coast": lambda: 0.0, "random": lambda: rng.choice([-1, 1])}
    env = AccEnv()
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(50):
            raw = observe(env.state)
            assert np.all(raw >= OBS_LOW) and np.all(raw <= OBS_HIGH)
            if env.step(np.array([actions[policy]()]))[2]:
                break


def test_bad_arguments_raise_config_error():
    with pytest.raises(ConfigError, match="substeps"):
        AccEnv(substeps=0)
    with pytest.raises(ConfigError, match="six finite numbers"):
        AccEnv().reset(options={"state": [1.0, 2.0]})
    env = AccEnv()
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="one finite action"):
        env.step(np.array([np.inf]))
