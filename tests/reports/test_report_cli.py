"""``sarob-audit report``: files written, gates and exit codes, --from, job summary, bad input."""

from __future__ import annotations

import json
import shutil

import pytest


def load_json(path):
    return json.loads(path.read_text(encoding="utf-8"))


def test_full_run_writes_the_three_files(full_report):
    assert sorted(p.name for p in full_report.iterdir()) == [
        "index.html",
        "report.md",
        "results.json",
    ]
    doc = load_json(full_report / "results.json")
    labels = [r["label"] for r in doc["attacks"]["rows"]]
    assert labels[0] == "clean" and "pgd eps=0.01 steps=3" in labels and "cell eps=0.01" in labels
    assert doc["threat_model"]["bpda_attacks"] == ["pgd eps=0.005 steps=3", "pgd eps=0.01 steps=3"]
    assert doc["threat_model"]["seeds"] == [3, 4]
    assert doc["model"]["command"].startswith("sarob-audit report ")
    assert "--suite" in doc["model"]["command"] and "--fail-under" in doc["model"]["command"]
    assert [g["metric"] for g in doc["verdict"]["gates"]] == ["certified@0.005"]


def test_failing_gate_exits_1_and_is_listed_first(run_cli, full_report, tmp_path):
    result = run_cli(
        "report",
        "--from",
        full_report / "results.json",
        "--out",
        tmp_path / "r",
        "--fail-under",
        "certified@0.005>=0.0",
        "--fail-under",
        "return[pgd eps=0.01]>=0",
    )
    assert result.exit_code == 1, result.output
    lines = result.stdout.splitlines()
    assert lines[0].startswith("FAIL return[pgd eps=0.01] = ") and lines[0].endswith(
        "required >= 0"
    )
    assert lines[1].startswith("pass certified@0.005 = ")
    tm = load_json(full_report / "results.json")["threat_model"]
    assert lines[-2].startswith(f"threat l_{tm['norm']}, weights {tm['weights_kind']} [")
    assert lines[-1].startswith("FAIL report written to")
    md = (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
    assert md.index("| FAIL | return[pgd eps=0.01]") < md.index("| pass | certified@0.005")


def test_passing_gates_exit_0(run_cli, full_report, tmp_path):
    result = run_cli(
        "report",
        "--from",
        full_report,
        "--out",
        tmp_path / "r",
        "--fail-under",
        "return[clean]>=-1000",
        "--fail-under",
        "min_return[nominal]>-1000",
    )
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines()[-1].startswith("PASS report written to")


@pytest.mark.parametrize(
    "args, code, message",
    [
        (["--fail-under", "certified>0.5"], 2, "malformed gate 'certified>0.5': unknown metric"),
        (["--fail-under", "return[mad eps=1]>=0"], 2, "matches no attack row"),
        (["--fail-under", "certified@0.01=0.5"], 2, "'=' is ambiguous"),
        (["--fail-under", "return[nominal eps=1]>=0"], 2, "the clean row and takes no settings"),
        (["--fail-under", "certified@0.3>=0.5"], 2, "certified fractions at eps 0.005, 0.01 only"),
        (["--dims", "1"], 2, "--dims expects two dimension numbers"),
        (["--episodes", "5"], 2, "cannot be combined with --episodes: it would be ignored"),
        (["--norm", "2"], 2, "cannot be combined with --norm"),
    ],
)
def test_usage_errors_exit_2_with_one_line(run_cli, full_report, tmp_path, args, code, message):
    result = run_cli("report", "--from", full_report, "--out", tmp_path / "r", *args)
    assert result.exit_code == code, result.output
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_from_cannot_be_combined_with_a_model(run_cli, full_report, mc_model, tmp_path):
    result = run_cli("report", mc_model, "--from", full_report, "--out", tmp_path / "r")
    assert result.exit_code == 2 and "cannot be combined with MODEL" in result.stderr


def test_attack_gate_with_no_attacks_fails_before_any_work(run_cli, mc_model, tmp_path):
    result = run_cli(
        "report",
        mc_model,
        "--no-attacks",
        "--fail-under",
        "return[clean]>=0",
        "--out",
        tmp_path / "r",
    )
    assert result.exit_code == 2 and "drop --no-attacks or the gate" in result.stderr


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: None, "results file not found"),
        (lambda p: p.write_text("[]", encoding="utf-8"), "is not a JSON object"),
        (
            lambda p: p.write_text('{"schema": "x"}', encoding="utf-8"),
            "has schema 'x' version None",
        ),
    ],
)
def test_bad_input_exits_3(run_cli, tmp_path, make, message):
    path = tmp_path / "results.json"
    make(path)
    result = run_cli("report", "--from", path, "--out", tmp_path / "r")
    assert result.exit_code == 3, result.output
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_missing_checkpoint_exits_3(run_cli, tmp_path):
    result = run_cli("report", tmp_path / "missing.pt", "--out", tmp_path / "r")
    assert result.exit_code == 3 and "checkpoint not found" in result.stderr


