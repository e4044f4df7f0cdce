"""The audit pipeline: collect states, certify them, draw the maps, run the attacks.

It ties the library together for ``sarob-audit report`` and returns one typed result; the
renderers in :mod:`sarob_audit.reports` only turn that result into text.

* :mod:`.states`: the states to certify (read from a file, or visited in seeded episodes);
* :mod:`.suite`: which attacks a report runs, and the rows its table will have;
* :mod:`.maps`: the data behind the maps (actions, regions, certificates on 2-D planes);
* :mod:`.results`: :class:`AuditResult` and the map types (no torch: renderers use them);
* :mod:`.pipeline`: :class:`AuditConfig` and :func:`run_audit`, the whole run.
"""

from sarob_audit.lazy import lazy_exports

#: Public name -> the module that defines it, loaded on first use (the pipeline needs torch).
_HOMES = {
    "AuditConfig": "sarob_audit.audit.pipeline",
    "AuditResult": "sarob_audit.audit.results",
    "run_audit": "sarob_audit.audit.pipeline",
    "load_states": "sarob_audit.audit.states",
    "visited_states": "sarob_audit.audit.states",
}

__getattr__, __dir__ = lazy_exports(globals(), _HOMES)

__all__ = ["AuditConfig", "AuditResult", "load_states", "run_audit", "visited_states"]
