"""Robustness reports: one results model, three renderers, CI gates.

* :mod:`.model`: :class:`AuditReport`, the frozen, schema-versioned model of all results;
* :mod:`.assemble`: :func:`assemble` turns an :class:`~sarob_audit.audit.results.AuditResult`
  (computed by :mod:`sarob_audit.audit`) into that model;
* :mod:`.gates`: ``--fail-under`` thresholds;
* renderers, pure functions of the model: :func:`render_markdown`, :func:`render_html`,
  :func:`render_json` (figures in :mod:`.figures`, shared content in :mod:`.content`);
* :mod:`.output`: the atomic report folder and the CI job summary.
"""

from sarob_audit.lazy import lazy_exports

#: Public name -> the module that defines it, loaded on first use: re-rendering a report needs
#: neither the certification code (torch) nor, for text output, matplotlib.
_HOMES = {
    "SCHEMA": "sarob_audit.reports.model",
    "SCHEMA_VERSION": "sarob_audit.reports.model",
    "AuditReport": "sarob_audit.reports.model",
    "append_step_summary": "sarob_audit.reports.output",
    "assemble": "sarob_audit.reports.assemble",
    "evaluate": "sarob_audit.reports.gates",
    "load_results": "sarob_audit.reports.jsonfmt",
    "parse_gate": "sarob_audit.reports.gates",
    "parse_gates": "sarob_audit.reports.gates",
    "render_html": "sarob_audit.reports.html",
    "render_json": "sarob_audit.reports.jsonfmt",
    "render_markdown": "sarob_audit.reports.markdown",
    "render_summary": "sarob_audit.reports.markdown",
    "write_report": "sarob_audit.reports.output",
}


__getattr__, __dir__ = lazy_exports(globals(), _HOMES)


__all__ = sorted(_HOMES)
