"""Run certification, the maps and the attack suite, and assemble one :class:`AuditReport`.

The report never computes a certificate or an attack its own way. It calls the same library
functions as ``sarob-audit certify`` and ``sarob-audit attack``, turns their results into the
same JSON documents (:func:`~sarob_audit.certify.document.certify_document` and the attack
document), and reads every number it shows from those documents. Documents saved earlier by
``certify --json`` and ``attack --json`` can therefore stand in for a run
(:func:`run_audit`'s ``certify_doc`` and ``attack_doc``), and the report shows exactly their
numbers.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sarob_audit.audit.maps import build_maps
from sarob_audit.audit.states import visited_states
from sarob_audit.certify.certificate import Strategy, action_table, certify
from sarob_audit.certify.document import SCHEMA as CERTIFY_SCHEMA
from sarob_audit.certify.document import SCHEMA_VERSION as CERTIFY_VERSION
from sarob_audit.certify.document import certify_document
from sarob_audit.certify.norms import Norm
from sarob_audit.certify.strategy import DEFAULT_CELL_BUDGET, CertifyOptions
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError
from sarob_audit.progress import Progress, null_progress
from sarob_audit.reports import assemble
from sarob_audit.reports.gates import Gate, check_planned_rows, evaluate
from sarob_audit.reports.model import DEFAULT_EPS, AuditReport, Note
from sarob_audit.serialize import dumps


@dataclass(frozen=True)
class AuditConfig:
    """What to compute for a report (the command line's options, parsed)."""

    norm: Norm = Norm.INF
    """Norm of certificates and attacks."""
    weights: str | None = None
    """Norm weights as the user wrote them: None (1), ``"range"`` or comma-separated numbers."""
    eps: tuple[float, ...] = DEFAULT_EPS
    """Budgets at which the certified fraction is reported."""
    episodes: int = 20
    """Seeded episodes: their visited states are certified and every attack replays them."""
    seed: int = 0
    """Episode ``i`` is reset with ``seed + i``."""
    strategy: Strategy = Strategy.AUTO
    """Certification strategy (``auto`` sweeps grids small enough to sweep)."""
    tau: float | None = None
    """Continuous actions: override the policy's same-action tolerance."""
    cell_budget: int = DEFAULT_CELL_BUDGET
    """Local strategy: most cells evaluated per state."""
    top: int = 5
    """How many smallest-certificate states to list."""
    dims: tuple[int, int] | None = None
    """Grids with more than two dimensions: the pair of dimensions the maps show."""
    slices: int = 3
    """Grids with more than two dimensions: how many slices (one per chosen state)."""
    suite: Path | None = None
    """Attack suite file; None runs the default attacks (see :mod:`sarob_audit.audit.suite`)."""
    attacks: bool = True
    """Whether to run the attack suite at all."""
    gates: tuple[Gate, ...] = field(default_factory=tuple)
    """CI gates to evaluate."""

    @property
    def all_eps(self) -> tuple[float, ...]:
        """The budgets to certify at: :attr:`eps` plus every ``certified@EPS`` gate's eps."""
        extra = [g.eps for g in self.gates if g.eps is not None]
        return tuple(sorted({*self.eps, *extra}))


def normalise(doc: dict) -> dict:
    """A document as JSON would give it back: the report reads live and saved documents alike."""
    return json.loads(dumps(doc, indent=None))


def check_document(doc: dict, schema: str, version: int, what: str) -> dict:
    """Raise :class:`ConfigError` unless ``doc`` carries the expected schema and version."""
    if (
        not isinstance(doc, dict)
        or doc.get("schema") != schema
        or doc.get("schema_version") != version
    ):
        got = (
            (doc.get("schema"), doc.get("schema_version"))
            if isinstance(doc, dict)
            else type(doc).__name__
        )
        raise ConfigError(
            f"the {what} document has schema {got}, expected {schema!r} version {version}: "
            f"produce it with sarob-audit {what} --json"
        )
    return doc


def run_certification(
    policy: AbstractPolicy, config: AuditConfig, table: ActionTable | None, progress: Progress
) -> tuple[dict, np.ndarray]:
    """The certify document of the visited states (as ``certify --json`` would print it)."""
    states, source = visited_states(
        policy,
        config.episodes,
        config.seed,
        table=table,
        strategy=config.strategy,
        no_env_hint="pass --certify-json with certificates of given states",
    )
    certs = certify(
        policy,
        states,
        ThreatModel.for_policy(policy, config.norm, config.weights, config.tau),
        CertifyOptions(config.strategy, config.cell_budget),
        table=table,
        progress=progress,
    )
    doc = certify_document(
        policy,
        certs,
        eps=list(config.all_eps),
        source=source,
        weights_option=config.weights,
        top=config.top,
    )
    return doc, states


def run_attack_suite(
    policy: AbstractPolicy, config: AuditConfig, table: ActionTable | None, progress: Progress
) -> dict:
    """The attack document of the suite (as ``attack --json`` would print it)."""
    from sarob_audit.audit.suite import run_suite_document

    return run_suite_document(policy, config, table, progress)


def _out_of_bounds_note(policy: AbstractPolicy, states: np.ndarray) -> Note | None:
    low, high = policy.grid.low_array, policy.grid.high_array
    outside = np.any((states < low) | (states >= high), axis=1)
    count = int(outside.sum())
    if not count:
        return None
    return Note(
        "info",
        f"{count} of {len(states)} visited states lie outside the grid bounds (or on the upper "
        "bound) and were clamped into the edge cells, as the abstraction layer does.",
    )


def _check_gate_rows(policy: AbstractPolicy, config: AuditConfig, attack_doc: dict | None):
    """Attack gates must each select one row of the table-to-be, before any work starts."""
    from sarob_audit.audit.suite import document_rows, planned_rows

    if attack_doc is not None:
        check_planned_rows(config.gates, document_rows(attack_doc))
    elif config.attacks:
        check_planned_rows(config.gates, planned_rows(policy, config))


def run_audit(
    policy: AbstractPolicy,
    config: AuditConfig,
    *,
    checkpoint: str,
    command: str,
    certify_doc: dict | None = None,
    attack_doc: dict | None = None,
    progress: Progress | None = None,
) -> AuditReport:
    """Certify, draw the maps, attack, and assemble the report.

    Args:
        policy: the audited policy (loaded from ``checkpoint``).
        config: what to compute.
        checkpoint: the checkpoint as the user named it (shown in the model card).
        command: the command line that produced the report.
        certify_doc: a saved ``certify --json`` document to use instead of certifying.
        attack_doc: a saved ``attack --json`` document to use instead of attacking.
        progress: optional progress reporter.
    """
    progress = progress or null_progress()
    t0 = time.perf_counter()
    if attack_doc is not None:  # check given documents before any work
        attack_doc = assemble.check_attack_document(normalise(attack_doc))
        assemble.check_same_model(attack_doc, policy, "attack")
    if certify_doc is not None:
        certify_doc = check_document(
            normalise(certify_doc), CERTIFY_SCHEMA, CERTIFY_VERSION, "certify"
        )
        assemble.check_same_model(certify_doc, policy, "certify")
    _check_gate_rows(policy, config, attack_doc)
    timing: dict[str, float] = {}
    notes: list[Note] = []
    table = action_table(policy, config.strategy, progress=progress)
    if table is not None:
        timing["sweep_s"] = table.seconds

    if certify_doc is None:
        t = time.perf_counter()
        certify_doc, states = run_certification(policy, config, table, progress)
        timing["certify_s"] = time.perf_counter() - t
        note = _out_of_bounds_note(policy, states)
        if note:
            notes.append(note)
    certify_doc = normalise(certify_doc)

    t = time.perf_counter()
    maps, map_notes = build_maps(policy, table, certify_doc, dims=config.dims, slices=config.slices)
    timing["maps_s"] = time.perf_counter() - t
    notes.extend(map_notes)

    if attack_doc is None and config.attacks:
        t = time.perf_counter()
        attack_doc = normalise(run_attack_suite(policy, config, table, progress))
        timing["attacks_s"] = time.perf_counter() - t

    timing["total_s"] = time.perf_counter() - t0
    report = assemble.assemble(
        certify_doc,
        attack_doc,
        maps,
        checkpoint=checkpoint,
        command=command,
        file_sha256=assemble.file_sha256(policy),
        notes=tuple(notes),
        timing=timing,
    )
    return assemble.with_gates(report, evaluate(report, config.gates))
