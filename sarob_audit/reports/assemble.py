"""Turn certify and attack documents into an :class:`AuditReport` (pure: documents in, report out).

Every number of the certification and attack sections is copied from the documents, never
recomputed: a report made from saved ``certify --json`` and ``attack --json`` output shows
exactly their numbers. Timing fields of the documents go to :attr:`AuditReport.volatile`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sarob_audit.certify.norms import NORM_LABELS
from sarob_audit.errors import ConfigError
from sarob_audit.reports.model import (
    AttackRow,
    Attacks,
    AuditReport,
    Certification,
    CertifiedAt,
    CertifiedState,
    Check,
    GateResult,
    GridInfo,
    Maps,
    ModelCard,
    Note,
    ThreatModel,
    Verdict,
)
from sarob_audit.serialize import from_json_number, library_versions

if TYPE_CHECKING:
    from sarob_audit.core.policy import AbstractPolicy

ATTACK_SCHEMA = "sarob-audit/attack"
ATTACK_VERSION = 1


# ------------------------------------------------------------------------ checks
def model_sha(policy: AbstractPolicy) -> str:
    from sarob_audit.core.checkpoint import policy_sha256

    return policy.source.sha256 if policy.source else policy_sha256(policy)


def check_same_model(doc: dict, policy: AbstractPolicy, what: str) -> None:
    """Raise :class:`ConfigError` when a document is about another model than ``policy``."""
    theirs = (doc.get("model") or {}).get("sha256")
    ours = model_sha(policy)
    if theirs != ours:
        raise ConfigError(
            f"the {what} document is about the model with tensor SHA-256 {str(theirs)[:12]}..., "
            f"but MODEL has {ours[:12]}...: pass the checkpoint the document was made from"
        )


def check_attack_document(doc: dict) -> dict:
    """Raise :class:`ConfigError` unless ``doc`` is an attack document this version reads."""
    if not isinstance(doc, dict) or (doc.get("schema"), doc.get("schema_version")) != (
        ATTACK_SCHEMA,
        ATTACK_VERSION,
    ):
        got = (
            (doc.get("schema"), doc.get("schema_version"))
            if isinstance(doc, dict)
            else type(doc).__name__
        )
        raise ConfigError(
            f"the attack document has schema {got}, expected {ATTACK_SCHEMA!r} version "
            f"{ATTACK_VERSION}: produce it with sarob-audit attack --json"
        )
    return doc


def file_sha256(policy: AbstractPolicy) -> str | None:
    """SHA-256 of the checkpoint file's bytes, when the policy was loaded from a file."""
    path = getattr(policy.source, "path", None)
    if path is None or not Path(path).is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ------------------------------------------------------------------ model card
def _defaults(env_id: str | None):
    from sarob_audit.envs.defaults import DEFAULTS

    return DEFAULTS.get(env_id or "")


def state_labels(env_id: str | None, n: int) -> tuple[str, ...] | None:
    """Names of the state dimensions from the environment's defaults, when they fit ``n``."""
    d = _defaults(env_id)
    names = None if d is None else d.state_labels
    return tuple(names) if names and len(names) == n else None


def action_labels(env_id: str | None) -> tuple[str, ...] | None:
    """Names of the discrete actions from the environment's defaults."""
    d = _defaults(env_id)
    return None if d is None or not d.action_labels else tuple(d.action_labels)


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
    n = len(grid["low"])
    provenance = {str(k): _text(v) for k, v in (card.get("provenance") or {}).items()}
    arch = describe_arch(card.get("arch"))
    extras = card.get("extras") or {}
    if extras:
        arch += "; also " + ", ".join(
            f"{k} ({describe_arch(v.get('arch'))})" for k, v in extras.items()
        )
    action = card.get("action") or {}
    labels = action.get("labels") or action_labels(card.get("env_id"))
    algorithm = (card.get("provenance") or {}).get("algorithm") or (
        card.get("provenance") or {}
    ).get("algo")
    return ModelCard(
        checkpoint=checkpoint,
        env_id=card.get("env_id"),
        algorithm=str(algorithm) if algorithm else None,
        grid=GridInfo(
            low=tuple(float(v) for v in grid["low"]),
            high=tuple(float(v) for v in grid["high"]),
            granularity=tuple(float(v) for v in grid["granularity"]),
            shape=tuple(int(v) for v in grid["shape"]),
            n_cells=int(grid["n_cells"]),
            labels=state_labels(card.get("env_id"), n) or tuple(f"s{i}" for i in range(n)),
        ),
        action_semantics=str(action.get("semantics", "not recorded")),
        action_labels=tuple(labels) if labels else None,
        architecture=arch,
        provenance=provenance,
        tensor_sha256=str(card.get("sha256")),
        file_sha256=file_sha,
        versions=library_versions(),
        command=command,
    )


# ---------------------------------------------------------------- certification
def _action(value):
    if isinstance(value, list):
        return tuple(from_json_number(v) for v in value)
    return int(value)


