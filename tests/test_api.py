"""Top-level ``sarob_audit.attack`` and ``sarob_audit.report`` return the typed results."""

from __future__ import annotations

import json

import sarob_audit
from sarob_audit.attacks.report import AttackReport, attack_record
from sarob_audit.reports.model import AuditReport


def test_attack_returns_an_attack_report_under_the_models_threat(saved_model):
    run = sarob_audit.attack(str(saved_model), {"gaussian": "sigma=0.01"}, episodes=1)
    assert isinstance(run, AttackReport)
    assert [r.label for r in run.rows] == ["clean", "gaussian sigma=0.01"]
    assert run.threat.weights_kind.value == "unit"  # the fixture records no default threat
    assert attack_record(run).to_document()["schema"] == "sarob-audit/attack"


def test_report_returns_an_audit_report_and_writes_it(tmp_path):
    done = sarob_audit.report(
        "mountaincar-dqn-robust", out=tmp_path / "r", episodes=1, attacks=False
    )
    assert isinstance(done, AuditReport)
    assert done.threat_model.weights_kind == "range"  # the bundled model's default
    saved = json.loads((tmp_path / "r" / "results.json").read_text())
    assert saved["certification"]["median"] == done.certification.median
