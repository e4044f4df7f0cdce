"""The report's content as plain blocks, shared by the Markdown and HTML renderers.

:func:`layout` turns an :class:`AuditReport` into seven numbered sections of text, tables and
figure slots, in the report's fixed order. The renderers only format these blocks, so the two
formats always say the same thing: Markdown prints a figure slot as its text alternative and
data table, HTML draws the figure next to them.

Numbers are shown at one precision everywhere (the precision gates compare at): fractions as
percentages with one decimal, returns with one decimal, certificates and states with four
significant digits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sarob_audit.core.threat import NORM_LABELS
from sarob_audit.numbers import number
from sarob_audit.reports.figures import action_name, curve_key, slice_title
from sarob_audit.reports.model import AuditReport, MapSlice


# ----------------------------------------------------------------------- blocks
@dataclass(frozen=True)
class Text:
    """A paragraph; ``kind`` is ``p``, ``pass``, ``fail`` or ``code``."""

    text: str
    """The paragraph."""
    kind: str = "p"
    """How to show it."""


@dataclass(frozen=True)
class Table:
    """A table of text cells."""

    headers: tuple[str, ...]
    """Column headers."""
    rows: tuple[tuple[str, ...], ...]
    """Rows of cells."""
    align: str = ""
    """One letter per column, ``l`` or ``r`` (default: all left)."""
    caption: str | None = None
    """A short title above the table."""


@dataclass(frozen=True)
class Bullets:
    """A list of short items."""

    items: tuple[str, ...]
    """The items."""


@dataclass(frozen=True)
class FigureSlot:
    """Where a figure goes, with its text alternative and data table."""

    key: str
    """Which figure (see :func:`sarob_audit.reports.html.figure_for`)."""
    title: str
    """Caption."""
    alt: str
    """Text alternative describing what the figure shows."""
    table: Table | None
    """The data behind the figure, or a summary of it."""


@dataclass(frozen=True)
class Raw:
    """Raw text (JSON) behind a summary line, folded away until opened."""

    summary: str
    """The line shown while folded."""
    text: str
    """The raw text."""


Block = Text | Table | Bullets | FigureSlot | Raw


@dataclass(frozen=True)
class Section:
    """A numbered section of the report."""

    number: int
    """1 .. 7."""
    title: str
    """Heading."""
    anchor: str
    """Identifier for links (``verdict``, ``threat-model`` ...)."""
    blocks: tuple[Block, ...]
    """Content in order."""


# ------------------------------------------------------------------- formatting
def num(x: float | None, digits: int = 4) -> str:
    """Four significant digits without float noise (:func:`~sarob_audit.numbers.number`);
    ``-`` for a missing value."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return number(x, digits)


def pct(x: float | None) -> str:
    """A fraction as a percentage with one decimal."""
    return "-" if x is None or math.isnan(x) else f"{100 * x:.1f}%"


def ret(x: float) -> str:
    """A return with one decimal."""
    return "-" if math.isnan(x) else f"{x:.1f}"


def vec(v) -> str:
    """A state or witness: ``[0.1235, -0.003]``."""
    return "-" if v is None else "[" + ", ".join(num(x) for x in v) + "]"


def norm_label(norm: str) -> str:
    return NORM_LABELS.get(norm, f"l_{norm}")


def seeds_text(seeds) -> str:
    """``0-19`` for a run of three or more consecutive seeds, else the list; ``none`` if empty."""
    seeds = list(seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds)) or "none"


