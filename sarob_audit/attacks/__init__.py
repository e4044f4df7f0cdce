"""Attacks inside seeded episodes, checked against the exact certificates.

One module per attack (``gaussian``, ``uniform`` (random noise), ``pgd``, ``mad``, ``critic``,
``rs``, ``rs_mad``, ``cell``), their settings classes (:mod:`.configs`), one declaration per
attack (:mod:`.catalog`: kind, settings, builder, summary; free of torch so that ``attack --help``
stays quick), a small interface (:mod:`.interface`), the shared
gradient search with BPDA (:mod:`.gradient`), the episode runner (:mod:`.episodes`), the
consistency check (:mod:`.consistency`), the suite loader (:mod:`.suite`), the result model
(:mod:`.report`) and its typed document (:mod:`.document`, free of torch). The entry points::

    from sarob_audit.attacks import parse, load_suite, run_attacks, attack_document

    specs = parse("pgd", "eps=0.01|0.03,steps=50") + parse("gaussian", "sigma=0.02")
    threat = ThreatModel.for_policy(policy, "inf")     # from sarob_audit.core.threat
    report = run_attacks(policy, specs, episodes=20, seed=0, threat=threat)
    doc = attack_document(report)        # the sarob-audit/attack JSON document
"""

from sarob_audit.lazy import lazy_exports

#: Public name -> the module that defines it; loaded on first use, so that the light modules
#: (:mod:`.kinds`, :mod:`.settings`, :mod:`.configs`) import without torch.
_HOMES = {
    "CATALOG": "sarob_audit.attacks.catalog",
    "REGISTRY": "sarob_audit.attacks.catalog",
    "SCHEMA": "sarob_audit.attacks.document",
    "SCHEMA_VERSION": "sarob_audit.attacks.document",
    "AttackKind": "sarob_audit.attacks.kinds",
    "AttackRecord": "sarob_audit.attacks.document",
    "AttackReport": "sarob_audit.attacks.report",
    "AttackSpec": "sarob_audit.attacks.settings",
    "RunResult": "sarob_audit.attacks.report",
    "Suite": "sarob_audit.attacks.suite",
    "attack_document": "sarob_audit.attacks.report",
    "load_suite": "sarob_audit.attacks.suite",
    "parse": "sarob_audit.attacks.catalog",
    "run_attacks": "sarob_audit.attacks.run",
}


__getattr__, __dir__ = lazy_exports(globals(), _HOMES)


__all__ = [
    "CATALOG",
    "REGISTRY",
    "SCHEMA",
    "SCHEMA_VERSION",
    "AttackKind",
    "AttackRecord",
    "AttackReport",
    "AttackSpec",
    "RunResult",
    "Suite",
    "attack_document",
    "load_suite",
    "parse",
    "run_attacks",
]
