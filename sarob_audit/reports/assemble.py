"""Turn an audit's result into an :class:`AuditReport` (pure: typed results in, report out).

Every number of the certification and attack sections is copied from the
:class:`~sarob_audit.audit.results.AuditResult`, never recomputed: a report made from saved
``certify --json`` and ``attack --json`` output (decoded into the same record types) shows
exactly their numbers. Wall times go to :attr:`AuditReport.volatile`.
"""

from __future__ import annotations

import dataclasses
import json
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from sarob_audit.attacks.document import AttackRecord, AttackRowRecord
from sarob_audit.attacks.kinds import AttackKind
from sarob_audit.audit.labels import action_labels, state_labels
from sarob_audit.audit.results import AuditResult, Note
from sarob_audit.certify.document import (
    ACR_DEFINITION,
    OUT_OF_BOUNDS,
    PLAIN_INTERVAL,
    AcrAt,
    CertifyRecord,
    not_exact_note,
)
from sarob_audit.core.threat import NORM_LABELS, Norm
from sarob_audit.errors import ConfigError
from sarob_audit.reports.content import seeds_text
from sarob_audit.reports.gates import Gate, evaluate
from sarob_audit.reports.model import (
    AttackRow,
    Attacks,
    AuditReport,
    Certification,
    Check,
    GateResult,
    GridInfo,
    ModelCard,
    ThreatSection,
    Verdict,
)
from sarob_audit.serialize import decode, library_versions


# ------------------------------------------------------------------ model card
def describe_arch(arch: dict | None) -> str:
    """``MLP 4-64-64-3, relu`` for an MLP spec; the spec as JSON otherwise."""
    if not arch:
        return "not recorded"
    if arch.get("type") == "mlp":
        sizes = "-".join(str(s) for s in arch.get("sizes", []))
        return f"MLP {sizes}, {arch.get('activation', 'relu')}"
    return json.dumps(arch, sort_keys=True)


def _text(value) -> str:
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


def model_card(card: dict, *, checkpoint: str, command: str, file_sha: str | None) -> ModelCard:
    """The report's model card from a document's ``model`` entry."""
    grid = card["grid"]
    plain = grid is None
    n = len(card["observation"]["low"]) if plain else len(grid["low"])
    recorded = card.get("provenance") or {}
    provenance = {str(k): _text(v) for k, v in recorded.items()}
    arch = describe_arch(card.get("arch"))
    extras = card.get("extras") or {}
    if extras:
        arch += "; also " + ", ".join(
            f"{k} ({describe_arch(v.get('arch'))})" for k, v in extras.items()
        )
    action = card.get("action") or {}
    names = action.get("labels") or action_labels(card.get("env_id"))
    dims = list(state_labels(card.get("env_id"), n) or (f"s{i}" for i in range(n)))
    algorithm = recorded.get("algorithm") or recorded.get("algo")
    return ModelCard(
        checkpoint=checkpoint,
        env_id=card.get("env_id"),
        algorithm=str(algorithm) if algorithm else None,
        grid=None if plain else decode(GridInfo, {**grid, "labels": dims}, "model.grid"),
        kind="plain" if plain else "layer",
        observation=_observation_text(card["observation"]) if plain else None,
        action_semantics=str(action.get("semantics", "not recorded")),
        action_labels=tuple(names) if names else None,
        architecture=arch,
        provenance=provenance,
        tensor_sha256=str(card.get("sha256")),
        file_sha256=file_sha,
        versions=library_versions(),
        command=command,
    )


#: The report's note on a plain policy's certificates.
PLAIN_NOTE = (
    "The policy has no abstraction layer (a plain policy), so each state gets a "
    + PLAIN_INTERVAL
    + ". No number here is exact; attacks used plain input gradients (no BPDA), and maps of "
    "grid cells are not drawn. " + ACR_DEFINITION + "."
)


def _observation_text(obs: dict) -> str:
    def bound(v, fill):
        return fill if v is None else f"{float(v):g}"

    low = ", ".join(bound(v, "-inf") for v in obs["low"])
    high = ", ".join(bound(v, "inf") for v in obs["high"])
    return f"{obs['shape'][0]}-D raw observations, bounds low [{low}] high [{high}]"


