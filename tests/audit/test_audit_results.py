"""The audit's typed results: each one round-trips through its JSON document unchanged, and a
report made from saved documents equals the report of the live run."""

from __future__ import annotations

import json

import pytest

from sarob_audit import AbstractPolicy, Grid
from sarob_audit.attacks.document import AttackRecord
from sarob_audit.audit.pipeline import AuditConfig, run_audit
from sarob_audit.audit.results import AuditResult
from sarob_audit.certify.document import CertifyRecord
from sarob_audit.core.threat import ThreatModel, Weights
from sarob_audit.errors import ConfigError
from sarob_audit.reports.assemble import assemble
from sarob_audit.serialize import dumps

SUITE = """\
[suite]
name = "tiny"

[[attack]]
kind = "gaussian"
sigma = [0.01]

[[attack]]
kind = "pgd"
eps = [0.01]
steps = 2
"""


@pytest.fixture(scope="module")
def audit(tmp_path_factory):
    """A live audit of a small MountainCar policy: 2 episodes, Gaussian noise and PGD."""
    suite = tmp_path_factory.mktemp("suite") / "tiny.toml"
    suite.write_text(SUITE, encoding="utf-8")
    grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    policy = AbstractPolicy.mlp(grid, (16,), 3, env_id="MountainCar-v0", seed=0)
    threat = ThreatModel.for_policy(policy, "inf", Weights.parse("range"))
    config = AuditConfig(threat=threat, episodes=2, seed=1, eps=(0.01, 0.05), suite=suite)
    return policy, config, run_audit(policy, config)


def as_json(doc: dict) -> dict:
    """The document as a reader gets it back from a file."""
    return json.loads(dumps(doc))


def test_certify_and_attack_records_round_trip(audit):
    _, _, result = audit
    cert, att = result.certification, result.attacks
    assert att is not None and att.suite.startswith("tiny")
    again = CertifyRecord.from_document(as_json(cert.to_document()))
    assert dumps(again.to_document()) == dumps(cert.to_document())
    assert again.threat == cert.threat
    back = AttackRecord.from_document(as_json(att.to_document()))
    assert dumps(back.to_document()) == dumps(att.to_document())
    assert [r.label for r in back.rows] == [r.label for r in att.rows]


def test_audit_result_round_trips(audit):
    _, _, result = audit
    doc = as_json(result.to_document())
    again = AuditResult.from_document(doc)
    assert dumps(again.to_document()) == dumps(result.to_document())


def test_a_report_from_saved_documents_equals_the_live_report(audit):
    policy, config, result = audit
    live = assemble(result, checkpoint="tiny.pt", command="test").to_document()
    saved = run_audit(
        policy,
        config,
        certificates=CertifyRecord.from_document(as_json(result.certification.to_document())),
        attacks=AttackRecord.from_document(as_json(result.attacks.to_document())),
    )
    again = assemble(saved, checkpoint="tiny.pt", command="test").to_document()
    live.pop("volatile"), again.pop("volatile")
    assert dumps(again) == dumps(live)


@pytest.mark.parametrize(
    ("reader", "doc", "message"),
    [
        (CertifyRecord, [], "the certify document is not a JSON object"),
        (CertifyRecord, {"schema": "sarob-audit/attack", "schema_version": 1}, "has schema"),
        (
            CertifyRecord,
            {"schema": "sarob-audit/certify", "schema_version": 1},
            "the certify document is incomplete or malformed",
        ),
        (AttackRecord, {"schema": "sarob-audit/attack", "schema_version": 2}, "version 2"),
        (AuditResult, {"schema": "x"}, "the audit document has schema 'x' version None"),
    ],
)
def test_bad_documents_get_one_line_errors(reader, doc, message):
    with pytest.raises(ConfigError, match=message) as info:
        reader.from_document(doc)
    assert "\n" not in str(info.value)
