"""The abstraction grid, the abstraction layer, abstract policies and their checkpoints."""

from sarob_audit.core.checkpoint import load, save, tensor_sha256
from sarob_audit.core.grid import Grid
from sarob_audit.core.layer import AbstractionLayer
from sarob_audit.core.policy import AbstractPolicy, ActionKind, ActionSpec, Policy

__all__ = [
    "AbstractPolicy",
    "AbstractionLayer",
    "ActionKind",
    "ActionSpec",
    "Grid",
    "Policy",
    "load",
    "save",
    "tensor_sha256",
]
