"""The abstraction grid, the abstraction layer, abstract policies and their checkpoints."""

from sarob_audit.lazy import lazy_exports

#: Public name -> the module that defines it, loaded on first use: the torch-free modules
#: (:mod:`.threat`, :mod:`.grid`) import without loading the network code.
_HOMES = {
    "AbstractPolicy": "sarob_audit.core.policy",
    "AbstractionLayer": "sarob_audit.core.layer",
    "ActionKind": "sarob_audit.core.policy",
    "ActionSpec": "sarob_audit.core.policy",
    "Grid": "sarob_audit.core.grid",
    "ObservationBox": "sarob_audit.core.observation",
    "PlainPolicy": "sarob_audit.core.policy",
    "Policy": "sarob_audit.core.policy",
    "load": "sarob_audit.core.checkpoint",
    "save": "sarob_audit.core.checkpoint",
    "tensor_sha256": "sarob_audit.core.checkpoint",
}

__getattr__, __dir__ = lazy_exports(globals(), _HOMES)

__all__ = [
    "AbstractPolicy",
    "AbstractionLayer",
    "ActionKind",
    "ActionSpec",
    "Grid",
    "ObservationBox",
    "PlainPolicy",
    "Policy",
    "load",
    "save",
    "tensor_sha256",
]
