"""--weights std: the state std a checkpoint records, resolved into the threat model's weights,
recorded by training (from its rollouts) and by import (from seeded rollouts)."""

import numpy as np
import pytest
from typer.testing import CliRunner

from sarob_audit import AbstractPolicy, Grid, load, save
from sarob_audit.certify import certify
from sarob_audit.cli.app import app
from sarob_audit.core.threat import ThreatModel, Weights, WeightsKind, recorded_std
from sarob_audit.errors import ConfigError
from sarob_audit.train.common import StateStats

runner = CliRunner()


def _policy(std=None):
    grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    policy = AbstractPolicy.mlp(grid, (16,), 3, env_id="MountainCar-v0", seed=0)
    policy.info = {} if std is None else {"state_std": {"values": std, "states": 10}}
    return policy


def test_std_weights_resolve_from_the_recorded_std_and_say_their_units():
    policy = _policy([0.3, 0.02])
    tm = ThreatModel.for_policy(policy, "inf", "std")
    assert tm.weights == (0.3, 0.02) and tm.weights_kind is WeightsKind.STD
    assert "in units of each dimension's state std (SA-DDPG's convention)" in tm.units
    assert ThreatModel.from_document(tm.to_document()) == tm
    # certificates in std units are those of the same numbers given as custom weights
    states = np.array([[-0.45, 0.013], [0.1, -0.004]])
    custom = certify(policy, states, ThreatModel.for_policy(policy, "inf", [0.3, 0.02]))
    np.testing.assert_array_equal(certify(policy, states, tm).radius, custom.radius)
    unit = certify(policy, states, ThreatModel.for_policy(policy, "inf")).radius
    assert np.all(certify(policy, states, tm).radius >= unit / 0.3 - 1e-12)  # w <= 0.3


def test_a_checkpoint_without_a_recorded_std_is_a_one_line_error_naming_how_to_record_it():
    with pytest.raises(ConfigError) as info:
        ThreatModel.for_policy(_policy(), "inf", "std")
    message = str(info.value)
    assert "records no state std" in message and "sarob-audit train" in message
    assert "sarob-audit import" in message and "\n" not in message
    with pytest.raises(ConfigError, match="records its state std"):
        ThreatModel.build(_policy().grid, "inf", "std")  # no policy to read it from
    assert recorded_std(_policy()) is None
    assert Weights.parse("STD").kind is WeightsKind.STD


def test_the_certify_command_takes_weights_std(tmp_path):
    save(_policy([0.3, 0.02]), tmp_path / "with.pt")
    save(_policy(), tmp_path / "without.pt")
    np.save(tmp_path / "s.npy", np.array([[-0.45, 0.013]]))
    ok = runner.invoke(
        app,
        [
            "certify",
            str(tmp_path / "with.pt"),
            "--states",
            str(tmp_path / "s.npy"),
            "--weights",
            "std",
        ],
    )
    assert ok.exit_code == 0 and "std" in ok.stdout, ok.output
    bad = runner.invoke(
        app,
        [
            "certify",
            str(tmp_path / "without.pt"),
            "--states",
            str(tmp_path / "s.npy"),
            "--weights",
            "std",
        ],
    )
    assert bad.exit_code != 0 and "records no state std" in bad.output
    assert "Traceback" not in bad.output


def test_state_stats_merge_blocks_like_numpy():
    rng = np.random.default_rng(0)
    x = rng.normal([1.0, -3.0, 100.0], [0.5, 2.0, 1e-3], size=(257, 3))
    stats = StateStats(3)
    for lo, hi in ((0, 1), (1, 50), (50, 200), (200, 257)):
        stats.add(x[lo:hi] if hi - lo > 1 else x[lo])
    assert stats.count == 257
    np.testing.assert_allclose(stats.std(), x.std(axis=0), rtol=1e-10)
    assert StateStats(2).std() is None


def test_training_records_the_std_of_every_state_it_visited(tmp_path):
    from sarob_audit.train.ddpg import DDPGConfig, train
    from sarob_audit.train.provenance import provenance

    config = DDPGConfig(env_id="Pendulum-v1", steps=150, learning_starts=50, batch_size=16)
    result = train(config, seed=0)
    assert result.state_count == 150  # every state acted on, resets included
    info = provenance(command="test", config=config, result=result)
    assert info["state_std"]["values"] == list(result.state_std)
    policy = result.policy
    policy.info = info
    back = load(save(policy, tmp_path / "p.pt"))
    assert ThreatModel.for_policy(back, "inf", "std").weights == result.state_std
    # the stds are those of the states the training episodes visited: Pendulum's speeds vary
    # more than its cos and sin
    assert result.state_std[2] > max(result.state_std[:2])


def test_import_records_the_std_of_seeded_rollouts():
    from sarob_audit.envs.rollout import collect_states
    from sarob_audit.integrations.common import record_state_std

    policy = _policy()
    entry = record_state_std(policy, "MountainCar-v0", episodes=2, seed=3)
    states = collect_states(policy, "MountainCar-v0", episodes=2, seed=3).states
    np.testing.assert_allclose(entry["values"], np.std(states, axis=0))
    assert entry["states"] == len(states) and "seeds 3-4" in entry["source"]
    assert record_state_std(policy, "MountainCar-v0", episodes=0) is None


def test_train_refuses_weights_std_for_the_robust_term_in_one_line(tmp_path):
    result = runner.invoke(
        app,
        [
            "train",
            "--env",
            "Pendulum-v1",
            "--algo",
            "ddpg",
            "--robust-k",
            "0.5",
            "--target-radius",
            "0.1",
            "--weights",
            "std",
            "--steps",
            "10",
            "--out",
            str(tmp_path / "p.pt"),
        ],
    )
    assert result.exit_code != 0 and "--weights std needs the state std" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "p.pt").exists()