# ------------------------------------------------------------------- sections
def _verdict(r: AuditReport) -> Section:
    v = r.verdict
    failed = v.failed
    gates_failed = sum(not g.passed for g in v.gates)
    checks_failed = sum(not c.passed for c in v.checks)
    if failed:
        parts = []
        if gates_failed:
            parts.append(f"{gates_failed} of {len(v.gates)} gates failed")
        if checks_failed:
            parts.append(", ".join(f"the {c.name} check failed" for c in v.checks if not c.passed))
        head = Text("FAIL: " + "; ".join(parts) + ".", "fail")
    elif v.gates:
        head = Text(
            f"PASS: all {len(v.gates)} gates passed"
            + (" and every check held." if v.checks else "."),
            "pass",
        )
    else:
        head = Text(
            "PASS: no gate was given (--fail-under), and every check held."
            if v.checks
            else "No gate was given (--fail-under) and no check applies.",
            "pass",
        )
    rows = [
        ("FAIL" if not g.passed else "pass", g.metric, g.shown, f"{g.op} {g.threshold}")
        for g in v.gates
    ]
    rows += [
        ("FAIL" if not c.passed else "pass", f"{c.name} check", c.value, "0 violations (always on)")
        for c in v.checks
    ]
    rows.sort(key=lambda row: row[0] != "FAIL")  # every failing line first, as on the terminal
    blocks: list = [head]
    if rows:
        blocks.append(Table(("result", "gate", "value", "required"), tuple(rows), "llrl"))
    return Section(1, "Verdict", "verdict", tuple(blocks))


def _threat(r: AuditReport) -> Section:
    t = r.threat_model
    label = norm_label(t.norm)
    if t.weights_kind == "unit":
        weights = "unit: w = 1 in every dimension"
    elif t.weights_kind == "range":
        weights = f"range: w = U - L = {vec(t.weights)}"
    elif t.weights_kind == "std":
        weights = f"std: w = the state std the checkpoint records = {vec(t.weights)}"
    else:
        weights = f"custom: w = {vec(t.weights)}"
    actions = (
        "discrete: an action changes when the argmax changes"
        if t.tau is None
        else (f"continuous: actions within tau = {num(t.tau)} (l_inf) count as the same")
    )
    bpda = (
        ", ".join(t.bpda_attacks) + " (straight-through gradient through the abstraction layer)"
        if t.bpda_attacks
        else "none of the attacks run used a gradient"
    )
    if r.model.kind == "plain":
        bpda = "not used: the policy has no abstraction layer, gradient attacks use plain gradients"
    rows = (
        ("norm", f"{label}: ||delta|| = ||delta / w||_{'inf' if t.norm == 'inf' else t.norm}"),
        ("weights", weights),
        ("units of eps", t.units),
        ("actions", actions),
        ("out-of-bounds states", t.out_of_bounds),
        ("BPDA", bpda),
        (
            "episodes",
            f"{t.episodes} (seeds {seeds_text(t.seeds)}; episode i is reset with seed {t.seed} + i)",
        ),
        ("certified states", t.states_source),
    )
    return Section(2, "Threat model", "threat-model", (Table(("", ""), rows),))


#: Provenance entries whose value is a JSON object shown as its own table, with its title.
_PROVENANCE_TABLES = {
    "config": "training configuration",
    "robust": "certificate-guided term",
    "evaluation": "evaluation recorded at training",
    "final_metrics": "last logged training metrics",
}


def _json_value(text: str):
    """A provenance value: the JSON it holds, or the text itself."""
    import json

    if text[:1] in "{[":
        try:
            return json.loads(text)
        except ValueError:
            pass
    return text


def _cell(value) -> str:
    """A provenance value as a table cell: numbers without float noise, lists shortened."""
    import json

    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, (int, float)):
        return num(value) if isinstance(value, float) else str(value)
    if isinstance(value, (list, tuple)):
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return "[" + ", ".join(_cell(v) for v in value) + "]"
        return f"{len(value)} entries (see the raw provenance)"
    if isinstance(value, dict):
        return ", ".join(f"{k} {_cell(v)}" for k, v in value.items())
    return str(value)


