"""``--backend ray`` gives the local run's results: certify, attack and report on the bundled model.

Each command runs twice in-process, locally and on the session's 2-CPU Ray instance; the
documents must be equal apart from their timing fields.
"""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

pytest.importorskip("ray", reason="the ray extra is not installed")

from sarob_audit.cli.app import app  # noqa: E402

SUITE = """\
[suite]
name = "quick"
env_id = "MountainCar-v0"

[[attack]]
kind = "pgd"
eps = [0.05]
steps = 3

[[attack]]
kind = "cell"
eps = [0.05]
"""


def run(*args) -> str:
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output
    return result.stdout


def both(*args) -> tuple[dict, dict]:
    """The JSON document of ``args`` run locally and on Ray, without their timing."""
    docs = [json.loads(run(*args, "--quiet", "--backend", b)) for b in ("local", "ray")]
    for doc in docs:
        doc.pop("timing")
    return docs[0], docs[1]


@pytest.mark.parametrize("strategy", ["global", "local"])
def test_certify_json_is_the_same_on_ray(ray_instance, strategy):
    local, on_ray = both("certify", "--json", "--episodes", 2, "--strategy", strategy)
    assert local["summary"]["states"] > 0
    assert local == on_ray


def test_attack_json_is_the_same_on_ray(ray_instance):
    local, on_ray = both("attack", "--pgd", "eps=0.05,steps=3", "--episodes", 3, "--json")
    assert local["consistency"]["checked_steps"] > 0  # the blocks' checks came back
    assert local == on_ray


def test_report_results_are_the_same_on_ray(ray_instance, tmp_path):
    suite = tmp_path / "quick.toml"
    suite.write_text(SUITE, encoding="utf-8")
    docs = []
    for backend in ("local", "ray"):
        out = tmp_path / backend
        args = ["--suite", suite, "--episodes", 2, "--out", out, "--quiet"]
        run("report", *args, "--backend", backend)
        doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
        doc.pop("volatile")
        command = doc["model"].pop("command")
        assert f"--backend {backend}" in command
        docs.append(doc)
    assert len(docs[0]["attacks"]["rows"]) > 1 and docs[0]["attacks"]["consistency"]
    assert docs[0] == docs[1]


def test_ray_address_needs_the_ray_backend():
    result = CliRunner().invoke(app, ["certify", "--ray-address", "head:6379", "--quiet"])
    assert result.exit_code == 2
    assert "--ray-address needs --backend ray" in result.output