def test_out_folder_with_other_files_is_refused(run_cli, full_report, tmp_path):
    (tmp_path / "keep.txt").write_text("mine", encoding="utf-8")
    result = run_cli("report", "--from", full_report, "--out", tmp_path)
    assert result.exit_code == 3 and "holds other files (keep.txt)" in result.stderr
    assert (tmp_path / "keep.txt").read_text(encoding="utf-8") == "mine"


def test_from_re_renders_the_same_report(run_cli, full_report, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(full_report, copy)
    result = run_cli("report", "--from", copy / "results.json")
    assert result.exit_code == 0, result.output
    for name in ("report.md", "results.json"):  # re-rendered in place, identical
        assert (copy / name).read_text(encoding="utf-8") == (full_report / name).read_text(
            encoding="utf-8"
        )
    html = (copy / "index.html").read_text(encoding="utf-8")
    assert html == (full_report / "index.html").read_text(encoding="utf-8")


def test_github_step_summary_is_appended_text_only(run_cli, full_report, tmp_path):
    summary = tmp_path / "summary.md"
    summary.write_text("# earlier step\n", encoding="utf-8")
    result = run_cli(
        "report",
        "--from",
        full_report,
        "--out",
        tmp_path / "r",
        env={"GITHUB_STEP_SUMMARY": str(summary)},
    )
    assert result.exit_code == 0, result.output
    text = summary.read_text(encoding="utf-8")
    assert text.startswith("# earlier step\n\n# Robustness report: velocity")
    assert "## 1. Verdict" in text and "## 7. Notes" in text
    assert "<svg" not in text and "data:" not in text and "![" not in text
    assert len(text.encode()) < 1024 * 1024


def test_documents_of_another_model_are_refused(
    run_cli, full_report, mc_model, saved_model, tmp_path
):
    cert = run_cli("certify", saved_model, "--episodes", 1, "--json")
    (tmp_path / "c.json").write_text(cert.stdout, encoding="utf-8")
    result = run_cli(
        "report", mc_model, "--certify-json", tmp_path / "c.json", "--out", tmp_path / "r"
    )
    assert result.exit_code == 3
    assert "the certify document is about the model with tensor SHA-256" in result.stderr
    (tmp_path / "x.json").write_text(
        json.dumps({"schema": "sarob-audit/attack", "schema_version": 9})
    )
    result = run_cli(
        "report",
        saved_model,
        "--certify-json",
        tmp_path / "c.json",
        "--attack-json",
        tmp_path / "x.json",
        "--out",
        tmp_path / "r",
    )
    assert result.exit_code == 3
    assert (
        "the attack document has schema 'sarob-audit/attack' version 9, expected" in result.stderr
    )
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(
    "gate, message",
    [
        (
            "return[pgd eps=0.07]>=0",
            "matches no attack row: the rows will be clean, gaussian sigma=0.005, pgd eps=0.005 "
            "steps=3, pgd eps=0.01 steps=3, cell eps=0.01, random eps=0.005 (baseline), "
            "random eps=0.01 (baseline)",
        ),
        ("return[pgd]>=0", "matches 2 rows (pgd eps=0.005 steps=3, pgd eps=0.01 steps=3)"),
    ],
)
def test_attack_gates_are_checked_against_the_suite_before_any_work(
    run_cli, mc_model, quick_suite, tmp_path, monkeypatch, gate, message
):
    from sarob_audit.audit import pipeline as build

    def no_work(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(build, "run_certification", no_work)
    result = run_cli(
        "report", mc_model, "--suite", quick_suite, "--fail-under", gate, "--out", tmp_path / "r"
    )
    assert result.exit_code == 2, result.output
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_a_gate_may_name_a_baseline_row(mc_model, quick_suite):
    from sarob_audit.audit.pipeline import AuditConfig
    from sarob_audit.audit.suite import planned_rows
    from sarob_audit.reports.gates import check_planned_rows, parse_gates

    from .conftest import velocity_policy

    config = AuditConfig(suite=quick_suite)
    rows = planned_rows(velocity_policy(), config)
    check_planned_rows(parse_gates(["return[random eps=0.01]>=-200", "return[clean]>0"]), rows)