def _provenance(m) -> tuple[Block, ...]:
    """The training provenance as tables: plain entries first, then one table per recorded
    object (configuration, robust term, evaluation, metrics), then the raw JSON, folded."""
    import json

    if not m.provenance:
        return (Text("No training provenance recorded."),)
    values = {k: _json_value(v) for k, v in m.provenance.items()}
    plain = tuple(
        (k, _cell(v))
        for k, v in values.items()
        if k not in _PROVENANCE_TABLES and k not in ("command", "versions")
    )
    blocks: list[Block] = [Table(("", ""), plain, caption="training")] if plain else []
    if "command" in values:
        blocks += [Text("Training command:"), Text(str(values["command"]), "code")]
    for key, caption in _PROVENANCE_TABLES.items():
        v = values.get(key)
        if isinstance(v, dict) and v:
            rows = tuple(
                (str(k), f"see {_PROVENANCE_TABLES[k]}" if k in _PROVENANCE_TABLES else _cell(x))
                for k, x in v.items()
            )
            blocks.append(Table(("setting", "value"), rows, "ll", caption))
    raw = json.dumps(values, indent=2, sort_keys=True)
    blocks.append(Raw("Raw provenance (JSON, as the checkpoint records it)", raw))
    return tuple(blocks)


def _card(r: AuditReport) -> Section:
    """The model card; a plain policy (no abstraction layer) lists its observations and its
    provenance in the one table, a layer policy its grid and provenance tables."""
    m, g = r.model, r.model.grid
    plain = g is None
    rows = [("checkpoint", m.checkpoint)]
    if plain:
        rows.append(("kind", "plain: no abstraction layer, the network reads raw observations"))
    rows += [
        ("environment", m.env_id or "not recorded"),
        ("algorithm", m.algorithm or "not recorded"),
        ("observations", m.observation or "not recorded")
        if plain
        else ("grid", f"{'x'.join(map(str, g.shape))} = {g.n_cells:,} cells"),
        ("actions", m.action_semantics),
        ("network", m.architecture),
        ("checkpoint SHA-256 (file)", m.file_sha256 or "not loaded from a file"),
        ("checkpoint SHA-256 (tensors)", m.tensor_sha256),
    ]
    if plain:
        rows += [(f"training: {k}", v) for k, v in m.provenance.items()] or [
            ("training", "no provenance recorded")
        ]
    rows.append(("versions", ", ".join(f"{k} {v}" for k, v in m.versions.items())))
    card = Table(("", ""), tuple(rows))
    command = (Text("Command that produced this report:"), Text(m.command, "code"))
    blocks = (card, *command) if plain else (card, _grid(g), *command, *_provenance(m))
    return Section(6, "Model card", "model-card", blocks)


def _grid(g) -> Table:
    """One row per grid dimension: its name, bounds, granularity and cells."""
    rows = tuple(
        (
            str(i),
            g.labels[i],
            num(g.low[i], 6),
            num(g.high[i], 6),
            num(g.granularity[i], 6),
            str(g.shape[i]),
        )
        for i in range(len(g.low))
    )
    return Table(("dim", "name", "low", "high", "granularity", "cells"), rows, "llrrrr", "grid")


def _quantiles(radii: np.ndarray) -> Table:
    qs = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)
    rows = []
    if len(radii):
        s = np.sort(radii)
        for q in qs:
            # The order statistic at rank ceil(q * n) (a value some state really has).
            k = min(len(s) - 1, max(0, math.ceil(q * len(s)) - 1))
            rows.append((f"{q:.0%}", num(float(s[k]))))
    return Table(("quantile", "certificate"), tuple(rows), "rr", "certificate quantiles")


def _rates(c, heading: str, rows, caption: str) -> Table:
    """A share of the states at each budget: ``rows`` are ``(eps, share)`` pairs."""
    return Table(
        ("eps", heading, "states"),
        tuple(
            (num(eps), pct(share), f"{round(share * c.states):,} of {c.states:,}")
            for eps, share in rows
        ),
        "rrr",
        caption,
    )


def _acr_table(c) -> Table:
    return _rates(
        c,
        "ACR@eps",
        ((a.eps, a.rate) for a in c.acr),
        "certified action rate (ACR@eps: share of states whose lower bound exceeds eps)",
    )


