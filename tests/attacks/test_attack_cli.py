"""``sarob-audit attack`` end to end with typer's CliRunner, good and bad input."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from sarob_audit import save
from sarob_audit.attacks import SCHEMA
from sarob_audit.cli.app import app


@pytest.fixture
def model(tmp_path, mc_policy):
    return str(save(mc_policy, tmp_path / "mc.pt"))


def _run(*args):
    return CliRunner().invoke(app, ["attack", *args])


def test_several_attacks_in_one_command(model):
    res = _run(
        model,
        "--pgd",
        "eps=0.01|0.03,steps=3",
        "--gaussian",
        "sigma=0.02",
        "--cell",
        "eps=0.01",
        "--episodes",
        "2",
        "--seed",
        "0",
    )
    assert res.exit_code == 0, res.output
    text = res.output
    for needle in (
        "clean",
        "gaussian",
        "sigma=0.02",
        "eps=0.03 steps=3",
        "cell",
        "l_inf",
        "BPDA",
        "action change",
        "ok (",
        "exact",
        "straight-through",
    ):
        assert needle in text
    assert text.index("clean") < text.index("sigma=0.02")


def test_json_document(model):
    res = _run(
        model, "--pgd", "eps=0.01,steps=2", "--random", "eps=0.01", "--episodes", "2", "--json"
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["schema"] == SCHEMA and doc["schema_version"] == 1
    assert doc["seeds"] == [0, 1] and doc["consistency"]["ok"]
    assert [r["label"] for r in doc["results"]] == ["random eps=0.01", "pgd eps=0.01 steps=2"]
    assert doc["baselines"] == []  # the requested random run doubles as the sanity baseline


def test_repeated_option_and_weights(model):
    res = _run(
        model,
        "--gaussian",
        "sigma=0",
        "--gaussian",
        "sigma=0.01",
        "--weights",
        "range",
        "--norm",
        "2",
        "--episodes",
        "1",
        "--json",
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert [r["label"] for r in doc["results"]] == ["gaussian sigma=0", "gaussian sigma=0.01"]
    assert doc["threat_model"]["norm"] == "2" and doc["threat_model"]["weights_kind"] == "range"
    assert doc["results"][0]["returns"] == doc["clean"]["returns"]


def test_suite_option(model, tmp_path):
    suite = tmp_path / "mini.toml"
    suite.write_text(
        '[suite]\nenv_id = "MountainCar-v0"\nepisodes = 1\nseed = 4\n'
        '[[attack]]\nkind = "gaussian"\nsigma = [0.0, 0.01]\n'
    )
    res = _run(model, "--suite", str(suite), "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["seeds"] == [4] and len(doc["results"]) == 2
    res = _run(model, "--suite", str(suite), "--seed", "0", "--episodes", "2", "--json")
    assert json.loads(res.stdout)["seeds"] == [0, 1]


@pytest.mark.parametrize(
    ("args", "message", "code"),
    [
        (["--mad", "eps=0.1"], "--mad works on continuous-action policies only", 3),
        (["--critic", "eps=0.1"], "--critic needs a checkpoint with a critic network", 3),
        (["--pgd", "eps=0"], "--pgd: eps must be a positive finite number, got '0'", 2),
        (["--pgd", "eps=-1"], "--pgd: eps must be a positive finite number, got '-1'", 2),
        (["--pgd", "eps=nan"], "--pgd: eps must be a positive finite number, got 'nan'", 2),
        (["--pgd", "eps=0.1,foo=1"], "--pgd: unknown setting 'foo'", 2),
        ([], "no attacks given", 2),
        (["--gaussian", "sigma=0.1", "--episodes", "0"], "--episodes must be at least 1", 2),
        (["--gaussian", "sigma=0.1", "--weights", "a,b"], "--weights a,b: weights 'a,b' are", 2),
    ],
)
def test_bad_input_gives_one_line_and_nonzero_exit(model, args, message, code):
    res = _run(model, *args)
    assert res.exit_code == code, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], res.output
    assert "Traceback" not in res.output


def test_unknown_attack_option(model):
    res = _run(model, "--fgsm", "eps=0.1")
    assert res.exit_code == 2 and "No such option" in res.output


def test_malformed_suite(model, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[attack]]\nkind = "pgd"\neps = "big"\n')
    res = _run(model, "--suite", str(bad))
    assert res.exit_code == 3 and "bad.toml [[attack]] #1 (pgd): eps must be a number" in res.output


def test_missing_model():
    res = _run("nope.pt", "--pgd", "eps=0.1")
    assert res.exit_code == 3 and "checkpoint not found" in res.output


def test_help_documents_the_grammar():
    res = CliRunner().invoke(app, ["attack", "--help"])
    assert res.exit_code == 0
    assert "key=value" in res.output and "sweeps" in res.output and "--rs-mad" in res.output


def test_a_consistency_violation_is_loud_and_exits_4(model, monkeypatch):
    import numpy as np

    import sarob_audit.attacks.run as run_mod

    monkeypatch.setattr(
        run_mod, "certificate_radii", lambda p, t, table, budget: lambda s: np.full(len(s), np.inf)
    )
    res = _run(model, "--cell", "eps=0.01", "--episodes", "1")
    assert res.exit_code == 4
    assert "VIOLATED" in res.output
    assert "consistency check failed: cell eps=0.01 changed" in res.output