# ---------------------------------------------------------------- certification
def _copy(section, record, **others):
    """A ``section`` whose fields are ``record``'s attributes of the same names, except ``others``."""
    names = [f.name for f in dataclasses.fields(section) if f.name not in others]
    return section(**{name: getattr(record, name) for name in names}, **others)


def certification(rec: CertifyRecord) -> Certification:
    """The certification section: the certify record's numbers, unchanged."""
    return _copy(
        Certification,
        rec,
        radii=rec.radius,
        acr=rec.acr or tuple(AcrAt(c.eps, c.fraction) for c in rec.certified),
    )


# ---------------------------------------------------------------------- attacks
def _attack_row(r: AttackRowRecord) -> AttackRow:
    clean = r.attack == "clean"
    key = None if clean else AttackKind(r.attack).budget_key
    budget = None if clean else r.budget
    return _copy(AttackRow, r, params=r.numeric_settings, budget_name=key, budget=budget)


def attacks(rec: AttackRecord) -> Attacks:
    """The attack section: the attack record's numbers, unchanged (clean row first)."""
    rows = tuple(_attack_row(r) for r in rec.rows)
    violations, checked = rec.violations, rec.checked_steps
    if violations == 0:
        detail = (
            "no attack changed an action with a perturbation smaller than the state's certificate"
        )
        if checked is not None:
            against = (
                "the lower bounds of certified intervals"
                if rec.certificate_strategy == "plain"
                else "exact certificates"
            )
            detail += f" ({checked:,} action changes checked against {against})"
    else:
        detail = (
            f"{violations} perturbed steps changed an action with a perturbation smaller than the "
            "state's certificate: this is a bug in the certificate or the attack"
        )
    return Attacks(
        suite=rec.suite or "attacks given on the command line",
        rows=rows,
        consistency=Check("consistency", violations == 0, f"{violations} violations", detail),
        warnings=rec.warnings,
    )


# ------------------------------------------------------------------ threat model
def check_compatible(cert: CertifyRecord, att: AttackRecord) -> None:
    """Raise :class:`ConfigError` unless certificates and attacks share norm and weights."""
    a, b = cert.threat, att.threat
    if b.norm is not a.norm:
        raise ConfigError(
            f"the certify document uses norm {a.norm.value} but the attack document uses "
            f"{b.norm.value}: produce both with the same --norm"
        )
    if b.weights and (len(a.weights) != len(b.weights) or not np.allclose(a.w, b.w, rtol=1e-12)):
        raise ConfigError(
            "the certify and attack documents use different norm weights: "
            "produce both with the same --weights"
        )


def threat_section(cert: CertifyRecord, att: AttackRecord | None) -> ThreatSection:
    """The threat model section, from the certificates (and the attacks)."""
    src, states = cert.states_source, cert.states
    if src.is_episodes:
        episodes, seed, seeds = src.episodes, src.seed, src.seeds
        where = (
            f"{states:,} states visited in {episodes} seeded episodes of {src.env_id} "
            f"(seeds {seeds_text(seeds)})"
        )
    else:
        where = f"{states:,} states from the file {src.path or 'given on the command line'}"
        episodes, seed, seeds = 0, 0, ()
    if att is not None:
        episodes, seed, seeds = att.episodes, att.seed, att.seeds
    discrete = (cert.model.get("action") or {}).get("kind") == "discrete"
    tm = cert.threat
    return ThreatSection(
        norm=tm.norm.value,
        weights=tm.weights,
        weights_kind=tm.weights_kind.value,
        units=tm.eps_meaning,
        action_kind="discrete" if discrete else "continuous",
        tau=None if discrete else tm.tau,  # shown for continuous actions only
        out_of_bounds=(
            "not applicable: a plain policy reads raw observations (no grid, no clamping)"
            if cert.kind == "plain"
            else OUT_OF_BOUNDS
        ),
        bpda_attacks=att.bpda_attacks if att is not None else (),
        episodes=episodes,
        seed=seed,
        seeds=seeds,
        states_source=where,
    )


