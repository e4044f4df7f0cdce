"""Honesty: a report shows exactly the numbers ``certify --json`` and ``attack --json`` print.

The session's quick report is compared with certify and attack runs here, made with the same
model, episodes, seed, norm, budgets and attacks; every number must be equal, not just close.
"""

from __future__ import annotations

import json

import pytest

from sarob_audit.serialize import from_json_number

SAME = ["--episodes", 2, "--seed", 3]
ATTACKS = ["--gaussian", "sigma=0.005", "--pgd", "eps=0.005|0.01,steps=3", "--cell", "eps=0.01"]


def load_json(path):
    return json.loads(path.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def certify_doc(mc_model, run_cli):
    result = run_cli("certify", mc_model, *SAME, "--eps", "0.005,0.01", "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def attack_doc(mc_model, run_cli):
    result = run_cli("attack", mc_model, *SAME, *ATTACKS, "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_certification_numbers_are_the_certify_numbers(full_report, certify_doc):
    cert = load_json(full_report / "results.json")["certification"]
    s = certify_doc["summary"]
    assert cert["states"] == s["states"] and cert["not_exact"] == s["not_exact"]
    assert (cert["min"], cert["median"], cert["mean"]) == (s["min"], s["median"], s["mean"])
    assert cert["certified"] == s["certified"]
    assert cert["radii"] == certify_doc["per_state"]["radius"]
    assert cert["strategy"] == certify_doc["strategy"] and cert["exact"] == certify_doc["exact"]
    assert len(cert["smallest"]) == len(certify_doc["smallest"]) == 5
    for mine, theirs in zip(cert["smallest"], certify_doc["smallest"]):
        assert mine == {k: theirs[k] for k in mine}


def test_attack_numbers_are_the_attack_numbers(full_report, attack_doc):
    rows = load_json(full_report / "results.json")["attacks"]["rows"]
    theirs = [attack_doc["clean"], *attack_doc["results"], *attack_doc["baselines"]]
    assert [r["label"] for r in rows] == [r["label"] for r in theirs]
    for mine, t in zip(rows, theirs):
        for key in (
            "mean",
            "std",
            "min",
            "returns",
            "action_change_rate",
            "mean_perturbation",
            "bpda",
        ):
            assert mine[key] == t[key], (mine["label"], key)
        assert mine["violations"] == (t["consistency"] or {}).get("violations", 0)
        if t["attack"] != "clean":
            assert from_json_number(mine["budget"]) == t["budget"]


def test_threat_model_and_seeds_agree(full_report, certify_doc, attack_doc):
    tm = load_json(full_report / "results.json")["threat_model"]
    assert tm["norm"] == certify_doc["threat_model"]["norm"] == attack_doc["threat_model"]["norm"]
    assert (
        tm["weights"]
        == certify_doc["threat_model"]["weights"]
        == attack_doc["threat_model"]["weights"]
    )
    assert tm["seeds"] == certify_doc["states_source"]["seeds"] == attack_doc["seeds"]
    assert tm["bpda_attacks"] == attack_doc["bpda"]["attacks"]


def test_verdict_shows_the_attack_consistency_result(full_report, attack_doc):
    doc = load_json(full_report / "results.json")
    (check,) = doc["verdict"]["checks"]
    assert check["passed"] is attack_doc["consistency"]["ok"] is True
    assert check["value"] == f"{attack_doc['consistency']['violations']} violations"


@pytest.mark.slow
def test_saved_documents_as_inputs_give_the_same_report(
    run_cli, full_report, mc_model, certify_doc, attack_doc, tmp_path
):
    (tmp_path / "c.json").write_text(json.dumps(certify_doc), encoding="utf-8")
    (tmp_path / "a.json").write_text(json.dumps(attack_doc), encoding="utf-8")
    result = run_cli(
        "report",
        mc_model,
        "--certify-json",
        tmp_path / "c.json",
        "--attack-json",
        tmp_path / "a.json",
        "--out",
        tmp_path / "r",
    )
    assert result.exit_code == 0, result.output
    combined = load_json(tmp_path / "r" / "results.json")
    full = load_json(full_report / "results.json")
    for key in ("certification", "maps", "threat_model"):
        assert combined[key] == full[key], key
    assert combined["attacks"]["rows"] == full["attacks"]["rows"]
