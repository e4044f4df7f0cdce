"""What B1 and ACC share: registration with their horizons and the gymnasium API checker."""

from __future__ import annotations

import warnings

import gymnasium
import pytest
from gymnasium.utils.env_checker import check_env

from sarob_audit.envs import ACC_ID, B1_ID
from sarob_audit.envs.acc import AccEnv
from sarob_audit.envs.b1 import B1Env

ENVS = [(B1_ID, B1Env, 100), (ACC_ID, AccEnv, 50)]


@pytest.mark.parametrize(("env_id", "cls", "horizon"), ENVS)
def test_registered_with_its_horizon(env_id, cls, horizon):
    env = gymnasium.make(env_id)
    assert isinstance(env.unwrapped, cls)
    assert env.spec.max_episode_steps == horizon


@pytest.mark.parametrize(("env_id", "cls", "horizon"), ENVS)
def test_passes_gymnasium_env_checker_without_warnings(env_id, cls, horizon):
    env = gymnasium.make(env_id).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