def _smallest(c, labels, bounds, no_witness) -> tuple[tuple[str, ...], ...]:
    """Rows of a smallest-certificate table: the state, its action, the cells ``bounds(s)``
    gives, and the witness (``no_witness``, a text or a function of the row, when there is
    none) with its action."""
    return tuple(
        (
            str(s.index),
            vec(s.state),
            action_name(s.action, labels),
            *bounds(s),
            vec(s.witness)
            if s.witness is not None
            else (no_witness(s) if callable(no_witness) else no_witness),
            action_name(s.witness_action, labels) if s.witness_action is not None else "-",
        )
        for s in c.smallest
    )


def _certificate_cell(s) -> tuple[str]:
    return (num(s.radius) + ("" if s.exact else f" (lower bound; upper bound {num(s.upper)})"),)


def _plain_certification(r: AuditReport) -> Section:
    """Certified intervals of a plain policy: lower and upper bounds in words, never exact."""
    c = r.certification
    label = norm_label(r.threat_model.norm)
    intro = Text(
        f"{c.states:,} visited states got certified intervals ({label}): a sound lower bound "
        "from bound propagation over the input box (with input splitting), and an upper bound, "
        "the distance of a verified adversarial example. No interval is exact; "
        f"{c.tight:,} of {c.states:,} meet within the stated tolerance (upper bound - lower "
        "bound <= 0.001 * upper bound). "
        f"Smallest lower bound {num(c.min)}, median {num(c.median)}, mean {num(c.mean)}."
        + (
            " For this norm the lower bound comes from the ball's bounding box: sound, loose."
            if r.threat_model.norm != "inf"
            else ""
        )
    )
    labels = r.model.action_labels
    upper = c.upper if c.upper is not None else np.full(len(c.radii), np.inf)
    low = Table(
        ("#", "state", "action", "lower bound", "upper bound", "witness", "witness action"),
        _smallest(c, labels, lambda s: (num(s.radius), num(s.upper)), "none found by the attack"),
        "rlrrrll",
        f"smallest lower bounds ({len(c.smallest)} of {c.states:,} states)",
    )
    finite = upper[np.isfinite(upper)]
    spread = Text(
        f"Upper bounds: {len(finite):,} of {c.states:,} states have a verified adversarial "
        f"example; median upper bound {num(float(np.median(finite)) if len(finite) else None)}."
    )
    return Section(3, "Certification", "certification", (intro, _acr_table(c), spread, low))


def _certification(r: AuditReport) -> Section:
    c = r.certification
    if c.kind == "plain":
        return _plain_certification(r)
    label = norm_label(r.threat_model.norm)
    how = "exactly" if c.exact else f"({c.not_exact} as lower bounds)"
    if not c.exact and c.strategy == "bab":
        how = f"({c.not_exact} as certified intervals: lower bound <= certificate <= upper bound)"
    intro = Text(
        f"{c.states:,} visited states certified {how} with the {c.strategy} strategy ({label}). "
        f"Smallest certificate {num(c.min)}, median {num(c.median)}, mean {num(c.mean)}. "
        "A state is certified at eps when its certificate exceeds eps: then no perturbation with "
        "||delta|| <= eps changes its action."
    )
    fractions = _rates(
        c, "certified", ((a.eps, a.fraction) for a in c.certified), "certified fraction"
    )
    finite = c.radii[np.isfinite(c.radii)]
    inf_share = 1 - len(finite) / len(c.radii) if len(c.radii) else 0.0
    cdf = FigureSlot(
        "cdf",
        "Distribution of certificates over visited states",
        f"Step plot of the fraction of the {c.states:,} visited states whose {label} "
        f"certificate is at most x. Half of the states have a certificate of at most "
        f"{num(c.median)}; {pct(inf_share)} have no differing cell at all. Dashed lines mark "
        "the budgets "
        + ", ".join(f"{num(a.eps)} ({pct(a.fraction)} certified)" for a in c.certified)
        + ".",
        _quantiles(c.radii),
    )
    labels = r.model.action_labels
    low = Table(
        ("#", "state", "action", "certificate", "witness", "witness action"),
        _smallest(c, labels, _certificate_cell, _no_layer_witness),
        "rlrrll",
        f"smallest certificates ({len(c.smallest)} of {c.states:,} states)",
    )
    blocks = [intro, fractions, cdf, low]
    if c.acr:
        blocks.insert(2, _acr_table(c))
    return Section(3, "Certification", "certification", tuple(blocks))


