"""GitHub-flavoured Markdown: ``report.md`` and the CI job summary (pure functions, text only).

Figures have no place in Markdown (job summaries strip images), so each figure slot is printed
as its text alternative and its data table. Text from the model (labels, provenance, the command
line) is escaped so it can neither break a table nor inject HTML.
"""

from __future__ import annotations

from sarob_audit.reports.content import Bullets, FigureSlot, Raw, Section, Table, Text, layout
from sarob_audit.reports.model import AuditReport

#: GitHub's limit on one step's job summary.
SUMMARY_LIMIT = 1024 * 1024


def escape(text: str) -> str:
    """Escape a cell or line of text: HTML specials, pipes and line breaks."""
    text = str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    for ch in ("\\", "|", "*", "`"):
        text = text.replace(ch, "\\" + ch)
    return text.replace("\r", " ").replace("\n", " ")


def table(t: Table) -> str:
    """A GFM pipe table (with its caption in bold above it)."""
    align = t.align or "l" * len(t.headers)
    rule = ["---:" if a == "r" else "---" for a in align]
    lines = []
    if t.caption:
        lines += [f"**{escape(t.caption)}**", ""]
    lines.append("| " + " | ".join(escape(h) for h in t.headers) + " |")
    lines.append("| " + " | ".join(rule) + " |")
    lines += ["| " + " | ".join(escape(c) for c in row) + " |" for row in t.rows]
    return "\n".join(lines)


def _block(b) -> str:
    if isinstance(b, Text):
        if b.kind == "code":
            fence = "````" if "```" in b.text else "```"
            return f"{fence}\n{b.text}\n{fence}"
        if b.kind in ("pass", "fail"):
            return f"**{escape(b.text)}**"
        return escape(b.text)
    if isinstance(b, Table):
        return table(b)
    if isinstance(b, Bullets):
        return "\n".join(f"- {escape(i)}" for i in b.items)
    if isinstance(b, FigureSlot):
        parts = [f"*Figure: {escape(b.title)}.* {escape(b.alt)}"]
        if b.table is not None:
            parts.append(table(b.table))
        return "\n\n".join(parts)
    if isinstance(b, Raw):
        fence = "````" if "```" in b.text else "```"
        return (
            f"<details><summary>{escape(b.summary)}</summary>\n\n"
            f"{fence}json\n{b.text}\n{fence}\n\n</details>"
        )
    raise TypeError(f"unknown block {b!r}")


def section(s: Section) -> str:
    return f"## {s.number}. {s.title}\n\n" + "\n\n".join(_block(b) for b in s.blocks)


def render_markdown(report: AuditReport) -> str:
    """The whole report as GitHub-flavoured Markdown."""
    head = f"# Robustness report: {escape(report.title)}"
    return "\n\n".join([head, *(section(s) for s in layout(report))]) + "\n"


def render_summary(report: AuditReport, limit: int = SUMMARY_LIMIT) -> str:
    """Markdown for a CI job summary: the report, cut at a section boundary to fit ``limit``.

    Empty when not even the title fits (the summary file is nearly full already).
    """
    head = f"# Robustness report: {escape(report.title)}"
    parts = [head]
    tail = "\n\n*The rest of this report is in report.md and index.html.*\n"
    if len((head + tail).encode()) > limit:
        return ""
    for s in layout(report):
        text = section(s)
        if len("\n\n".join([*parts, text]).encode()) + len(tail.encode()) > limit:
            return "\n\n".join(parts) + tail
        parts.append(text)
    return "\n\n".join(parts) + "\n"
