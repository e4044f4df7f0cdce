"""The self-contained HTML report: one file, CSS and figures inline, no network requests.

Templates are Jinja2 with autoescaping on, so text from a checkpoint (labels, provenance) can
never become markup. The page carries a Content-Security-Policy that forbids every fetch except
inline styles and ``data:`` images (which inline SVG figures embed), so even a mistake could not
make it load anything.

Two pure functions: :func:`render_html` draws the figures and fills the page;
:func:`html_page` fills the page with figures already given as SVG text (tests use it with
placeholder figures).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from importlib import resources

import jinja2
from markupsafe import Markup

from sarob_audit.reports import figures
from sarob_audit.reports.content import (
    Bullets,
    FigureSlot,
    Raw,
    Section,
    Table,
    Text,
    layout,
    norm_label,
)
from sarob_audit.reports.model import AuditReport


def _align(t: Table, i: int) -> str:
    """CSS class of column ``i``: ``r`` for right-aligned numbers, else ``l``."""
    return "r" if i < len(t.align) and t.align[i] == "r" else "l"


@lru_cache(maxsize=1)
def _env() -> jinja2.Environment:
    folder = resources.files("sarob_audit.reports") / "templates"
    env = jinja2.Environment(
        loader=jinja2.FunctionLoader(lambda name: (folder / name).read_text(encoding="utf-8")),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )
    env.globals["align"] = _align
    return env


def _css() -> str:
    return (resources.files("sarob_audit.reports") / "templates" / "style.css").read_text(
        encoding="utf-8"
    )


def figure_keys(sections: tuple[Section, ...]) -> list[str]:
    """The figure slots of a layout, in order."""
    return [b.key for s in sections for b in s.blocks if isinstance(b, FigureSlot)]


def figure_for(report: AuditReport, key: str):
    """Draw the figure of one slot of :func:`~sarob_audit.reports.content.layout`."""
    label = norm_label(report.threat_model.norm)
    discrete = report.threat_model.action_kind == "discrete"
    card = report.model
    if key == "cdf":
        return figures.certificate_cdf(report.certification, label)
    if key == "returns":
        return figures.returns_curves(report.attacks)
    if key == "ball":
        return figures.ball_figure(report.maps.ball, report.maps.slices[0], card, discrete=discrete)
    kind, _, index = key.partition("-")
    s = report.maps.slices[int(index)]
    if kind == "actions":
        states = {c.index: c.state for c in report.certification.smallest}
        return figures.action_map(s, card, discrete=discrete, state=states.get(s.through))
    if kind == "certificates":
        return figures.certificate_heatmap(s, card, label)
    raise KeyError(f"no figure {key!r}")


def html_page(report: AuditReport, svgs: Mapping[str, str]) -> str:
    """The page for ``report``, each figure slot filled from ``svgs`` (key -> ``<svg>`` text)."""
    sections = layout(report)
    env = _env()
    blocks = env.get_template("blocks.html.j2").module

    def block(b) -> Markup:
        if isinstance(b, Text):
            return blocks.text(b)
        if isinstance(b, Table):
            return blocks.table(b)
        if isinstance(b, Bullets):
            return blocks.bullets(b)
        if isinstance(b, FigureSlot):
            return blocks.figure(b, Markup(svgs[b.key]))  # noqa: S704 - SVG that this package drew
        if isinstance(b, Raw):
            return blocks.raw(b)
        raise TypeError(f"unknown block {b!r}")

    from sarob_audit import __version__

    generated = report.volatile.get("generated_at")
    footer = f"Made by sarob-audit {__version__}" + (f" on {generated}." if generated else ".")
    return env.get_template("report.html.j2").render(
        title=report.title,
        passed=report.passed,
        sections=sections,
        block=block,
        css=Markup(_css()),  # noqa: S704 - the package's own stylesheet
        footer=footer,
    )


def render_html(report: AuditReport) -> str:
    """The whole report as one self-contained HTML page."""
    svgs = {}
    for key in figure_keys(layout(report)):
        fig = figure_for(report, key)
        svgs[key] = figures.figure_svg(fig, key)
    return html_page(report, svgs)
