"""Attacks inside seeded episodes, checked against the exact certificates.

One module per attack (``gaussian``, ``uniform`` (random noise), ``pgd``, ``mad``, ``critic``,
``rs``, ``rs_mad``, ``cell``) beside a small interface (:mod:`.interface`), the shared
gradient search with BPDA (:mod:`.gradient`), the episode runner (:mod:`.episodes`), the
consistency check (:mod:`.consistency`), the suite loader (:mod:`.suite`) and the result model
(:mod:`.report`). The entry points::

    from sarob_audit.attacks import parse, load_suite, run_attacks, attack_document

    specs = parse("pgd", "eps=0.01|0.03,steps=50") + parse("gaussian", "sigma=0.02")
    report = run_attacks(policy, specs, episodes=20, seed=0, norm="inf")
    doc = attack_document(report)        # the sarob-audit/attack JSON document
"""

from sarob_audit.attacks.interface import AttackKind, ThreatModel
from sarob_audit.attacks.registry import REGISTRY, parse
from sarob_audit.attacks.report import (
    SCHEMA,
    SCHEMA_VERSION,
    AttackReport,
    RunResult,
    attack_document,
)
from sarob_audit.attacks.run import run_attacks
from sarob_audit.attacks.settings import AttackSpec
from sarob_audit.attacks.suite import Suite, load_suite

__all__ = [
    "REGISTRY",
    "SCHEMA",
    "SCHEMA_VERSION",
    "AttackKind",
    "AttackReport",
    "AttackSpec",
    "RunResult",
    "Suite",
    "ThreatModel",
    "attack_document",
    "load_suite",
    "parse",
    "run_attacks",
]
