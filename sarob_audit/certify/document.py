"""The certify result as one schema-versioned JSON document.

``sarob-audit certify --json`` prints it and ``sarob-audit report`` embeds it unchanged, so a
report's certification numbers are the certify numbers. Infinite radii are written ``"inf"``.
"""

from __future__ import annotations

import numpy as np

from sarob_audit.certify.certificate import Certificates
from sarob_audit.core.card import model_card
from sarob_audit.core.policy import AbstractPolicy

SCHEMA = "sarob-audit/certify"
SCHEMA_VERSION = 1

OUT_OF_BOUNDS = "clamped into the edge cells; edge-cell regions extend to infinity outwards"


def weights_kind(weights_option) -> str:
    if weights_option is None:
        return "unit"
    if isinstance(weights_option, str) and weights_option.strip().lower() == "range":
        return "range"
    return "custom"


def smallest(certs: Certificates, top: int) -> list[int]:
    """Indices of the ``top`` states with the smallest certificates (stable order)."""
    return [int(i) for i in np.argsort(certs.radius, kind="stable")[:top]]


def certify_document(
    policy: AbstractPolicy,
    certs: Certificates,
    *,
    eps: list[float],
    source: dict,
    weights_option=None,
    top: int = 5,
    regions=None,
) -> dict:
    """Everything certify computed, JSON-ready (numbers as computed, no rounding)."""
    rows = [
        {
            "index": i,
            "state": certs.states[i],
            "cell": certs.cells[i],
            "action": certs.actions[i],
            "radius": certs.radius[i],
            "exact": certs.exact[i],
            "witness": certs.witness[i] if certs.has_witness[i] else None,
            "witness_action": certs.witness_action[i] if certs.has_witness[i] else None,
        }
        for i in smallest(certs, top)
    ]
    return {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "model": model_card(policy),
        "threat_model": {
            "norm": certs.norm.value,
            "weights": certs.weights,
            "weights_kind": weights_kind(weights_option),
            "units": "eps is measured as ||delta / w||_p",
            "tau": certs.tau,
            "out_of_bounds": OUT_OF_BOUNDS,
        },
        "states_source": source,
        "strategy": certs.strategy.value,
        "exact": certs.all_exact,
        "summary": {
            **certs.summary(),
            "not_exact": int((~certs.exact).sum()),
            "certified": [{"eps": e, "fraction": certs.certified_fraction(e)} for e in eps],
        },
        "smallest": rows,
        "per_state": {
            "radius": certs.radius,
            "action": certs.actions,
            "exact": certs.exact,
            "cells_evaluated": certs.cells_evaluated,
        },
        "regions": None
        if regions is None
        else {"count": regions.count, "largest": regions.largest(10)},
        "timing": {"seconds": certs.seconds, "sweep_seconds": certs.sweep_seconds},
    }
