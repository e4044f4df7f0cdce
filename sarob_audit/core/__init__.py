"""The abstraction grid, the abstraction layer, abstract policies and their checkpoints.

The names below are loaded on first use, so that the torch-free modules of this package
(:mod:`.grid`, :mod:`.threat`) import without torch.
"""

from sarob_audit.lazy import lazy_exports

#: Public name -> the module that defines it.
_HOMES = {
    "AbstractPolicy": "sarob_audit.core.policy",
    "AbstractionLayer": "sarob_audit.core.layer",
    "ActionKind": "sarob_audit.core.policy",
    "ActionSpec": "sarob_audit.core.policy",
    "Grid": "sarob_audit.core.grid",
    "Policy": "sarob_audit.core.policy",
    "load": "sarob_audit.core.checkpoint",
    "save": "sarob_audit.core.checkpoint",
    "tensor_sha256": "sarob_audit.core.checkpoint",
}

__all__ = sorted(_HOMES)

__getattr__, __dir__ = lazy_exports(globals(), _HOMES)