def _vector(value) -> tuple[float, ...] | None:
    return None if value is None else tuple(from_json_number(v) for v in value)


def _optional(value) -> float | None:
    return None if value is None else from_json_number(value)


def certification(doc: dict) -> Certification:
    """The certification section: the certify document's numbers, unchanged."""
    s = doc["summary"]
    rows = tuple(
        CertifiedState(
            index=int(r["index"]),
            state=_vector(r["state"]),
            cell=tuple(int(v) for v in r["cell"]),
            action=_action(r["action"]),
            radius=from_json_number(r["radius"]),
            exact=bool(r["exact"]),
            witness=_vector(r.get("witness")),
            witness_action=None
            if r.get("witness_action") is None
            else _action(r["witness_action"]),
        )
        for r in doc["smallest"]
    )
    return Certification(
        strategy=str(doc["strategy"]),
        exact=bool(doc["exact"]),
        not_exact=int(s.get("not_exact", 0)),
        states=int(s["states"]),
        min=_optional(s.get("min")),
        median=_optional(s.get("median")),
        mean=_optional(s.get("mean")),
        certified=tuple(
            CertifiedAt(from_json_number(c["eps"]), from_json_number(c["fraction"]))
            for c in s["certified"]
        ),
        radii=np.asarray(
            [from_json_number(v) for v in doc["per_state"]["radius"]], dtype=np.float64
        ),
        smallest=rows,
    )


# ---------------------------------------------------------------------- attacks
def _budget_key(attack: str) -> str | None:
    if attack == "clean":
        return None
    return "sigma" if attack == "gaussian" else "eps"


def _attack_row(r: dict) -> AttackRow:
    from sarob_audit.audit.suite import numeric_settings

    params = numeric_settings(r.get("settings") or {})
    key = _budget_key(str(r["attack"]))
    cons = r.get("consistency") or {}
    return AttackRow(
        attack=str(r["attack"]),
        label=str(r["label"]),
        params=params,
        budget_name=key,
        budget=None if key is None else from_json_number(r["budget"]),
        mean=from_json_number(r["mean"]),
        std=from_json_number(r["std"]),
        min=from_json_number(r["min"]),
        returns=tuple(from_json_number(v) for v in r["returns"]),
        action_change_rate=_optional(r.get("action_change_rate")),
        mean_perturbation=_optional(r.get("mean_perturbation")),
        bpda=bool(r.get("bpda", False)),
        violations=int(cons.get("violations", 0)),
    )


def attacks(doc: dict) -> Attacks:
    """The attack section: the attack document's numbers, unchanged (clean row first)."""
    rows = tuple(_attack_row(r) for r in [doc["clean"], *doc["results"], *doc.get("baselines", ())])
    cons = doc.get("consistency") or {}
    violations = int(cons.get("violations", sum(r.violations for r in rows)))
    checked = cons.get("checked_steps")
    if violations == 0:
        detail = (
            "no attack changed an action with a perturbation smaller than the state's certificate"
        )
        if checked is not None:
            detail += f" ({int(checked):,} action changes checked against exact certificates)"
    else:
        detail = (
            f"{violations} perturbed steps changed an action with a perturbation smaller than the "
            "state's certificate: this is a bug in the certificate or the attack"
        )
    return Attacks(
        suite=str(doc.get("suite") or "attacks given on the command line"),
        rows=rows,
        consistency=Check("consistency", violations == 0, f"{violations} violations", detail),
        warnings=tuple(str(w) for w in doc.get("warnings") or ()),
    )


# ------------------------------------------------------------------ threat model
def _units(norm: str, kind: str, weights) -> str:
    label = NORM_LABELS.get(norm, norm)
    if kind == "unit":
        return f"eps is the {label} norm of delta in the state's own units (w = 1)"
    if kind == "range":
        return (
            f"eps is the {label} norm of delta / (U - L): a fraction of each dimension's grid range"
        )
    return f"eps is the {label} norm of delta / w with w = {[round(float(w), 6) for w in weights]}"


def _seeds_text(seeds) -> str:
    seeds = list(seeds)
    if not seeds:
        return "none"
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def _check_compatible(cert: dict, att: dict) -> None:
    a, b = cert["threat_model"], att.get("threat_model") or {}
    if "norm" in b and str(b["norm"]) != str(a["norm"]):
        raise ConfigError(
            f"the certify document uses norm {a['norm']} but the attack document uses {b['norm']}: "
            "produce both with the same --norm"
        )
    if "weights" in b and not np.allclose(
        [from_json_number(v) for v in a["weights"]],
        [from_json_number(v) for v in b["weights"]],
        rtol=1e-12,
    ):
        raise ConfigError(
            "the certify and attack documents use different norm weights: "
            "produce both with the same --weights"
        )


