"""sarob-audit: exact robustness certificates and attack audits for abstraction-layer RL policies.

The public API::

    from sarob_audit import Grid, AbstractPolicy, certify, sweep, save, load

``sarob_audit.certify`` is both the sub-package of that name and, called, the function
:func:`sarob_audit.certify.certificate.certify`; ``sarob_audit.sweep`` is
:func:`sarob_audit.certify.sweep.sweep`.
"""

import sarob_audit.certify as certify  # the sub-package, callable as the certify function
from sarob_audit.certify import sweep
from sarob_audit.core import AbstractPolicy, ActionKind, ActionSpec, Grid, Policy, load, save
from sarob_audit.errors import SarobError

__version__ = "0.1.0"

__all__ = [
    "AbstractPolicy",
    "ActionKind",
    "ActionSpec",
    "Grid",
    "Policy",
    "SarobError",
    "__version__",
    "certify",
    "load",
    "save",
    "sweep",
]
