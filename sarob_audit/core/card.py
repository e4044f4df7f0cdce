"""The model card: what a checkpoint holds, as one JSON-safe dict.

``inspect`` prints it, and certify, attack and report documents embed it, so every output names
the exact model it is about (by the SHA-256 of its tensors).
"""

from __future__ import annotations

from sarob_audit.core.checkpoint import policy_sha256
from sarob_audit.core.policy import AbstractPolicy, PlainPolicy, is_plain

#: The card's ``layer`` line of a plain policy.
NO_LAYER = "none: the network reads the n raw observation values (a plain policy)"


def model_card(policy: AbstractPolicy | PlainPolicy) -> dict:
    """Kind, environment, grid (or observation box), action semantics, architecture,
    provenance and tensor hash. A plain policy's card has ``"grid": None`` and its
    ``"observation"``."""
    source = policy.source
    if is_plain(policy):
        where = {"grid": None, "observation": policy.observation.to_dict(), "layer": NO_LAYER}
    elif policy.grid.is_image:
        grid = policy.grid
        where = {
            "grid": {**grid.to_dict(), "cells_per_pixel": list(grid.channel_cells)},
            "layer": "2C channels: the C channels of cell lower bounds, then the C of upper bounds",
        }
    else:
        grid = policy.grid
        where = {
            "grid": {**grid.to_dict(), "shape": list(grid.shape), "n_cells": grid.n_cells},
            "layer": "2n inputs: the n cell lower bounds, then the n cell upper bounds",
        }
    return {
        "kind": policy.kind,
        "path": str(source.path) if source else None,
        "sha256": source.sha256 if source else policy_sha256(policy),
        "env_id": policy.env_id,
        **where,
        "action": {**policy.action.to_dict(), "semantics": policy.action.describe()},
        "arch": policy.arch,
        "extras": {name: {"arch": e.arch, **e.info} for name, e in policy.extras.items()},
        "provenance": policy.info,
    }
