"""Gates: the grammar, one-line errors, comparison at the displayed precision, row lookup."""

from __future__ import annotations

import dataclasses

import pytest

from sarob_audit.errors import UsageError
from sarob_audit.reports.gates import Metric, compare, evaluate, parse_gate, shown
from sarob_audit.reports.model import AttackRow, CertifiedAt


@pytest.mark.parametrize(
    "text, metric, op, threshold",
    [
        ("certified@0.01>=0.90", "certified@0.01", ">=", "0.90"),
        ("certified@0.01 == 0.9", "certified@0.01", "==", "0.9"),
        ("  return[pgd eps=0.05] >= -150 ", "return[pgd eps=0.05]", ">=", "-150"),
        ("min_return[cell eps=0.01]>-200", "min_return[cell eps=0.01]", ">", "-200"),
        ("change_rate[gaussian sigma=0.02]<=0.1", "change_rate[gaussian sigma=0.02]", "<=", "0.1"),
        ("min_certificate<1e-3", "min_certificate", "<", "1e-3"),
        ("RETURN[clean]>=-200", "return[clean]", ">=", "-200"),
        ("return[nominal]>=-200", "return[clean]", ">=", "-200"),  # the same row, one spelling
        ("min_return[ Nominal ]>-1", "min_return[clean]", ">", "-1"),
        ("change_rate[rs-mad eps=0.1]<0.5", "change_rate[rs-mad eps=0.1]", "<", "0.5"),
    ],
)
def test_grammar(text, metric, op, threshold):
    g = parse_gate(text)
    assert (g.metric, g.op, g.threshold) == (metric, op, threshold)
    assert parse_gate(g.text) == g  # the normalised text parses back to the same gate


@pytest.mark.parametrize(
    "text, why",
    [
        ("", "no comparison with a number"),
        ("certified@0.01>=ninety", "no comparison with a number"),
        ("certified>=0.9", "unknown metric 'certified'"),
        ("accuracy@0.01>=0.9", "unknown metric"),
        ("return>=-100", "unknown metric 'return'"),
        ("return[]>=-100", "empty [attack]"),
        ("return[pgd eps]>=-100", "'eps' is not key=number"),
        ("min_certificate[pgd]>=1", "min_certificate takes no [attack]"),
        ("certified@-0.1>=0.5", "eps must be >= 0, got -0.1"),
        ("return[pdg eps=0.05]>=-150", "unknown attack 'pdg' (known: clean, gaussian, random"),
        ("return[clean eps=0.05]>=-150", "[clean] is the clean row and takes no settings"),
        ("return[nominal steps=5]>=-150", "[nominal] is the clean row and takes no settings"),
        ("return[pgd eps=0.05 eps=0.03]>=-150", "'eps' is given twice"),
        ("certified@0.01=0.9", "'=' is ambiguous: write '>=' for at least or '==' for equal"),
        ("return[pgd eps=0.05] = -150", "'=' is ambiguous"),
    ],
)
def test_malformed_gates_name_the_gate_and_the_fix(text, why):
    with pytest.raises(UsageError) as info:
        parse_gate(text)
    message = str(info.value)
    assert why in message and repr(text) in message and "\n" not in message
    assert "docs/reports.md" in message
    assert info.value.exit_code == 2


def test_values_are_compared_at_the_displayed_precision():
    # 0.89951 is displayed as 0.900 and so meets 0.90; 0.8994 is displayed as 0.899 and does not.
    assert shown(Metric.CERTIFIED, 0.89951) == "0.900" and compare("0.900", ">=", "0.90")
    assert shown(Metric.CERTIFIED, 0.8994) == "0.899" and not compare("0.899", ">=", "0.90")
    assert shown(Metric.RETURN, -150.04) == "-150.0" and compare("-150.0", ">=", "-150")
    assert shown(Metric.RETURN, -150.06) == "-150.1" and not compare("-150.1", ">=", "-150")
    assert shown(Metric.MIN_CERTIFICATE, float("inf")) == "inf" and compare("inf", ">", "1e9")
    assert not compare("nan", ">=", "0") and not compare("nan", "<", "0")


