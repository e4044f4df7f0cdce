"""The documented CI workflow and example commands are real: valid YAML, gates that parse, files
that exist, and every option the docs pass to ``sarob-audit report`` is one it has."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from sarob_audit.cli.report_cmd import report
from sarob_audit.reports.gates import parse_gate

ROOT = Path(__file__).resolve().parents[2]
DOCS = (ROOT / "docs" / "reports.md").read_text(encoding="utf-8")
README = (ROOT / "reports" / "README.md").read_text(encoding="utf-8")


def report_commands(text: str) -> list[list[str]]:
    """Every ``sarob-audit report ...`` command of a text, joined over line continuations."""
    text = text.replace("\\\n", " ")
    lines = [line.split("#")[0] for line in text.splitlines() if "sarob-audit report" in line]
    return [shlex.split(line[line.index("sarob-audit report") :])[2:] for line in lines]


def known_options() -> set[str]:
    import inspect

    import typer

    out = set()
    for p in inspect.signature(report).parameters.values():
        if isinstance(p.default, typer.models.OptionInfo):
            out.update(p.default.param_decls)
    return out


def test_the_ci_workflow_is_valid_yaml_with_real_gates():
    yaml = pytest.importorskip("yaml")
    block = re.search(r"```yaml\n(.*?)```", DOCS, re.S).group(1)
    workflow = yaml.safe_load(block)
    steps = workflow["jobs"]["audit"]["steps"]
    audit = next(s["run"] for s in steps if "sarob-audit report" in s.get("run", ""))
    (args,) = report_commands(audit)
    gates = [args[i + 1] for i, a in enumerate(args) if a == "--fail-under"]
    assert len(gates) == 2 and all(parse_gate(g) for g in gates)
    suite = args[args.index("--suite") + 1]
    assert (ROOT / suite).is_file()
    assert any(s.get("uses", "").startswith("actions/upload-artifact") for s in steps)
    assert "train" not in audit  # it audits a committed model


@pytest.mark.parametrize("text", [DOCS, README], ids=["docs", "readme"])
def test_documented_report_commands_use_real_options_and_gates(text):
    options = known_options()
    commands = report_commands(text)
    assert commands
    for args in commands:
        for i, a in enumerate(args):
            if a.startswith("-"):
                assert a in options, a
            if a == "--fail-under":
                parse_gate(args[i + 1])
