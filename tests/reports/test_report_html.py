"""HTML: the literal page of a fixed report, autoescaping, one self-contained file."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from sarob_audit.reports.content import layout
from sarob_audit.reports.html import figure_keys, html_page, render_html
from sarob_audit.reports.model import Note

EXPECTED = Path(__file__).parent / "expected" / "tiny.html"


def placeholders(report) -> dict[str, str]:
    return {k: f'<svg id="{k}"><title>{k}</title></svg>' for k in figure_keys(layout(report))}


def test_page_of_a_fixed_report_is_exactly_the_expected_file(tiny):
    assert html_page(tiny, placeholders(tiny)) == EXPECTED.read_text(encoding="utf-8")


def test_figure_slots_in_order(tiny):
    assert figure_keys(layout(tiny)) == ["cdf", "actions-0", "certificates-0", "ball", "returns"]


def test_text_from_the_model_is_escaped(tiny):
    evil = "<script>alert('x')</script>"
    card = dataclasses.replace(tiny.model, provenance={"note": evil}, checkpoint=evil)
    report = dataclasses.replace(tiny, title=evil, model=card, notes=(Note("warning", evil),))
    page = html_page(report, placeholders(report))
    assert "<script" not in page
    assert page.count("&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;") >= 4


def _external_references(page: str) -> list[str]:
    refs = re.findall(r'(?:src|href|action)\s*=\s*"([^"]*)"', page)
    refs += re.findall(r"url\(\s*['\"]?([^)'\"]+)", page)
    refs += re.findall(r"@import[^;]*", page)
    return [r for r in refs if not r.startswith(("#", "data:"))]


def test_rendered_page_is_self_contained(tiny):
    page = render_html(tiny)
    assert page.count("<svg") == len(figure_keys(layout(tiny)))
    assert _external_references(page) == []
    assert "<link" not in page and "<script" not in page and "<iframe" not in page
    assert "default-src 'none'" in page  # the CSP forbids every fetch even if one slipped in
    assert "<style>" in page and "--pass: #0072B2" in page  # CSS inline
    namespaces = set(re.findall(r"https?://[^\"' )<>]+", page))
    assert namespaces <= {"http://www.w3.org/2000/svg", "http://www.w3.org/1999/xlink"}


def test_every_figure_has_a_caption_and_text_alternative(tiny):
    page = render_html(tiny)
    for key in figure_keys(layout(tiny)):
        assert f'role="img" aria-labelledby="cap-{key}"' in page
        assert f'<figcaption id="cap-{key}"><strong>' in page


def test_generated_report_is_one_self_contained_file(full_report):
    page = (full_report / "index.html").read_text(encoding="utf-8")
    assert _external_references(page) == []
    assert page.count("<svg") >= 5 and page.count("<figure") == page.count("<svg")
    order = [
        page.index(f'<section id="{a}">')
        for a in (
            "verdict",
            "threat-model",
            "certification",
            "maps",
            "attacks",
            "model-card",
            "notes",
        )
    ]
    assert order == sorted(order)
