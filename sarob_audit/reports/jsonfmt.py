"""``results.json``: the report model as one schema-versioned JSON document.

The document is :meth:`AuditReport.to_document` written as strict JSON (infinite certificates as the
string ``"inf"``, undefined numbers as ``null``). Its layout is described by the JSON Schema
shipped beside this module (``results.schema.json``) and in ``docs/reports.md``. Everything that
differs between two runs of the same inputs sits under the top-level ``volatile`` key.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from sarob_audit.errors import ConfigError
from sarob_audit.reports.model import AuditReport
from sarob_audit.serialize import dumps


def render_json(report: AuditReport) -> str:
    """The report as ``results.json`` text."""
    return dumps(report.to_document(), indent=1) + "\n"


def parse_json(text: str, where: str = "results") -> AuditReport:
    """An :class:`AuditReport` from ``results.json`` text, or :class:`ConfigError`."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where} is not valid JSON: {exc.msg} at line {exc.lineno}") from None
    return AuditReport.from_document(data)


def load_results(path: str | Path) -> AuditReport:
    """Read a ``results.json`` written by ``sarob-audit report``."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    if not path.is_file():
        raise ConfigError(
            f"results file not found: {path} (pass the results.json of an earlier report)"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read results file {path}: {exc}") from None
    return parse_json(text, str(path))


def read_document(path: str | Path, what: str) -> dict:
    """A ``certify --json`` or ``attack --json`` document from a file, or :class:`ConfigError`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(
            f"{what} document not found: {path} (save one with sarob-audit {what} --json > FILE)"
        )
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read {what} document {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{what} document {path} is not valid JSON: {exc.msg} at line {exc.lineno}"
        ) from None


def schema() -> dict:
    """The JSON Schema of ``results.json``."""
    text = (resources.files("sarob_audit.reports") / "results.schema.json").read_text(
        encoding="utf-8"
    )
    return json.loads(text)
