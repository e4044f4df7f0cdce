"""CI gates: thresholds on report numbers that make ``sarob-audit report`` exit 1.

A gate is one string::

    gate      := metric op number
    metric    := "certified@" number              certified fraction at that eps (0 .. 1)
               | "min_certificate"                 smallest certificate of a visited state
               | name "[" selector "]"
    name      := "return"                          mean accumulated reward over episodes
               | "min_return"                      worst episode's accumulated reward
               | "change_rate"                     fraction of steps whose action changed (0 .. 1)
    selector  := "clean"                           the unperturbed episodes ("nominal" is the same)
               | attack (" " key "=" number)*      an attack kind such as pgd, and its settings
    op        := ">=" | ">" | "<=" | "<" | "=="    ("==": equal as displayed)

for example ``certified@0.01>=0.90``, ``return[pgd eps=0.05]>=-150`` or
``change_rate[gaussian sigma=0.02]<=0.1``. Spaces around the operator are allowed. A single
``=`` is refused (it could mean "at least" or "equal"): write ``>=`` or ``==``.

A value is compared **at the precision the report displays it**, so a gate never fails on a
digit nobody can see: fractions to 3 decimals, returns to 1 decimal, certificates to 4
significant digits. The displayed string is parsed back into a decimal and compared with the
threshold as written.

>>> g = parse_gate("certified@0.01 >= 0.90")
>>> g.metric, g.op, g.threshold
('certified@0.01', '>=', '0.90')
>>> shown(Metric.CERTIFIED, 0.89951), compare(shown(Metric.CERTIFIED, 0.89951), ">=", "0.90")
('0.900', True)
>>> parse_gate("return[nominal]>=-120").metric
'return[clean]'
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from decimal import Decimal
from enum import Enum

from sarob_audit.attacks.kinds import AttackKind
from sarob_audit.errors import UsageError
from sarob_audit.reports.model import AttackRow, AuditReport, GateResult

GRAMMAR = (
    "METRIC OP NUMBER such as certified@0.01>=0.9, min_certificate>0.005, "
    "return[pgd eps=0.05]>=-150 or change_rate[clean]<=0, with OP one of >= > <= < == "
    "(see docs/reports.md)"
)


class Metric(str, Enum):
    """The report numbers a gate can compare."""

    CERTIFIED = "certified"
    MIN_CERTIFICATE = "min_certificate"
    RETURN = "return"
    MIN_RETURN = "min_return"
    CHANGE_RATE = "change_rate"

    @property
    def needs_row(self) -> bool:
        """Whether the metric names an attack row."""
        return self in (Metric.RETURN, Metric.MIN_RETURN, Metric.CHANGE_RATE)


_FORMATS = {
    Metric.CERTIFIED: "{:.3f}",
    Metric.MIN_CERTIFICATE: "{:.4g}",
    Metric.RETURN: "{:.1f}",
    Metric.MIN_RETURN: "{:.1f}",
    Metric.CHANGE_RATE: "{:.3f}",
}


def shown(metric: Metric, value: float) -> str:
    """The value as the report displays it (``inf`` for infinity, ``nan`` when undefined)."""
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return _FORMATS[metric].format(value)


_OPS = {
    ">=": lambda a, b: a >= b,
    ">": lambda a, b: a > b,
    "<=": lambda a, b: a <= b,
    "<": lambda a, b: a < b,
    "==": lambda a, b: a == b,
}

#: The selector of the clean row, and the other word accepted for it.
CLEAN = "clean"
CLEAN_ALIASES = ("nominal",)

#: Selector words that name a row kind.
ROW_KINDS = (CLEAN, *(k.value for k in AttackKind))


def compare(shown_value: str, op: str, threshold: str) -> bool:
    """Compare a displayed value with a threshold as decimals (``nan`` never passes)."""
    if shown_value == "nan":
        return False
    return _OPS[op](Decimal(shown_value.replace("inf", "Infinity")), Decimal(threshold))


@dataclass(frozen=True)
class Selector:
    """Which attack row a gate refers to: a name and the parameters that must match."""

    attack: str
    """Attack kind (lower case, an :class:`AttackKind` value), or ``clean`` for the clean row."""
    params: tuple[tuple[str, float], ...]
    """``key=value`` pairs, for example ``(("eps", 0.05),)``."""

    def matches_setting(self, attack: str, params: dict[str, float]) -> bool:
        """Whether a row of this kind and these numeric settings is the one selected."""
        if attack.lower() != self.attack:
            return False
        for key, value in self.params:
            have = params.get(key)
            if have is None or not math.isclose(have, value, rel_tol=1e-9, abs_tol=1e-12):
                return False
        return True

    def describe(self) -> str:
        return " ".join([self.attack, *(f"{k}={v:g}" for k, v in self.params)])


@dataclass(frozen=True)
class Gate:
    """A parsed gate."""

    metric_kind: Metric
    """What is compared."""
    eps: float | None
    """``certified@EPS`` only: the budget."""
    selector: Selector | None
    """Attack metrics only: the row."""
    op: str
    """``>=``, ``>``, ``<=``, ``<`` or ``==``."""
    threshold: str
    """The threshold as written (a decimal number)."""

    @property
    def metric(self) -> str:
        if self.metric_kind is Metric.CERTIFIED:
            return f"certified@{self.eps:g}"
        if self.selector is not None:
            return f"{self.metric_kind.value}[{self.selector.describe()}]"
        return self.metric_kind.value

    @property
    def text(self) -> str:
        return f"{self.metric}{self.op}{self.threshold}"


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_GATE = re.compile(
    rf"^\s*(?P<metric>(?:[^<>=\[\]]|\[[^\]]*\])+?)\s*(?P<op>==|>=|<=|>|<|=)\s*(?P<num>{_NUMBER})\s*$"
)
_CERT = re.compile(rf"^certified\s*@\s*(?P<eps>{_NUMBER})$")
_ROW = re.compile(r"^(?P<name>[a-z_]+)\s*\[\s*(?P<sel>[^\]]*)\]$")
_PARAM = re.compile(rf"^(?P<key>[a-z_][a-z0-9_]*)=(?P<val>{_NUMBER})$")


def parse_gate(text: str) -> Gate:
    """Parse one gate string, or raise :class:`UsageError` naming it and the grammar."""

    def bad(why: str) -> UsageError:
        return UsageError(f"malformed gate {text!r}: {why}; expected {GRAMMAR}")

    m = _GATE.match(text or "")
    if not m:
        raise bad("no comparison with a number")
    metric, op, num = m.group("metric").strip().lower(), m.group("op"), m.group("num")
    if op == "=":
        raise UsageError(
            f"malformed gate {text!r}: '=' is ambiguous: write '>=' for at least "
            "or '==' for equal as displayed (see docs/reports.md)"
        )
    if (c := _CERT.match(metric)) is not None:
        eps = float(c.group("eps"))
        if not eps >= 0:
            raise bad(f"eps must be >= 0, got {eps:g}")
        return Gate(Metric.CERTIFIED, eps, None, op, num)
    if metric == Metric.MIN_CERTIFICATE.value:
        return Gate(Metric.MIN_CERTIFICATE, None, None, op, num)
    r = _ROW.match(metric)
    if r is None:
        raise bad(f"unknown metric {metric!r}")
    try:
        kind = Metric(r.group("name"))
    except ValueError:
        raise bad(f"unknown metric {r.group('name')!r}") from None
    if not kind.needs_row:
        raise bad(f"{kind.value} takes no [attack]")
    words = r.group("sel").split()
    if not words:
        raise bad("empty [attack]")
    attack = CLEAN if words[0] in CLEAN_ALIASES else words[0]
    if attack not in ROW_KINDS:
        raise bad(f"unknown attack {words[0]!r} (known: {', '.join(ROW_KINDS)})")
    if attack == CLEAN and len(words) > 1:
        raise bad(f"[{words[0]}] is the clean row and takes no settings")
    params: dict[str, float] = {}
    for word in words[1:]:
        p = _PARAM.match(word)
        if p is None:
            raise bad(f"{word!r} is not key=number")
        if p.group("key") in params:
            raise bad(f"{p.group('key')!r} is given twice")
        params[p.group("key")] = float(p.group("val"))
    return Gate(kind, None, Selector(attack, tuple(params.items())), op, num)


def parse_gates(texts) -> tuple[Gate, ...]:
    """Parse every gate of a command line (all before any work starts)."""
    return tuple(parse_gate(t) for t in texts or ())


def _select(gate: Gate, rows, tense: str) -> int:
    """Index of the one row of ``rows`` (``(attack, params, label)`` triples) that ``gate``
    selects, or :class:`UsageError`; ``tense`` is ``are`` or ``will be``."""
    hits = [
        i
        for i, (attack, params, _) in enumerate(rows)
        if gate.selector.matches_setting(attack, params)
    ]
    if len(hits) == 1:
        return hits[0]
    if not hits:
        known = ", ".join(label for _, _, label in rows)
        raise UsageError(f"gate {gate.text!r} matches no attack row: the rows {tense} {known}")
    raise UsageError(
        f"gate {gate.text!r} matches {len(hits)} rows ({', '.join(rows[i][2] for i in hits)}): "
        "add the budget, for example eps=0.05"
    )


def _row(report: AuditReport, gate: Gate) -> AttackRow:
    if report.attacks is None:
        raise UsageError(f"gate {gate.text!r} needs attack results, but no attack was run")
    rows = report.attacks.rows
    return rows[_select(gate, [(r.attack, r.params, r.label) for r in rows], "are")]


def check_planned_rows(gates, rows) -> None:
    """Before a run: every attack gate must select exactly one of the rows the run will have.

    ``rows`` are ``(attack, params, label)`` triples of the planned attack table (the clean row
    included), so a gate naming a budget the suite lacks fails before any work, not after it.
    """
    for gate in gates:
        if gate.selector is not None:
            _select(gate, rows, "will be")


def metric_value(report: AuditReport, gate: Gate) -> float:
    """The full-precision number a gate compares, or :class:`UsageError` if the report lacks it."""
    cert = report.certification
    if gate.metric_kind is Metric.CERTIFIED:
        frac = cert.fraction_at(gate.eps)
        if frac is None:
            have = ", ".join(f"{c.eps:g}" for c in cert.certified) or "none"
            raise UsageError(
                f"gate {gate.text!r}: the results hold certified fractions at eps {have} only: "
                "rerun without --from, or gate on one of those"
            )
        return frac
    if gate.metric_kind is Metric.MIN_CERTIFICATE:
        return float("nan") if cert.min is None else cert.min
    row = _row(report, gate)
    if gate.metric_kind is Metric.RETURN:
        return row.mean
    if gate.metric_kind is Metric.MIN_RETURN:
        return row.min
    if row.action_change_rate is None:
        raise UsageError(f"gate {gate.text!r}: the row {row.label} records no action-change rate")
    return row.action_change_rate


def evaluate(report: AuditReport, gates) -> tuple[GateResult, ...]:
    """Evaluate gates against a report; failing gates first, otherwise in the given order."""
    results = []
    for gate in gates:
        value = metric_value(report, gate)
        text = shown(gate.metric_kind, value)
        results.append(
            GateResult(
                text=gate.text,
                metric=gate.metric,
                op=gate.op,
                threshold=gate.threshold,
                value=value,
                shown=text,
                passed=compare(text, gate.op, gate.threshold),
            )
        )
    return tuple(sorted(results, key=lambda g: g.passed))
