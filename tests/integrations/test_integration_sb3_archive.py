"""The sb3 import on hand-built archives: exact networks, provenance, and every refusal.

These tests need no stable-baselines3: the archives follow the layout ``model.save()`` writes
(see ``sb3_layout``), with weights chosen here and checked against a numpy forward pass.
"""

from __future__ import annotations

import hashlib
import io
import pickle

import gymnasium
import numpy as np
import pytest
import torch
from integrations.probe_states import boundary_states
from integrations.sb3_layout import (
    FileMaker,
    base_data,
    dqn_tensors,
    numpy_mlp,
    pickled_entry,
    ppo_tensors,
    torch_bytes,
    write_zip,
)
from typer.testing import CliRunner

from sarob_audit import load
from sarob_audit.cli.app import app
from sarob_audit.envs.defaults import default_grid
from sarob_audit.errors import CheckpointError, ConfigError
from sarob_audit.integrations import AbstractionWrapper, import_sb3, read_archive

MC = "MountainCar-v0"
GRID = default_grid(MC)
runner = CliRunner()


def relu(h):
    return np.maximum(h, 0.0)


def features(states):
    return GRID.features(GRID.cell_index(states))


def layers_of(tensors, prefix, last=None):
    out = []
    i = 0
    while f"{prefix}{i}.weight" in tensors:
        out.append((tensors[f"{prefix}{i}.weight"], tensors[f"{prefix}{i}.bias"]))
        i += 2
    if last:
        out.append((tensors[f"{last}weight"], tensors[f"{last}bias"]))
    return out


def states(seed=0):
    return boundary_states(GRID, np.random.default_rng(seed), 400)