def _no_layer_witness(s) -> str:
    """Why a smallest-certificate row of a layer policy has no witness."""
    return "none: no cell differs" if s.exact else "none found within the budget"


def _cert_summary(s: MapSlice) -> Table:
    v = s.certificates
    finite = v[np.isfinite(v)]
    rows = (
        ("cells", f"{v.size:,}"),
        ("smallest", num(float(finite.min())) if finite.size else "-"),
        ("median (finite)", num(float(np.median(finite))) if finite.size else "-"),
        ("largest (finite)", num(float(finite.max())) if finite.size else "-"),
        ("no differing cell (inf)", pct(1 - finite.size / v.size) if v.size else "-"),
    )
    return Table(("statistic", "value"), rows, "lr", "heatmap summary")


def _action_counts(s: MapSlice, labels, discrete: bool) -> Table:
    if not discrete:
        a = s.actions
        rows = (
            ("min", num(float(a.min()))),
            ("median", num(float(np.median(a)))),
            ("max", num(float(a.max()))),
        )
        return Table(("first action component", "value"), rows, "lr", "actions on the slice")
    values, counts = np.unique(s.actions, return_counts=True)
    regions = (
        {}
        if s.regions is None
        else {int(a): len(np.unique(s.regions[s.actions == a])) for a in values}
    )
    rows = tuple(
        (action_name(int(a), labels), f"{int(n):,}", str(regions.get(int(a), "-")))
        for a, n in zip(values, counts)
    )
    return Table(
        ("action", "cells", "regions meeting the slice"), rows, "lrr", "actions on the slice"
    )


def _maps(r: AuditReport) -> Section:
    mp = r.maps
    if mp is None:
        why = [n.text for n in r.notes if n.text.startswith("Maps were not drawn")]
        return Section(4, "Maps", "maps", (Text(why[0] if why else "Maps were not drawn."),))
    blocks: list = [Text(f"Shown: {mp.dims_reason}.")]
    for k, s in enumerate(mp.slices):
        blocks += _slice_slots(r, k, s)
    if mp.ball is not None:
        blocks.append(_ball_slot(mp.ball, r.model.action_labels))
    if mp.regions:
        blocks.append(
            Table(
                ("region", "action", "cells"),
                tuple(
                    (str(g.id), action_name(g.action, r.model.action_labels), f"{g.size:,}")
                    for g in mp.regions
                ),
                "rlr",
                f"largest same-action regions ({mp.region_count:,} in the whole grid)",
            )
        )
    return Section(4, "Maps", "maps", tuple(blocks))


def _slice_slots(r: AuditReport, k: int, s: MapSlice) -> list[FigureSlot]:
    """The action map of slice ``k``, and its certificate heatmap when it was computed."""
    card = r.model
    discrete = r.threat_model.action_kind == "discrete"
    x, y = card.grid.labels[s.dims[0]], card.grid.labels[s.dims[1]]
    where = slice_title(s)
    through = f" through state #{s.through}" if s.through is not None else ""
    plane = f"{x} against {y}" + (f", with {where}" if where else "") + through
    state = {c.index: c for c in r.certification.smallest}.get(s.through)
    mark = f" The cross marks state #{s.through} at {vec(state.state)}." if state else ""
    present = len(np.unique(s.actions)) if discrete else None
    slots = [
        FigureSlot(
            f"actions-{k}",
            f"Action map: {plane}",
            f"Map of the action of each of the {s.actions.size:,} cells of the plane {plane}; "
            + (
                f"{present} different actions appear and black lines separate same-action regions."
                if discrete
                else "colour is the first action component."
            )
            + mark,
            _action_counts(s, card.action_labels, discrete),
        )
    ]
    if s.certificates is not None:
        finite = s.certificates[np.isfinite(s.certificates)]
        slots.append(
            FigureSlot(
                f"certificates-{k}",
                f"Certificate heatmap: {plane}",
                f"Heatmap of the {norm_label(r.threat_model.norm)} certificate of each cell "
                f"centre of the plane {plane}, dark for small and light for large; the smallest is "
                + (num(float(finite.min())) if finite.size else "-")
                + (
                    "; grey cells have an infinite certificate (no cell of another action exists)"
                    if finite.size < s.certificates.size
                    else ""
                )
                + ".",
                _cert_summary(s),
            )
        )
    return slots


