"""Determinism: the same model, seed and suite give the same results.json except ``volatile``."""

from __future__ import annotations

import json
import re


def load_json(path):
    return json.loads(path.read_text(encoding="utf-8"))


def test_same_inputs_same_results(run_cli, full_report, report_args, tmp_path):
    out = tmp_path / "again"
    result = run_cli("report", *report_args, "--out", out, "--fail-under", "certified@0.005>=0.5")
    assert result.exit_code == 0, result.output
    first, second = load_json(full_report / "results.json"), load_json(out / "results.json")
    volatile = (first.pop("volatile"), second.pop("volatile"))
    # The command differs only in --out; everything else is identical.
    assert first["model"].pop("command").replace(str(full_report), "OUT") == second["model"].pop(
        "command"
    ).replace(str(out), "OUT")
    assert first == second
    # Run-dependent values exist, and only under "volatile".
    assert all({"generated_at", "timing"} <= set(v) for v in volatile)
    text = (out / "results.json").read_text(encoding="utf-8")
    assert text.count('"generated_at"') == 1 and text.index('"volatile"') < text.index(
        '"generated_at"'
    )
    # Markdown and HTML carry no timing either (the HTML footer names the creation time).
    md = [(p / "report.md").read_text(encoding="utf-8") for p in (full_report, out)]
    assert md[0].replace(str(full_report), "OUT") == md[1].replace(str(out), "OUT")
    html = [(p / "index.html").read_text(encoding="utf-8") for p in (full_report, out)]
    footer = re.compile(r" on \d{4}-\d\d-\d\dT[0-9:+]+\.")
    assert footer.sub("", html[0]).replace(str(full_report), "OUT") == footer.sub(
        "", html[1]
    ).replace(str(out), "OUT")


def test_a_different_seed_changes_the_results(run_cli, full_report, report_args, tmp_path):
    args = [a if a != 3 else 4 for a in report_args]  # --seed 3 -> --seed 4
    result = run_cli("report", *args, "--no-attacks", "--out", tmp_path / "other")
    assert result.exit_code == 0, result.output
    other = load_json(tmp_path / "other" / "results.json")
    assert other["threat_model"]["seeds"] == [4, 5]
    assert (
        other["certification"]["radii"]
        != load_json(full_report / "results.json")["certification"]["radii"]
    )