def run(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


def refused(path, match, env_id=MC, error=ConfigError, grid=None):
    with pytest.raises(error, match=match) as info:
        import_sb3(path, env_id, grid)
    assert "\n" not in str(info.value)


# ------------------------------------------------------------------------ exact networks
def test_dqn_network_is_imported_exactly(sb3_zip):
    tensors = dqn_tensors([4, 8, 8, 3], seed=7)
    path = sb3_zip(base_data("DQN", GRID), tensors)
    policy = import_sb3(path, MC)
    s = states()
    q = numpy_mlp(layers_of(tensors, "q_net.q_net."), features(s), relu)
    np.testing.assert_allclose(policy.q_values(s), q, rtol=1e-5, atol=1e-5)
    assert np.array_equal(policy.act(s), q.argmax(axis=1))
    assert len(np.unique(q.argmax(axis=1))) == 3
    assert policy.arch == {"type": "mlp", "sizes": [4, 8, 8, 3], "activation": "relu"}
    assert policy.action.labels == ("left", "none", "right")
    assert policy.info["sb3_settings"] == {
        "num_timesteps": 100,
        "seed": 0,
        "learning_rate": 0.001,
        "gamma": 0.99,
    }
    assert policy.info["observation_bounds"].startswith("match")
    assert policy.info["source_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


def test_ppo_activation_from_readable_copy_of_pickled_kwargs(sb3_zip):
    kwargs = pickled_entry(
        "<class 'dict'>",
        pickle.dumps(None),
        net_arch={"pi": [8, 6], "vf": [8, 6]},
        activation_fn="<class 'torch.nn.modules.activation.ELU'>",
    )
    tensors = ppo_tensors([4, 8, 6, 3], seed=2)
    policy = import_sb3(sb3_zip(base_data("PPO", GRID, policy_kwargs=kwargs), tensors), MC)
    s = states(1)
    logits = numpy_mlp(
        layers_of(tensors, "mlp_extractor.policy_net.", last="action_net."),
        features(s),
        lambda h: np.where(h > 0, h, np.expm1(h)),
    )
    assert np.array_equal(policy.act(s), logits.argmax(axis=1))
    assert policy.arch["activation"] == "elu" and policy.arch["sizes"] == [4, 8, 6, 3]
    assert (
        policy.info["activation_source"] == "sb3's readable copy of policy_kwargs['activation_fn']"
    )


def test_ppo_without_policy_layers(sb3_zip):
    tensors = ppo_tensors([4, 3], seed=3)  # net_arch=[]: action_net reads the observations
    policy = import_sb3(sb3_zip(base_data("PPO", GRID), tensors), MC)
    s = states(2)
    logits = numpy_mlp(
        layers_of(tensors, "mlp_extractor.policy_net.", last="action_net."), features(s), np.tanh
    )
    assert policy.arch["sizes"] == [4, 3] and np.array_equal(policy.act(s), logits.argmax(axis=1))


def test_activation_only_pickled_is_assumed_and_said(sb3_zip, tmp_path):
    kwargs = pickled_entry("<class 'dict'>", pickle.dumps(None))
    path = sb3_zip(base_data("PPO", GRID, policy_kwargs=kwargs), ppo_tensors([4, 8, 3]))
    result = run("import", "sb3", path, "--env", MC, "--out", tmp_path / "m.pt")
    assert result.exit_code == 0, result.output
    info = load(tmp_path / "m.pt").info
    assert info["activation"] == "tanh"
    assert info["activation_source"].startswith("assumed to be the PPO default")
    assert "note: activation assumed" in result.stderr


def test_squashed_continuous_ppo(sb3_zip):
    kwargs = {"squash_output": True, "net_arch": [8]}
    data = base_data("PPO", GRID, "Box", policy_kwargs=kwargs)
    data["use_sde"] = True
    tensors = ppo_tensors([4, 8, 1], seed=4, log_std=8)
    policy = import_sb3(sb3_zip(data, tensors), "MountainCarContinuous-v0")
    s = states(3)
    mean = numpy_mlp(
        layers_of(tensors, "mlp_extractor.policy_net.", last="action_net."), features(s), np.tanh
    )
    want = -1.0 + (np.tanh(mean) + 1.0) / 2.0 * 2.0
    np.testing.assert_allclose(policy.act(s), want, atol=1e-5)
    assert not policy.action.is_discrete and policy.action.high == (1.0,)


# --------------------------------------------------------------------------- never unpickled
def test_serialized_fields_are_never_decoded(sb3_zip, tmp_path, monkeypatch):
    marker, live = tmp_path / "unpickled", tmp_path / "live"
    payload = pickle.dumps(FileMaker(marker))
    pickle.loads(pickle.dumps(FileMaker(live)))
    assert live.exists(), "the payload must be live for this test to mean anything"

    def forbidden(*args, **kwargs):
        raise AssertionError("pickle.loads was called")

    monkeypatch.setattr(pickle, "loads", forbidden)
    data = base_data("DQN", GRID, payload=payload)
    data["policy_kwargs"] = pickled_entry("<class 'dict'>", payload, net_arch=[8])
    data["lr_schedule"] = pickled_entry("<class 'FloatSchedule'>", payload)
    path = sb3_zip(data, dqn_tensors([4, 8, 3]))
    result = run("import", "sb3", path, "--env", MC, "--out", tmp_path / "m.pt")
    assert result.exit_code == 0, result.output
    assert not marker.exists()
    assert load(tmp_path / "m.pt").arch["sizes"] == [4, 8, 3]


def test_policy_pth_with_a_pickled_object_is_refused(tmp_path):
    marker, live = tmp_path / "unpickled", tmp_path / "live"
    tensors = dqn_tensors([4, 3])
    evil = torch_bytes({**tensors, "q_net.extra": FileMaker(marker)})
    torch.load(io.BytesIO(torch_bytes({"x": FileMaker(live)})), weights_only=False)
    assert live.exists(), "the payload must be live for this test to mean anything"
    path = write_zip(tmp_path / "evil.zip", base_data("DQN", GRID), evil)
    result = run("import", "sb3", path, "--env", MC, "--out", tmp_path / "m.pt")
    assert result.exit_code == 3
    assert "policy.pth holds pickled Python objects (exec)" in result.output
    assert "never unpickles" in result.output and len(result.output.strip().splitlines()) == 1
    assert not marker.exists() and not (tmp_path / "m.pt").exists()


# ---------------------------------------------------------------------------------- refusals
def test_unreadable_archives(tmp_path, sb3_zip):
    (tmp_path / "plain.zip").write_bytes(b"not a zip")
    refused(tmp_path / "plain.zip", "is not a zip archive", error=CheckpointError)
    refused(tmp_path / "absent.zip", "stable-baselines3 model not found", error=CheckpointError)
    no_pth = write_zip(tmp_path / "a.zip", base_data("DQN", GRID), None)
    refused(no_pth, "has no 'policy.pth' entry", error=CheckpointError)
    no_data = write_zip(tmp_path / "b.zip", None, torch_bytes(dqn_tensors([4, 3])))
    refused(no_data, "has no 'data' entry", error=CheckpointError)
    bad_json = write_zip(tmp_path / "c.zip", b"{nope", torch_bytes(dqn_tensors([4, 3])))
    refused(bad_json, "'data' entry is not JSON", error=CheckpointError)
    bad_pth = write_zip(tmp_path / "d.zip", base_data("DQN", GRID), b"garbage")
    refused(bad_pth, "policy.pth is not a readable torch file", error=CheckpointError)
    listed = write_zip(tmp_path / "e.zip", base_data("DQN", GRID), torch_bytes([1, 2]))
    refused(listed, "not a state dict of named tensors", error=CheckpointError)


def test_unsupported_models(sb3_zip):
    data = base_data("DQN", GRID)
    cnn = {**dqn_tensors([4, 3]), "q_net.features_extractor.cnn.0.weight": torch.zeros(2, 2)}
    refused(sb3_zip(data, cnn, "cnn.zip"), "features extractor with weights .* not CNN")
    odd = {**dqn_tensors([4, 3]), "q_net.q_net.0.running_mean": torch.zeros(3)}
    refused(sb3_zip(data, odd, "odd.zip"), "unexpected tensor 'q_net.q_net.0.running_mean'")
    gap = {k.replace("q_net.2.", "q_net.3."): v for k, v in dqn_tensors([4, 5, 3]).items()}
    refused(sb3_zip(data, gap, "gap.zip"), r"has layers at \[0, 3\]")
    sac = {"actor.mu.weight": torch.zeros(1, 4), "critic.qf0.0.weight": torch.zeros(1, 5)}
    refused(sb3_zip(data, sac, "sac.zip"), "SAC, TD3 or DDPG")
    a2c = base_data("PPO", GRID)
    del a2c["clip_range"]
    refused(sb3_zip(a2c, ppo_tensors([4, 3]), "a2c.zip"), r"A2C\?\): only DQN and PPO")
    contrib = base_data("PPO", GRID)
    contrib["policy_class"]["__module__"] = "sb3_contrib.common.maskable.policies"
    refused(sb3_zip(contrib, ppo_tensors([4, 3]), "m.zip"), "comes from 'sb3_contrib")
    nan = dqn_tensors([4, 3])
    nan["q_net.q_net.0.bias"][0] = float("nan")
    refused(sb3_zip(data, nan, "nan.zip"), "is not finite floating point", error=CheckpointError)
    ext = base_data(
        "DQN",
        GRID,
        policy_kwargs=pickled_entry(
            "<class 'dict'>", b"", features_extractor_class="<class 'my.Scaler'>"
        ),
    )
    refused(
        sb3_zip(ext, dqn_tensors([4, 3]), "ext.zip"),
        "features extractor .*my.Scaler.* is not supported",
    )


def test_settings_that_do_not_match(sb3_zip):
    leaky = pickled_entry(
        "<class 'dict'>", b"", activation_fn="<class 'torch.nn.modules.activation.LeakyReLU'>"
    )
    path = sb3_zip(base_data("DQN", GRID, policy_kwargs=leaky), dqn_tensors([4, 8, 3]), "leaky.zip")
    refused(path, "activation_fn .*LeakyReLU.* is not supported: use one of nn.ReLU")
    path = sb3_zip(
        base_data("DQN", GRID, policy_kwargs={"net_arch": [16]}), dqn_tensors([4, 8, 3]), "arch.zip"
    )
    refused(
        path, r"net_arch is \[16\] but the tensors have hidden widths \[8\]", error=CheckpointError
    )
    path = sb3_zip(base_data("DQN", GRID), dqn_tensors([4, 8, 2]), "two.zip")
    refused(path, "the network has 2 outputs but the action space Discrete\\(3\\) needs 3")
    refused(
        path,
        "acts in a Discrete action space but the environment's is Box",
        env_id="MountainCarContinuous-v0",
    )
    path = sb3_zip(base_data("DQN", GRID), dqn_tensors([6, 3]), "six.zip")
    refused(path, "takes 6 inputs but the grid's abstraction layer gives 2n = 4")
    box = base_data("PPO", GRID, "Box")
    path = sb3_zip(box, ppo_tensors([4, 8, 1], log_std=1), "box.zip")
    refused(path, "clipped to the action bounds", env_id="MountainCarContinuous-v0")


def test_grid_must_be_the_one_of_training(sb3_zip, tmp_path):
    path = sb3_zip(base_data("DQN", GRID), dqn_tensors([4, 8, 3]))
    other = default_grid(MC, granularity=[0.1, 0.01])
    refused(
        path,
        r"observation 0 \(the lower bound of grid dimension 0\) is declared at most 0.55, "
        r"between this grid's largest value there 0.5 and its bound 0.6: the wrapper of training "
        r"had cells of width 0.05 there, this grid 0.1: pass the grid of training \(--granularity",
        grid=other,
    )
    result = run(
        "import", "sb3", path, "--env", MC, "--granularity", "0.1,0.01", "--out", tmp_path / "m.pt"
    )
    assert result.exit_code == 3 and "--granularity" in result.output
    unrecorded = base_data("DQN", other)
    unrecorded["observation_space"] = pickled_entry("<class 'gymnasium.spaces.box.Box'>", b"")
    path = sb3_zip(unrecorded, dqn_tensors([4, 8, 3]), "u.zip")
    result = run(
        "import", "sb3", path, "--env", MC, "--granularity", "0.1,0.01", "--out", tmp_path / "m.pt"
    )
    assert result.exit_code == 0, result.output
    assert "observation bounds not checked" in result.stderr
    assert load(tmp_path / "m.pt").grid == other


def test_cli_input_errors(sb3_zip, tmp_path):
    path = sb3_zip(base_data("DQN", GRID), dqn_tensors([4, 3]))
    bad = run(
        "import", "sb3", path, "--env", MC, "--granularity", "fine", "--out", tmp_path / "m.pt"
    )
    assert bad.exit_code == 2 and "--granularity expects comma-separated numbers" in bad.output
    bad = run("import", "sb3", path, "--env", "MountainCar-v9", "--out", tmp_path / "m.pt")
    assert bad.exit_code == 3 and "unknown environment 'MountainCar-v9'" in bad.output
    bad = run(
        "import", "sb3", path, "--env", MC, "--granularity", "0.07", "--out", tmp_path / "m.pt"
    )
    assert bad.exit_code == 3 and "does not divide" in bad.output
    bad = run("import", "onnx", path, "--env", MC, "--out", tmp_path / "m.pt")
    assert bad.exit_code == 2
    (tmp_path / "afile").write_text("")
    bad = run("import", "sb3", path, "--env", MC, "--out", tmp_path / "afile" / "m.pt")
    assert bad.exit_code == 2 and "afile is not a folder" in bad.output


def test_archive_reader_keeps_pickles_as_text(sb3_zip):
    archive = read_archive(sb3_zip(base_data("DQN", GRID), dqn_tensors([4, 3])))
    assert isinstance(archive.data["action_space"][":serialized:"], str)
    assert archive.type_name("action_space") == "Discrete" and archive.is_pickled("action_space")
    assert archive.readable("policy_class") == {"__module__": "stable_baselines3.dqn.policies"}
    assert archive.sb3_version == "2.9.2" and len(archive.sha256) == 64


def test_wrapper_and_import_agree_on_the_observation_box():
    env = AbstractionWrapper(gymnasium.make(MC))
    data = base_data("DQN", GRID)
    assert data["observation_space"]["low"] == str(env.observation_space.low)