def _ball_slot(b, labels) -> FigureSlot:
    """The close-up of the drawn state with its l_inf and l_2 certificate balls."""
    i, j = b.dims
    xw = "none" if b.witness_inf is None else vec((b.witness_inf[i], b.witness_inf[j]))
    x2 = "none" if b.witness_2 is None else vec((b.witness_2[i], b.witness_2[j]))
    return FigureSlot(
        "ball",
        f"State #{b.index} with its certificate balls",
        f"Close-up of state #{b.index} at {vec((b.state[i], b.state[j]))} (action "
        f"{action_name(b.action, labels)}) in the plane of dimensions {i} and "
        f"{j}: the l_inf ball (square) of radius {num(b.radius_inf)} touches the nearest "
        f"differing cell at {xw}, the l_2 ball (ellipse for unequal weights) of radius "
        f"{num(b.radius_2)} at {x2}.",
        Table(
            ("norm", "certificate", "witness"),
            (
                ("l_inf", num(b.radius_inf), vec(b.witness_inf)),
                ("l_2", num(b.radius_2), vec(b.witness_2)),
            ),
            "lrl",
            "certificates of the drawn state",
        ),
    )


def _attacks(r: AuditReport) -> Section:
    a = r.attacks
    if a is None:
        return Section(5, "Attacks", "attacks", (Text("No attack was run."),))
    rows = tuple(
        (
            row.label,
            ret(row.mean) + " ± " + ret(row.std),
            ret(row.min),
            pct(row.action_change_rate),
            num(row.mean_perturbation),
            "yes" if row.bpda else "no",
        )
        for row in a.rows
    )
    table = Table(
        (
            "attack",
            "return (mean ± std)",
            "worst episode",
            "action changed",
            "mean ||delta||",
            "BPDA",
        ),
        rows,
        "lrrrrl",
        f"{r.threat_model.episodes} seeded episodes per row; suite: {a.suite}",
    )
    blocks: list = [table]
    curves = [row for row in a.rows if row.budget is not None]
    if curves:
        keys = list(dict.fromkeys(curve_key(row) for row in curves))
        blocks.append(
            FigureSlot(
                "returns",
                "Return against the budget",
                "Mean accumulated reward with one-standard-deviation error bars against the "
                "attack budget for "
                + ", ".join(keys)
                + "; the black line and band are the unperturbed return. The numbers are "
                "in the attack table above.",
                None,
            )
        )
    blocks.append(
        Text(
            ("Consistency check passed: " if a.consistency.passed else "Consistency check FAILED: ")
            + a.consistency.detail
            + ".",
            "pass" if a.consistency.passed else "fail",
        )
    )
    return Section(5, "Attacks", "attacks", tuple(blocks))


def _notes(r: AuditReport) -> Section:
    items = tuple(("Warning: " if n.level == "warning" else "") + n.text for n in r.notes)
    return Section(7, "Notes", "notes", (Bullets(items),) if items else (Text("Nothing to note."),))


def layout(report: AuditReport) -> tuple[Section, ...]:
    """The seven sections of a report, in order: the results (verdict, threat model,
    certification, maps, attacks) before the model card and the notes."""
    return (
        _verdict(report),
        _threat(report),
        _certification(report),
        _maps(report),
        _attacks(report),
        _card(report),
        _notes(report),
    )
