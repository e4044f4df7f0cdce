"""Robustness reports: one results model, three renderers, CI gates.

* :mod:`.model`: :class:`AuditReport`, the frozen, schema-versioned model of all results;
* :mod:`.build`: runs certification, the maps and the attacks, and assembles the model from
  their documents (:mod:`.assemble`, :mod:`.mapdata`, :mod:`.suite`);
* :mod:`.gates`: ``--fail-under`` thresholds;
* renderers, pure functions of the model: :func:`render_markdown`, :func:`render_html`,
  :func:`render_json` (figures in :mod:`.figures`, shared content in :mod:`.content`);
* :mod:`.output`: the atomic report folder and the CI job summary.
"""

from sarob_audit.reports.build import ReportConfig, build_report
from sarob_audit.reports.gates import evaluate, parse_gate, parse_gates
from sarob_audit.reports.html import render_html
from sarob_audit.reports.jsonfmt import load_results, render_json
from sarob_audit.reports.markdown import render_markdown, render_summary
from sarob_audit.reports.model import SCHEMA, SCHEMA_VERSION, AuditReport
from sarob_audit.reports.output import append_step_summary, write_report

__all__ = [
    "SCHEMA",
    "SCHEMA_VERSION",
    "AuditReport",
    "ReportConfig",
    "append_step_summary",
    "build_report",
    "evaluate",
    "load_results",
    "parse_gate",
    "parse_gates",
    "render_html",
    "render_json",
    "render_markdown",
    "render_summary",
    "write_report",
]
