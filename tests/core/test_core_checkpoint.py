import json
import os
import pickle

import numpy as np
import pytest
import torch

from sarob_audit import AbstractPolicy, ActionSpec, Grid, load, save
from sarob_audit.core.checkpoint import FORMAT, policy_sha256
from sarob_audit.core.policy import Extra, build_network, mlp_arch
from sarob_audit.errors import CheckpointError


def _policy():
    return AbstractPolicy.mlp(Grid([0, 0], [1, 1], [0.25, 0.5]), (8, 8), 3, env_id="X-v0", seed=0)


def test_round_trip_keeps_actions_metadata_and_hash(tmp_path):
    pol = _policy()
    pol.info = {"command": "sarob-audit train ...", "seed": 3}
    path = save(pol, tmp_path / "m.pt")
    back = load(path)
    states = np.random.default_rng(0).uniform(-0.5, 1.5, size=(200, 2))
    assert np.array_equal(back.act(states), pol.act(states))
    assert back.env_id == "X-v0" and back.info == pol.info and back.grid == pol.grid
    assert back.source.sha256 == policy_sha256(pol)
    assert len(back.source.sha256) == 64


def test_extras_round_trip(tmp_path):
    pol = AbstractPolicy.mlp(
        Grid([0, 0], [1, 1], 0.5),
        (4,),
        action=ActionSpec.continuous([-2.0], [2.0], tau=0.1),
        seed=1,
    )
    arch = mlp_arch([5, 4, 1])
    pol = AbstractPolicy(
        pol.grid,
        pol.net,
        pol.action,
        arch=pol.arch,
        extras={"critic": Extra(arch, build_network(arch), {"inputs": "features+action"})},
    )
    back = load(save(pol, tmp_path / "c.pt"))
    assert back.action.tau == 0.1 and "critic" in back.extras
    x = torch.ones(2, 5)
    assert torch.equal(back.extras["critic"].module(x), pol.extras["critic"].module(x))


def test_missing_file(tmp_path):
    with pytest.raises(CheckpointError, match="checkpoint not found"):
        load(tmp_path / "nope.pt")


def test_truncated_file(tmp_path):
    path = save(_policy(), tmp_path / "m.pt")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load(path)


def test_garbage_file(tmp_path):
    path = tmp_path / "g.pt"
    path.write_bytes(os.urandom(300))
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load(path)


class _Bomb:
    """Unpickling this would create a marker file: the loader must never do it."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_pickled_object_is_refused_and_never_executed(tmp_path):
    marker = tmp_path / "executed"
    path = tmp_path / "evil.pt"
    torch.save({"format": FORMAT, "schema_version": 1, "payload": _Bomb(marker)}, path)
    with pytest.raises(CheckpointError, match="pickled Python objects"):
        load(path)
    assert not marker.exists()
    plain = tmp_path / "plain.pkl"
    with plain.open("wb") as fh:
        pickle.dump(_Bomb(marker), fh)
    with pytest.raises(CheckpointError):
        load(plain)
    assert not marker.exists()


def test_wrong_schema_version(tmp_path):
    path = tmp_path / "m.pt"
    torch.save({"format": FORMAT, "schema_version": 99, "meta": "{}", "tensors": {}}, path)
    with pytest.raises(CheckpointError, match="schema version 99"):
        load(path)


def test_not_a_sarob_checkpoint(tmp_path):
    path = tmp_path / "m.pt"
    torch.save({"weight": torch.zeros(2)}, path)
    with pytest.raises(CheckpointError, match="not a sarob-audit checkpoint"):
        load(path)


def test_tensors_that_do_not_fit_the_architecture(tmp_path):
    pol = _policy()
    path = save(pol, tmp_path / "m.pt")
    payload = torch.load(path, weights_only=True)
    payload["tensors"]["net.0.weight"] = torch.zeros(3, 3)
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="do not match the architecture"):
        load(path)


def test_saving_a_network_without_spec_is_refused(tmp_path):
    pol = AbstractPolicy.from_network(
        Grid([0], [1], 0.5), torch.nn.Linear(2, 2), ActionSpec.discrete(2)
    )
    with pytest.raises(CheckpointError, match="no architecture spec"):
        save(pol, tmp_path / "m.pt")


def _rewrite_meta(tmp_path, edit):
    """Save the test policy, then rewrite its JSON description (plain dicts and tensors only)."""
    path = save(_policy(), tmp_path / "m.pt")
    payload = torch.load(path, weights_only=True)
    meta = json.loads(payload["meta"])
    payload["meta"] = json.dumps(edit(meta))
    torch.save(payload, path)
    return path


def _set(meta, keys, value):
    target = meta
    for k in keys[:-1]:
        target = target[k]
    target[keys[-1]] = value
    return meta


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda m: [m], "malformed description: expected a JSON object, got list"),
        (lambda m: "text", "malformed description: expected a JSON object, got str"),
        (
            lambda m: _set(m, ["extras"], {"critic": {"info": {}}}),
            "extra network 'critic' has no architecture spec",
        ),
        (
            lambda m: _set(m, ["extras"], {"critic": 3}),
            "extra network 'critic' has no architecture spec",
        ),
        (lambda m: _set(m, ["extras"], [1]), "'extras' must be a JSON object, got list"),
        (
            lambda m: _set(m, ["arch", "sizes"], [6, 8, 8, 3]),
            r"takes 6 inputs but the 2-D grid's layer gives 2n = 4",
        ),
        (
            lambda m: _set(m, ["arch", "sizes"], [4, 8, 8, 5]),
            "has 5 outputs but the action space has size 3",
        ),
        (lambda m: _set(m, ["arch"], {"type": "rnn"}), "unsupported architecture type 'rnn'"),
        (lambda m: {k: v for k, v in m.items() if k != "arch"}, "lacks the field 'arch'"),
        (
            lambda m: _set(m, ["grid", "granularity"], [0.0, 0.5]),
            "invalid grid: granularity of dimension 0 must be positive",
        ),
        (
            lambda m: _set(m, ["grid", "granularity"], [0.3, 0.5]),
            "invalid grid: .*does not divide the bounds",
        ),
        (
            lambda m: _set(m, ["grid", "high"], [float("inf"), 1.0]),
            "invalid grid: .*infinite bounds",
        ),
    ],
)
def test_malformed_descriptions_get_one_line_errors(tmp_path, edit, message):
    path = _rewrite_meta(tmp_path, edit)
    with pytest.raises(CheckpointError, match=message) as info:
        load(path)
    assert len(str(info.value).splitlines()) == 1


def test_extras_without_arch_in_the_command_line(tmp_path):
    from typer.testing import CliRunner

    from sarob_audit.cli.app import app

    path = _rewrite_meta(tmp_path, lambda m: _set(m, ["extras"], {"critic": {}}))
    result = CliRunner().invoke(app, ["inspect", str(path)])
    assert result.exit_code == 3 and "Traceback" not in result.output
    assert "extra network 'critic' has no architecture spec" in result.stderr


def test_every_registered_architecture_builds_through_build_network():
    from sarob_audit.core.policy import ARCHITECTURES, build_network, mlp_arch

    assert set(ARCHITECTURES) == {"mlp", "cnn"}
    net = build_network(mlp_arch([4, 3, 2], "tanh"))
    assert [type(m).__name__ for m in net] == ["Linear", "Tanh", "Linear"]
    from sarob_audit.core.policy import tiny_cnn_arch

    cnn = build_network(tiny_cnn_arch((1, 12, 12), 3))
    assert [type(m).__name__ for m in cnn][:2] == ["FrameConv2d", "ReLU"]
