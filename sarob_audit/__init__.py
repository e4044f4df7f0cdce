"""sarob-audit: exact robustness certificates and attack audits for abstraction-layer RL policies.

The public API::

    from sarob_audit import Grid, AbstractPolicy, certify, sweep, save, load
"""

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
    "load",
    "save",
]
