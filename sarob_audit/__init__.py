"""sarob-audit: exact robustness certificates and attack audits for abstraction-layer RL policies.

The public API::

    from sarob_audit import Grid, AbstractPolicy, certify, sweep, save, load, attack, report

``attack`` and ``report`` (:mod:`sarob_audit.api`) take a policy, a path or a bundled model's
name and return the typed results the command line prints; ``load`` accepts a bundled name.

``sarob_audit.certify`` is both the sub-package of that name and, called, the function
:func:`sarob_audit.certify.certificate.certify`; ``sarob_audit.sweep`` is
:func:`sarob_audit.certify.sweep.sweep`.
"""

import importlib

from sarob_audit.errors import SarobError
from sarob_audit.lazy import lazy_exports

#: Public name -> the module that defines it, loaded on first use so that light modules (the
#: command line's options, re-rendering a report) import without torch.
_HOMES = {
    "AbstractPolicy": "sarob_audit.core",
    "ActionKind": "sarob_audit.core",
    "ActionSpec": "sarob_audit.core",
    "Grid": "sarob_audit.core",
    "ObservationBox": "sarob_audit.core",
    "PlainPolicy": "sarob_audit.core",
    "Policy": "sarob_audit.core",
    "attack": "sarob_audit.api",
    "default_threat": "sarob_audit.api",
    "report": "sarob_audit.api",
    "load": "sarob_audit.core",
    "save": "sarob_audit.core",
    "sweep": "sarob_audit.certify",
}

__version__ = "0.1.0"

__all__ = [
    "AbstractPolicy",
    "ActionKind",
    "ActionSpec",
    "Grid",
    "ObservationBox",
    "PlainPolicy",
    "Policy",
    "SarobError",
    "__version__",
    "attack",
    "certify",
    "default_threat",
    "load",
    "report",
    "save",
    "sweep",
]


_lazy_getattr, __dir__ = lazy_exports(globals(), _HOMES)


def __getattr__(name: str):
    if name == "certify":  # the sub-package, callable as the certify function
        return importlib.import_module("sarob_audit.certify")
    return _lazy_getattr(name)
