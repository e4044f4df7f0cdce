"""Exploring starts (DDPG, SAC and the train option): training episodes that begin anywhere in
the observation box."""

from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from sarob_audit import load
from sarob_audit.cli.app import app
from sarob_audit.core.checkpoint import policy_sha256
from sarob_audit.envs.defaults import make_env
from sarob_audit.errors import ConfigError
from sarob_audit.train.common import exploring_start
from sarob_audit.train.ddpg import DDPGConfig, train
from sarob_audit.train.sac import SACConfig
from sarob_audit.train.sac import train as train_sac

SHORT = DDPGConfig(
    env_id="sarob_audit/B1-v0",
    steps=200,
    learning_starts=60,
    batch_size=32,
    log_every=100,
    action_tau=0.05,
)


def test_start_is_drawn_in_the_observation_box():
    env = make_env("sarob_audit/B1-v0")
    starts = np.array([exploring_start(env, np.random.default_rng(i)) for i in range(50)])
    assert (np.abs(starts) <= 2.0).all()
    assert not ((starts[:, 0] >= 0.8) & (starts[:, 0] <= 0.9)).all()  # not the initial set
    assert np.allclose(env.unwrapped.state, starts[-1])
    again = exploring_start(env, np.random.default_rng(49))
    assert np.array_equal(again, starts[-1])


def test_environment_that_ignores_the_state_is_refused():
    with pytest.raises(ConfigError, match="exploring starts need an environment"):
        exploring_start(make_env("Pendulum-v1"), np.random.default_rng(0))


def test_share_changes_training_and_zero_keeps_it():
    base = policy_sha256(train(SHORT, seed=1).policy)
    assert policy_sha256(train(replace(SHORT, exploring_starts=0.0), seed=1).policy) == base
    assert policy_sha256(train(replace(SHORT, exploring_starts=1.0), seed=1).policy) != base


def test_share_outside_zero_one_is_refused():
    with pytest.raises(ConfigError, match="exploring starts"):
        replace(SHORT, exploring_starts=1.5).validate()


def test_sac_takes_the_same_option():
    short = SACConfig(
        env_id="sarob_audit/B1-v0", steps=200, learning_starts=60, batch_size=32, log_every=100
    )
    base = policy_sha256(train_sac(short, seed=1).policy)
    assert policy_sha256(train_sac(replace(short, exploring_starts=1.0), seed=1).policy) != base
    with pytest.raises(ConfigError, match="exploring starts"):
        replace(short, exploring_starts=-0.1).validate()


def test_cli_records_the_option(tmp_path):
    out = tmp_path / "b1.pt"
    result = CliRunner().invoke(
        app,
        [
            "train",
            "--env",
            "sarob_audit/B1-v0",
            "--algo",
            "ddpg",
            "--exploring-starts",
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
    info = load(out).info
    assert "--exploring-starts 0.5 --steps 200" in info["command"]
    assert info["config"]["exploring_starts"] == 0.5


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--env", "MountainCar-v0", "--algo", "dqn", "--exploring-starts", "0.5"],
            "applies to ddpg and sac",
        ),
        (
            ["--env", "sarob_audit/B1-v0", "--algo", "ddpg", "--exploring-starts", "2"],
            "exploring starts must be",
        ),
        (
            ["--env", "Pendulum-v1", "--algo", "sac", "--exploring-starts", "0.5"],
            "exploring starts need an environment",
        ),
    ],
)
def test_cli_bad_option_is_one_line(tmp_path, args, message):
    result = CliRunner().invoke(app, ["train", *args, "--out", str(tmp_path / "m.pt"), "-q"])
    assert result.exit_code == 3, result.output
    assert message in result.output and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1, result.output
    assert not (tmp_path / "m.pt").exists()
    assert message in result.output and len(result.output.strip().splitlines()) == 1
