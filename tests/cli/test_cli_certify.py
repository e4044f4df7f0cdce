"""The certify and inspect commands, their output, and every bad input they must refuse."""

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sarob_audit import AbstractPolicy, Grid, load, save
from sarob_audit.certify import certify
from sarob_audit.cli.app import app
from sarob_audit.core.threat import ThreatModel

runner = CliRunner()


def run(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


def test_certify_given_states_prints_summary(saved_model, tmp_path):
    states = np.array([[-0.5, 0.0], [0.3, 0.03], [-1.0, -0.05]])
    np.save(tmp_path / "s.npy", states)
    result = run("certify", saved_model, "--states", tmp_path / "s.npy", "--norm", "2")
    assert result.exit_code == 0, result.output
    for text in (
        "18x14 = 252 cells",
        "certificates",
        "smallest 3 certificates",
        "l_2",
        "global strategy, exact",
    ):
        assert text in result.stdout


def test_certify_json_matches_library(saved_model, tmp_path):
    states = np.random.default_rng(0).uniform([-1.2, -0.07], [0.6, 0.07], size=(20, 2))
    np.savetxt(tmp_path / "s.csv", states, delimiter=",", header="pos,vel", comments="")
    result = run(
        "certify", saved_model, "--states", tmp_path / "s.csv", "--json", "--eps", "0.01,0.05"
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["schema"] == "sarob-audit/certify" and doc["schema_version"] == 1
    policy = load(saved_model)
    want = certify(policy, states, ThreatModel.for_policy(policy, "inf"))
    got = np.array([float(r) for r in doc["per_state"]["radius"]])
    assert np.array_equal(got, want.radius)
    assert doc["summary"]["certified"][1] == {
        "eps": 0.05,
        "fraction": want.certified_fraction(0.05),
    }
    assert doc["model"]["sha256"] == load(saved_model).source.sha256


def test_certify_visited_states_of_seeded_episodes(saved_model):
    result = run("certify", saved_model, "--episodes", 2, "--seed", 5, "--json")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["states_source"]["kind"] == "episodes" and doc["states_source"]["seeds"] == [5, 6]
    assert (
        doc["summary"]["states"] == 400
    )  # a random MountainCar policy runs both episodes to 200 steps
    again = json.loads(run("certify", saved_model, "--episodes", 2, "--seed", 5, "--json").stdout)
    assert again["per_state"] == doc["per_state"]


def test_inspect_shows_the_card(saved_model):
    result = run("inspect", saved_model)
    assert result.exit_code == 0
    assert "MountainCar-v0" in result.stdout and load(saved_model).source.sha256 in result.stdout
    card = json.loads(run("inspect", saved_model, "--json").stdout)
    assert card["grid"]["n_cells"] == 252 and card["provenance"]["command"] == "test fixture"


def _bad_checkpoints(tmp_path, saved_model):
    trunc = tmp_path / "trunc.pt"
    trunc.write_bytes(saved_model.read_bytes()[:100])
    evil = tmp_path / "evil.pt"
    torch.save({"x": np.random.default_rng(0)}, evil)
    version = tmp_path / "v.pt"
    payload = torch.load(saved_model, weights_only=True)
    payload["schema_version"] = 7
    torch.save(payload, version)
    return [
        (tmp_path / "missing.pt", "checkpoint not found"),
        (trunc, "not a readable checkpoint"),
        (evil, "pickled Python objects"),
        (version, "schema version 7"),
    ]


def test_bad_checkpoints_get_one_line_errors(tmp_path, saved_model):
    for path, message in _bad_checkpoints(tmp_path, saved_model):
        for command in ("certify", "inspect"):
            result = run(command, path)
            assert result.exit_code == 3, (command, path, result.output)
            assert message in result.stderr
            assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("states", "message"),
    [
        (np.zeros((2, 3)), "expected (B, 2)"),
        (np.array([[0.0, np.nan]]), "non-finite value nan"),
        (np.array([[np.inf, 0.0]]), "non-finite value inf"),
    ],
)
def test_bad_states_get_one_line_errors(saved_model, tmp_path, states, message):
    np.save(tmp_path / "s.npy", states)
    result = run("certify", saved_model, "--states", tmp_path / "s.npy")
    assert result.exit_code == 3 and message in result.stderr


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["--norm", "3"], 2, "Invalid value for '--norm'"),
        (["--eps", "0.1,abc"], 2, "--eps expects comma-separated numbers"),
        (["--weights", "1,2,3"], 3, "got 3 norm weights for a 2-dimensional grid"),
        (["--weights", "0,1"], 2, "--weights 0,1: norm weights must be finite and positive"),
        (["--strategy", "fast"], 2, "Invalid value for '--strategy'"),
        (["--states", "nope.npy"], 3, "states file not found"),
        (["--episodes", "0"], 2, "--episodes must be at least 1"),
    ],
)
def test_bad_options(saved_model, args, code, message):
    result = run("certify", saved_model, *args)
    assert result.exit_code == code, result.output
    assert message in result.output


