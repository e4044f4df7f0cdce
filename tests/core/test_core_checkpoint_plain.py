"""Checkpoints of plain policies (no abstraction layer): kind ``plain`` in the description."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sarob_audit import ObservationBox, PlainPolicy, load, save
from sarob_audit.cli.app import app
from sarob_audit.core.checkpoint import load_meta, torch_save_atomic
from sarob_audit.core.policy import ActionSpec
from sarob_audit.errors import CheckpointError


def _policy():
    box = ObservationBox.vector(3, [-1.0, None, 0.0], [1.0, None, 5.0])
    spec = ActionSpec.continuous([-2.0], [2.0], tau=0.1, squash="clip")
    return PlainPolicy.mlp(box, (8,), action=spec, env_id="Pendulum-v1", seed=0)


def test_round_trip_keeps_kind_box_actions_and_weights(tmp_path):
    pol = _policy()
    path = save(pol, tmp_path / "p.pt")
    meta, _ = load_meta(path)  # read with weights_only=True, as every checkpoint
    assert meta["kind"] == "plain" and "grid" not in meta
    assert meta["observation"] == {"shape": [3], "low": [-1.0, None, 0.0], "high": [1.0, None, 5.0]}
    back = load(path)
    assert isinstance(back, PlainPolicy) and back.observation == pol.observation
    assert back.action == pol.action and back.action.squash == "clip"
    states = np.random.default_rng(0).normal(size=(50, 3)) * 3
    np.testing.assert_array_equal(back.act(states), pol.act(states))
    card = json.loads(CliRunner().invoke(app, ["inspect", str(path), "--json"]).stdout)
    assert card["kind"] == "plain" and card["grid"] is None and "none" in card["layer"]
    text = CliRunner().invoke(app, ["inspect", str(path)]).stdout
    assert "plain (no abstraction layer)" in text


def test_bad_plain_descriptions_are_one_line_errors(tmp_path):
    pol = _policy()
    path = save(pol, tmp_path / "p.pt")
    payload = torch.load(path, weights_only=True)
    for change, match in (
        ({"kind": "mystery"}, "unknown policy kind 'mystery'"),
        ({"observation": {"shape": [4]}}, "network takes 3 inputs but the observations have 4"),
        ({"observation": {"shape": [2, 2]}}, "invalid observation description"),
    ):
        meta = {**json.loads(payload["meta"]), **change}
        bad = torch_save_atomic({**payload, "meta": json.dumps(meta)}, tmp_path / "bad.pt")
        with pytest.raises(CheckpointError, match=match) as info:
            load(bad)
        assert "\n" not in str(info.value)