# ------------------------------------------------------------------------ notes
def _pairing_notes(cert: CertifyRecord, att: AttackRecord | None) -> list[Note]:
    """The attack run's own notes, and a warning when it replayed other episodes."""
    if att is None:
        return []
    notes = [Note("info", n) for n in att.notes]
    src = cert.states_source
    if src.is_episodes and (src.episodes, src.seed) != (att.episodes, att.seed):
        notes.append(
            Note(
                "warning",
                f"The certified states come from {src.episodes} episodes with "
                f"seed {src.seed}, the attacks ran {att.episodes} "
                f"episodes with seed {att.seed}.",
            )
        )
    return notes


def _notes(
    cert: Certification, tm: ThreatSection, att: Attacks | None, extra: list[Note]
) -> tuple[Note, ...]:
    notes = list(extra)
    if cert.kind == "plain":
        notes.append(Note("info", PLAIN_NOTE))
    elif cert.not_exact:
        notes.append(Note("warning", not_exact_note(cert.strategy, cert.not_exact) + "."))
    if cert.kind != "plain":
        notes.append(
            Note(
                "info",
                "A witness is the closest point of the nearest cell whose action differs; its "
                "distance equals the certificate up to one ulp per coordinate, because a cell's "
                "upper edge belongs to the next cell.",
            )
        )
    if tm.norm != Norm.INF.value:
        notes.append(
            Note(
                "info",
                f"{NORM_LABELS.get(tm.norm, tm.norm)} certificates are rounded down by a few "
                "ulps so that float summation in another order can never make them optimistic.",
            )
        )
    if tm.tau is not None:
        notes.append(
            Note(
                "info",
                f"Continuous actions count as the same action within tau = {tm.tau:g} (l_inf).",
            )
        )
    if att is None:
        notes.append(Note("info", "No attack was run, so the report has no attack results."))
    else:
        notes.extend(Note("warning", w) for w in att.warnings)
        if not att.consistency.passed:
            notes.append(Note("warning", f"Consistency check failed: {att.consistency.detail}."))
    return tuple(notes)


# ----------------------------------------------------------------------- report
def assemble(
    result: AuditResult, *, checkpoint: str, command: str, gates: tuple[Gate, ...] = ()
) -> AuditReport:
    """The report of one audit's result, with ``gates`` evaluated against it.

    Args:
        result: what the audit computed (or read from saved documents).
        checkpoint: the checkpoint as the user named it (shown in the model card).
        command: the command line that produced the report.
        gates: CI gates to evaluate.
    """
    cert_rec, att_rec = result.certification, result.attacks
    if att_rec is not None:
        check_compatible(cert_rec, att_rec)
    card = model_card(
        cert_rec.model, checkpoint=checkpoint, command=command, file_sha=result.file_sha256
    )
    cert = certification(cert_rec)
    tm = threat_section(cert_rec, att_rec)
    att = attacks(att_rec) if att_rec is not None else None
    timing = {**result.timing, "certify_document_s": cert_rec.seconds}
    if att_rec is not None:
        timing["attack_document"] = att_rec.timing
    extra = [*result.notes, *_pairing_notes(cert_rec, att_rec)]
    report = AuditReport(
        title=Path(checkpoint).stem if checkpoint.endswith(".pt") else checkpoint,
        verdict=Verdict(gates=(), checks=(att.consistency,) if att else ()),
        threat_model=tm,
        model=card,
        certification=cert,
        maps=result.maps,
        attacks=att,
        notes=_notes(cert, tm, att, extra),
        volatile={
            "generated_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "timing": timing,
        },
    )
    return with_gates(report, evaluate(report, gates))


def with_gates(report: AuditReport, gates: tuple[GateResult, ...]) -> AuditReport:
    """The same report with the given gate results (failing first) in its verdict."""
    verdict = dataclasses.replace(
        report.verdict, gates=tuple(sorted(gates, key=lambda g: g.passed))
    )
    return dataclasses.replace(report, verdict=verdict)