def _save(tmp_path, grid, env_id):
    pol = AbstractPolicy.mlp(grid, (4,), 2, env_id=env_id, seed=0)
    return save(pol, tmp_path / "m.pt")


def test_unknown_environment(tmp_path):
    path = _save(tmp_path, Grid([0, 0], [1, 1], 0.5), "NoSuchEnv-v9")
    result = run("certify", path)
    assert result.exit_code == 3 and "NoSuchEnv-v9" in result.stderr


def test_grid_too_large_suggests_local(tmp_path):
    path = _save(tmp_path, Grid([-1] * 11, [1] * 11, 2 / 16), None)
    np.save(tmp_path / "s.npy", np.zeros((1, 11)))
    result = run("certify", path, "--states", tmp_path / "s.npy", "--strategy", "global")
    assert result.exit_code == 3
    assert "grid has 1.76e+13 cells (limit 2e+08): use --strategy local" in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--eps", "nan"], "--eps values must be finite and at least 0, got nan"),
        (["--eps", "0.01,-0.1"], "--eps values must be finite and at least 0, got -0.1"),
        (["--eps", "inf"], "--eps values must be finite and at least 0, got inf"),
        (["--top", "-1"], "--top must be 0 or more, got -1"),
        (["--cell-budget", "0"], "--cell-budget must be at least 1, got 0"),
    ],
)
def test_bad_numbers_are_usage_errors(saved_model, args, message):
    result = run("certify", saved_model, *args)
    assert result.exit_code == 2, result.output
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_budget_exhausted_witness_is_not_shown_as_exact(saved_model, tmp_path):
    np.save(tmp_path / "s.npy", np.array([[-0.5, 0.0], [0.3, 0.03]]))
    args = ("certify", saved_model, "--states", tmp_path / "s.npy", "--strategy", "local")
    result = run(*args, "--cell-budget", 1)
    assert result.exit_code == 0, result.output
    assert "2 lower bounds" in result.stdout
    assert result.stdout.count("not found within --cell-budget") == 2
    assert ">= 0" in result.stdout and "none (no cell differs)" not in result.stdout
    assert "certificates are lower bounds" in result.stderr
    exact = run(*args)
    assert exact.exit_code == 0 and "not found within" not in exact.stdout


def test_json_timing_includes_the_sweep(saved_model, tmp_path):
    np.save(tmp_path / "s.npy", np.array([[-0.5, 0.0]]))
    for strategy in ("global", "local"):
        result = run(
            "certify", saved_model, "--states", tmp_path / "s.npy", "--strategy", strategy, "--json"
        )
        assert result.exit_code == 0, result.output
        timing = json.loads(result.stdout)["timing"]
        assert set(timing) == {"seconds", "sweep_seconds"}
        if strategy == "global":
            assert 0 < timing["sweep_seconds"] <= timing["seconds"]
        else:
            assert timing["sweep_seconds"] == 0 and timing["seconds"] > 0


def test_model_without_environment_needs_states(tmp_path):
    path = _save(tmp_path, Grid([0, 0], [1, 1], 0.5), None)
    result = run("certify", path)
    assert result.exit_code == 3
    assert "names no environment, so no episodes can be run: pass --states FILE" in result.stderr
