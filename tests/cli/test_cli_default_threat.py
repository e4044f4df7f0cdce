"""A checkpoint carries its default threat model.

Precedence, in :func:`sarob_audit.cli.common.settle`: command line > suite > checkpoint >
built-in default (l_inf, unit weights).
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from sarob_audit import AbstractPolicy, Grid, load, save
from sarob_audit.cli.app import app
from sarob_audit.cli.common import SUITE_DEFAULTS, model_defaults, settle
from sarob_audit.core.threat import DefaultThreat, Norm, Weights
from sarob_audit.errors import CheckpointError

GRID = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])


@pytest.fixture
def range_model(tmp_path):
    policy = AbstractPolicy.mlp(GRID, (8,), 3, env_id="MountainCar-v0", seed=0)
    policy.default_threat = DefaultThreat(Norm.L2, Weights.parse("range"))
    save(policy, tmp_path / "m.pt")
    np.save(tmp_path / "s.npy", np.array([[-0.5, 0.0], [0.3, 0.03]]))
    return tmp_path


def test_the_default_threat_survives_save_and_load(range_model):
    again = load(range_model / "m.pt")
    assert again.default_threat.to_dict() == {"norm": "2", "weights": "range"}
    assert model_defaults(again) == {"norm": Norm.L2, "weights": Weights.parse("range")}


def test_a_checkpoint_without_one_has_none(saved_model):
    assert load(saved_model).default_threat is None
    assert model_defaults(load(saved_model)) == {}


def test_precedence_command_line_suite_checkpoint_default():
    model = {"norm": Norm.L2, "weights": Weights.parse("range")}
    suite = SimpleNamespace(norm=Norm.L1, weights=None, episodes=None, seed=None)
    none = {k: None for k in SUITE_DEFAULTS}
    assert settle(none, None, SUITE_DEFAULTS)["norm"] is Norm.INF
    assert settle(none, None, SUITE_DEFAULTS, model)["norm"] is Norm.L2
    got = settle(none, suite, SUITE_DEFAULTS, model)
    assert (got["norm"], got["weights"]) == (Norm.L1, Weights.parse("range"))
    got = settle({**none, "norm": Norm.INF}, suite, SUITE_DEFAULTS, model)
    assert got["norm"] is Norm.INF


def _certify_threat(folder, *args):
    result = CliRunner().invoke(
        app, ["certify", str(folder / "m.pt"), "--states", str(folder / "s.npy"), *args]
    )
    assert result.exit_code == 0, result.output
    return result


def test_certify_uses_the_checkpoint_default_and_says_so(range_model):
    shown = _certify_threat(range_model)
    assert "norm    l_2, weights range [1.8, 0.14]  (the model's default)" in shown.stdout
    doc = json.loads(_certify_threat(range_model, "--json").stdout)
    assert doc["threat_model"]["norm"] == "2" and doc["threat_model"]["weights_kind"] == "range"
    given = _certify_threat(range_model, "--norm", "inf", "--weights", "1")
    assert "norm    l_inf, weights custom [1, 1]  (command line)" in given.stdout


def test_attack_uses_the_checkpoint_default(range_model):
    result = CliRunner().invoke(
        app, ["attack", str(range_model / "m.pt"), "--gaussian", "sigma=0.01", "--episodes", "1"]
    )
    assert result.exit_code == 0, result.output
    assert "threat    l_2, weights range [1.8, 0.14]" in result.stdout
    assert "(the model's default)" in result.stdout


def test_a_malformed_default_threat_is_refused(tmp_path):
    import torch

    policy = AbstractPolicy.mlp(GRID, (8,), 3, seed=0)
    path = save(policy, tmp_path / "m.pt")
    payload = torch.load(path, weights_only=True)
    meta = json.loads(payload["meta"])
    meta["threat"] = {"norm": "inf", "weights": "wide"}
    payload["meta"] = json.dumps(meta)
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="invalid default threat model: weights 'wide'"):
        load(path)