def test_equality_is_at_the_displayed_precision():
    assert compare(shown(Metric.CERTIFIED, 0.89951), "==", "0.9")
    assert not compare(shown(Metric.CERTIFIED, 0.8994), "==", "0.9")
    assert compare(shown(Metric.RETURN, -150.04), "==", "-150")
    assert not compare("nan", "==", "0")


def test_clean_and_nominal_select_the_clean_row(tiny):
    for text in ("return[clean]>=-122", "return[nominal]>=-122"):
        (g,) = evaluate(tiny, [parse_gate(text)])
        assert g.metric == "return[clean]" and g.value == tiny.attacks.rows[0].mean
    assert tiny.attacks.rows[0].attack == "clean"


def test_evaluate_lists_failures_first_with_shown_values(tiny):
    gates = [parse_gate("certified@0.01>=0.9"), parse_gate("return[pgd eps=0.05]>=-150")]
    results = evaluate(tiny, gates)
    assert [(g.metric, g.passed, g.shown) for g in results] == [
        ("return[pgd eps=0.05]", False, "-160.2"),
        ("certified@0.01", True, "0.938"),
    ]
    assert results[0].value == -160.25


def test_other_metrics(tiny):
    (g,) = evaluate(tiny, [parse_gate("change_rate[pgd]<=0.1")])
    assert (g.value, g.shown, g.passed) == (0.125, "0.125", False)
    (g,) = evaluate(tiny, [parse_gate("min_return[clean]>=-122")])
    assert g.passed and g.shown == "-122.0"
    (g,) = evaluate(tiny, [parse_gate("min_certificate>=0.0625")])
    assert g.passed and g.shown == "0.0625"


def test_row_lookup_errors(tiny):
    with pytest.raises(UsageError, match="matches no attack row: the rows are clean, pgd eps=0.05"):
        evaluate(tiny, [parse_gate("return[mad eps=0.05]>=0")])
    with pytest.raises(UsageError, match="matches no attack row"):
        evaluate(tiny, [parse_gate("return[pgd eps=0.03]>=0")])
    pgd = tiny.attacks.rows[1]
    other = dataclasses.replace(
        pgd, label="pgd eps=0.05 steps=50", params={"eps": 0.05, "steps": 50.0}
    )
    two = dataclasses.replace(
        tiny, attacks=dataclasses.replace(tiny.attacks, rows=(*tiny.attacks.rows, other))
    )
    with pytest.raises(UsageError, match="matches 2 rows .* add the budget"):
        evaluate(two, [parse_gate("return[pgd eps=0.05]>=0")])
    (g,) = evaluate(two, [parse_gate("return[pgd eps=0.05 steps=50]>=-200")])
    assert g.passed


def test_gate_needs_what_the_report_has(tiny):
    with pytest.raises(UsageError, match="certified fractions at eps 0.01 only"):
        evaluate(tiny, [parse_gate("certified@0.02>=0.5")])
    bare = dataclasses.replace(tiny, attacks=None)
    with pytest.raises(UsageError, match="needs attack results"):
        evaluate(bare, [parse_gate("return[clean]>=0")])


def test_certified_eps_is_matched_exactly_not_approximately(tiny):
    cert = dataclasses.replace(tiny.certification, certified=(CertifiedAt(0.1 + 0.2, 0.5),))
    report = dataclasses.replace(tiny, certification=cert)
    (g,) = evaluate(
        report, [parse_gate("certified@0.3>=0.5")]
    )  # 0.1 + 0.2 != 0.3 but is the same eps
    assert g.passed


def test_row_with_no_change_rate(tiny):
    row = AttackRow("mad", "mad", {}, None, None, 0.0, 0.0, 0.0, (0.0,), None, None, False, 0)
    report = dataclasses.replace(tiny, attacks=dataclasses.replace(tiny.attacks, rows=(row,)))
    with pytest.raises(UsageError, match="records no action-change rate"):
        evaluate(report, [parse_gate("change_rate[mad]<=0")])
