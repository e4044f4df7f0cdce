"""results.json: round trip through the model, schema version, JSON Schema, bad documents."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from sarob_audit.errors import ConfigError
from sarob_audit.reports.jsonfmt import load_results, parse_json, render_json, schema
from sarob_audit.reports.model import SCHEMA, SCHEMA_VERSION, AuditReport

EXAMPLE = Path(__file__).resolve().parents[2] / "reports" / "example" / "results.json"


def example_dict() -> dict:
    """A tiny hand-made results document."""
    grid = {
        "low": [0.0, 0.0],
        "high": [1.0, 1.0],
        "granularity": [0.5, 0.5],
        "shape": [2, 2],
        "n_cells": 4,
        "labels": ["x", "y"],
    }
    return {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "title": "tiny",
        "verdict": {"gates": [], "checks": []},
        "threat_model": {
            "norm": "inf",
            "weights": [1.0, 1.0],
            "weights_kind": "unit",
            "units": "eps is measured as ||delta / w||_p",
            "action_kind": "discrete",
            "tau": None,
            "out_of_bounds": "clamped",
            "bpda_attacks": [],
            "episodes": 1,
            "seed": 0,
            "seeds": [0],
            "states_source": "4 given states",
        },
        "model": {
            "checkpoint": "tiny.pt",
            "env_id": None,
            "algorithm": None,
            "grid": grid,
            "action_semantics": "discrete, 2 actions",
            "action_labels": None,
            "architecture": "mlp 4-2",
            "provenance": {},
            "tensor_sha256": "0" * 64,
            "file_sha256": None,
            "versions": {},
            "command": "sarob-audit report tiny.pt",
        },
        "certification": {
            "strategy": "global",
            "exact": True,
            "not_exact": 0,
            "states": 4,
            "min": 0.25,
            "median": 0.25,
            "mean": "inf",
            "certified": [{"eps": 0.1, "fraction": 0.75}],
            "radii": [0.25, 0.05, "inf", 0.25],
            "smallest": [],
        },
        "maps": None,
        "attacks": None,
        "notes": [],
        "volatile": {},
    }


def validate(doc: dict) -> None:
    jsonschema.Draft202012Validator(schema()).validate(doc)


def test_schema_is_a_valid_json_schema():
    jsonschema.Draft202012Validator.check_schema(schema())
    assert schema()["properties"]["schema_version"] == {"const": SCHEMA_VERSION}


def test_document_carries_schema_and_version(tiny):
    doc = json.loads(render_json(tiny))
    assert (
        (doc["schema"], doc["schema_version"])
        == (SCHEMA, SCHEMA_VERSION)
        == ("sarob-audit/report", 1)
    )
    assert list(doc)[:3] == ["schema", "schema_version", "title"]
    validate(doc)


def test_round_trip_is_exact(tiny):
    text = render_json(tiny)
    back = parse_json(text)
    assert render_json(back) == text
    assert np.array_equal(back.certification.radii, tiny.certification.radii)
    assert back.certification.radii[-1] == np.inf  # written as "inf", read back as inf
    assert back.maps.slices[0].actions.dtype.kind == "i"
    assert back.verdict.gates == tiny.verdict.gates


def test_infinity_is_a_string_in_strict_json(tiny):
    text = render_json(tiny)
    assert "Infinity" not in text and "NaN" not in text
    assert json.loads(text)["certification"]["mean"] == "inf"


@pytest.mark.parametrize("strategy", ["global", "local", "bab", "plain"])
def test_every_strategy_validates(strategy):
    doc = example_dict()
    doc["certification"]["strategy"] = strategy
    validate(doc)


def test_hand_written_example_document_validates():
    validate(example_dict())
    assert AuditReport.from_document(example_dict()).certification.radii[2] == np.inf


@pytest.mark.skipif(not EXAMPLE.is_file(), reason="the committed example report is missing")
def test_committed_example_report_validates_against_the_schema():
    doc = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    validate(doc)
    report = load_results(EXAMPLE)
    assert report.maps is not None and report.attacks is not None


def test_generated_report_validates(full_report):
    doc = json.loads((full_report / "results.json").read_text(encoding="utf-8"))
    validate(doc)
    assert doc["maps"]["slices"][0]["certificates"] is not None
    assert {"generated_at", "timing"} <= set(doc["volatile"])


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda d: d.update(schema_version=2),
            "version 2, expected 'sarob-audit/report' version 1",
        ),
        (lambda d: d.update(schema="sarob-audit/certify"), "has schema 'sarob-audit/certify'"),
        (
            lambda d: d["certification"].pop("radii"),
            "results field results.certification.radii is missing",
        ),
        (
            lambda d: d["certification"].update(states="many"),
            "certification.states should be an integer",
        ),
        (
            lambda d: d["threat_model"].update(weights=[1, "x"]),
            "threat_model.weights[1] should be a number",
        ),
    ],
)
def test_bad_documents_give_one_line_errors(change, message):
    doc = example_dict()
    change(doc)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        AuditReport.from_document(doc)


def test_unreadable_files(tmp_path):
    with pytest.raises(ConfigError, match="results file not found"):
        load_results(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(ConfigError, match="is not valid JSON"):
        load_results(tmp_path / "bad.json")
    (tmp_path / "results.json").write_text(json.dumps(example_dict()), encoding="utf-8")
    assert load_results(tmp_path).title == "tiny"  # a report folder works too


@pytest.mark.skipif(not EXAMPLE.is_file(), reason="the committed example report is missing")
def test_committed_example_is_small_and_its_markdown_is_its_results():
    from sarob_audit.reports.markdown import render_markdown

    folder = EXAMPLE.parent
    assert sum(p.stat().st_size for p in folder.iterdir()) < 600_000
    assert (folder / "screenshot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # report.md is a pure function of results.json: a stale example shows up here
    text = (folder / "report.md").read_text(encoding="utf-8")
    assert render_markdown(load_results(EXAMPLE)) == text