def threat_model(cert: dict, att: dict | None, card: ModelCard, states: int) -> ThreatModel:
    """The threat model section, from the certify (and attack) document."""
    tm = cert["threat_model"]
    src = cert.get("states_source") or {}
    if src.get("kind") == "episodes":
        episodes, seed, seeds = (
            int(src["episodes"]),
            int(src["seed"]),
            tuple(int(s) for s in src["seeds"]),
        )
        where = (
            f"{states:,} states visited in {episodes} seeded episodes of {src.get('env_id')} "
            f"(seeds {_seeds_text(seeds)})"
        )
    else:
        where = f"{states:,} states from the file {src.get('path', 'given on the command line')}"
    if att is not None:
        episodes, seed = int(att["episodes"]), int(att["seed"])
        seeds = tuple(int(s) for s in att.get("seeds", ()))
    elif src.get("kind") != "episodes":
        episodes, seed, seeds = 0, 0, ()
    bpda = [str(label) for label in ((att or {}).get("bpda") or {}).get("attacks", ())]
    discrete = (cert["model"].get("action") or {}).get("kind") == "discrete"
    weights = tuple(from_json_number(v) for v in tm["weights"])
    return ThreatModel(
        norm=str(tm["norm"]),
        weights=weights,
        weights_kind=str(tm.get("weights_kind", "custom")),
        units=_units(str(tm["norm"]), str(tm.get("weights_kind")), weights),
        action_kind="discrete" if discrete else "continuous",
        tau=None if discrete else from_json_number(tm.get("tau", 0.0)),
        out_of_bounds=str(tm.get("out_of_bounds", "")),
        bpda_attacks=tuple(bpda),
        episodes=episodes,
        seed=seed,
        seeds=seeds,
        states_source=where,
    )


# ------------------------------------------------------------------------ notes
def _notes(
    cert: Certification, tm: ThreatModel, att: Attacks | None, extra: tuple[Note, ...]
) -> tuple[Note, ...]:
    notes = list(extra)
    if cert.not_exact:
        notes.append(
            Note(
                "warning",
                f"{cert.not_exact} certificates are sound lower bounds, not exact values "
                "(the local strategy's cell budget ran out): raise --cell-budget for exact values.",
            )
        )
    notes.append(
        Note(
            "info",
            "A witness is the closest point of the nearest cell whose action differs; its distance "
            "equals the certificate up to one ulp per coordinate, because a cell's upper edge "
            "belongs to the next cell.",
        )
    )
    if tm.norm != "inf":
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
    certify_doc: dict,
    attack_doc: dict | None,
    maps: Maps | None,
    *,
    checkpoint: str,
    command: str,
    file_sha256: str | None,
    notes: tuple[Note, ...] = (),
    timing: dict | None = None,
) -> AuditReport:
    """The report of normalised certify and attack documents (gates are added afterwards)."""
    if attack_doc is not None:
        _check_compatible(certify_doc, attack_doc)
    card = model_card(
        certify_doc["model"], checkpoint=checkpoint, command=command, file_sha=file_sha256
    )
    cert = certification(certify_doc)
    tm = threat_model(certify_doc, attack_doc, card, cert.states)
    att = attacks(attack_doc) if attack_doc is not None else None
    volatile_timing = dict(timing or {})
    volatile_timing["certify_document_s"] = (certify_doc.get("timing") or {}).get("seconds")
    if attack_doc is not None:
        volatile_timing["attack_document"] = attack_doc.get("timing")
    from datetime import datetime, timezone

    extra = list(notes)
    if attack_doc is not None:
        extra += [Note("info", str(n)) for n in attack_doc.get("notes") or ()]
        src = certify_doc.get("states_source") or {}
        if src.get("kind") == "episodes" and (src.get("episodes"), src.get("seed")) != (
            attack_doc.get("episodes"),
            attack_doc.get("seed"),
        ):
            extra.append(
                Note(
                    "warning",
                    f"The certified states come from {src.get('episodes')} episodes with "
                    f"seed {src.get('seed')}, the attacks ran {attack_doc.get('episodes')} "
                    f"episodes with seed {attack_doc.get('seed')}.",
                )
            )
    return AuditReport(
        title=Path(checkpoint).stem if checkpoint.endswith(".pt") else checkpoint,
        verdict=Verdict(gates=(), checks=(att.consistency,) if att else ()),
        threat_model=tm,
        model=card,
        certification=cert,
        maps=maps,
        attacks=att,
        notes=_notes(cert, tm, att, tuple(extra)),
        volatile={
            "generated_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "timing": volatile_timing,
        },
    )


def with_gates(report: AuditReport, gates: tuple[GateResult, ...]) -> AuditReport:
    """The same report with the given gate results (failing first) in its verdict."""
    verdict = dataclasses.replace(
        report.verdict, gates=tuple(sorted(gates, key=lambda g: g.passed))
    )
    return dataclasses.replace(report, verdict=verdict)
