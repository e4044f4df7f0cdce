"""Markdown: literal output for a fixed report, GFM tables, escaping, and the job summary."""

from __future__ import annotations

import dataclasses

from markdown_it import MarkdownIt

from sarob_audit.reports.markdown import render_markdown, render_summary
from sarob_audit.reports.model import Note

EXPECTED = """\
# Robustness report: tiny

## 1. Verdict

**FAIL: 1 of 2 gates failed.**

| result | gate | value | required |
| --- | --- | ---: | --- |
| FAIL | return[pgd eps=0.05] | -160.2 | &gt;= -150 |
| pass | certified@0.01 | 0.938 | &gt;= 0.9 |
| pass | consistency check | 0 violations | 0 violations (always on) |

## 2. Threat model

|  |  |
| --- | --- |
| norm | l_inf: \\|\\|delta\\|\\| = \\|\\|delta / w\\|\\|_inf |
| weights | unit: w = 1 in every dimension |
| units of eps | eps is the l_inf norm of delta in the state's own units (w = 1) |
| actions | discrete: an action changes when the argmax changes |
| out-of-bounds states | clamped into the edge cells |
| BPDA | pgd eps=0.05 (straight-through gradient through the abstraction layer) |
| episodes | 2 (seeds 0, 1; episode i is reset with seed 0 + i) |
| certified states | 16 states visited in 2 seeded episodes of Tiny-v0 (seeds 0, 1) |

## 3. Certification

16 visited states certified exactly with the global strategy (l_inf). Smallest certificate 0.0625, median 0.25, mean inf. A state is certified at eps when its certificate exceeds eps: then no perturbation with \\|\\|delta\\|\\| &lt;= eps changes its action.

**certified fraction**

| eps | certified | states |
| ---: | ---: | ---: |
| 0.01 | 93.8% | 15 of 16 |

*Figure: Distribution of certificates over visited states.* Step plot of the fraction of the 16 visited states whose l_inf certificate is at most x. Half of the states have a certificate of at most 0.25; 6.2% have no differing cell at all. Dashed lines mark the budgets 0.01 (93.8% certified).

**certificate quantiles**

| quantile | certificate |
| ---: | ---: |
| 0% | 0.0625 |
| 10% | 0.25 |
| 25% | 0.25 |
| 50% | 0.25 |
| 75% | 0.25 |
| 90% | 0.25 |
| 100% | inf |

**smallest certificates (1 of 16 states)**

| # | state | action | certificate | witness | witness action |
| ---: | --- | ---: | ---: | --- | --- |
| 3 | [0.4375, 0.25] | 0 (left) | 0.0625 | [0.5, 0.25] | 1 (right) |

## 4. Maps

Shown: the grid is two-dimensional, so the map shows all of it.

*Figure: Action map: x against y through state #3.* Map of the action of each of the 4 cells of the plane x against y through state #3; 2 different actions appear and black lines separate same-action regions. The cross marks state #3 at [0.4375, 0.25].

**actions on the slice**

| action | cells | regions meeting the slice |
| --- | ---: | ---: |
| 0 (left) | 2 | 1 |
| 1 (right) | 2 | 1 |

*Figure: Certificate heatmap: x against y through state #3.* Heatmap of the l_inf certificate of each cell centre of the plane x against y through state #3, dark for small and light for large; the smallest is 0.25.

**heatmap summary**

| statistic | value |
| --- | ---: |
| cells | 4 |
| smallest | 0.25 |
| median (finite) | 0.25 |
| largest (finite) | 0.25 |
| no differing cell (inf) | 0.0% |

*Figure: State #3 with its certificate balls.* Close-up of state #3 at [0.4375, 0.25] (action 0 (left)) in the plane of dimensions 0 and 1: the l_inf ball (square) of radius 0.0625 touches the nearest differing cell at [0.5, 0.25], the l_2 ball (ellipse for unequal weights) of radius 0.0625 at [0.5, 0.25].

**certificates of the drawn state**

| norm | certificate | witness |
| --- | ---: | --- |
| l_inf | 0.0625 | [0.5, 0.25] |
| l_2 | 0.0625 | [0.5, 0.25] |

**largest same-action regions (2 in the whole grid)**

| region | action | cells |
| ---: | --- | ---: |
| 0 | 0 (left) | 2 |
| 1 | 1 (right) | 2 |

## 5. Attacks

**2 seeded episodes per row; suite: tiny suite**

| attack | return (mean ± std) | worst episode | action changed | mean \\|\\|delta\\|\\| | BPDA |
| --- | ---: | ---: | ---: | ---: | --- |
| clean | -120.0 ± 2.0 | -122.0 | 0.0% | 0 | no |
| pgd eps=0.05 | -160.2 ± 10.2 | -170.5 | 12.5% | 0.05 | yes |

*Figure: Return against the budget.* Mean accumulated reward with one-standard-deviation error bars against the attack budget for pgd; the black line and band are the unperturbed return. The numbers are in the attack table above.

**Consistency check passed: no violation.**

## 6. Model card

|  |  |
| --- | --- |
| checkpoint | tiny.pt |
| environment | Tiny-v0 |
| algorithm | dqn |
| grid | 2x2 = 4 cells |
| actions | discrete, 2 actions (left, right), argmax (ties to the lowest index) |
| network | MLP 4-2, relu |
| checkpoint SHA-256 (file) | cdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcd |
| checkpoint SHA-256 (tensors) | abababababababababababababababababababababababababababababababab |
| versions | sarob-audit 0.1.0, torch 2.13 |

**grid**

| dim | name | low | high | granularity | cells |
| --- | --- | ---: | ---: | ---: | ---: |
| 0 | x | 0 | 1 | 0.5 | 2 |
| 1 | y | 0 | 1 | 0.5 | 2 |

Command that produced this report:

```
sarob-audit report tiny.pt --fail-under 'certified@0.01>=0.9'
```

**training**

|  |  |
| --- | --- |
| steps | 1000 |
| note | a \\| b &lt;i&gt; |

<details><summary>Raw provenance (JSON, as the checkpoint records it)</summary>

```json
{
  "note": "a | b <i>",
  "steps": "1000"
}
```

</details>

## 7. Notes

- Warning: pgd eps=0.05 is weaker than random noise
- a \\| b
"""


def test_markdown_of_a_fixed_report_is_exactly_this(tiny):
    assert render_markdown(tiny) == EXPECTED


def test_markdown_is_a_pure_function(tiny):
    assert render_markdown(tiny) == render_markdown(tiny)


def test_failing_gates_come_first(tiny):
    text = render_markdown(tiny)
    assert text.index("| FAIL | return[pgd eps=0.05]") < text.index("| pass | certified@0.01")
    assert text.index("## 1. Verdict") < text.index("| FAIL |") < text.index("## 2. Threat model")


def test_a_failing_check_comes_before_passing_gates(tiny):
    checks = tuple(dataclasses.replace(c, passed=False) for c in tiny.verdict.checks)
    gates = tuple(g for g in tiny.verdict.gates if g.passed)
    report = dataclasses.replace(
        tiny, verdict=dataclasses.replace(tiny.verdict, gates=gates, checks=checks)
    )
    assert checks and gates
    text = render_markdown(report)
    assert text.index("| FAIL | consistency check") < text.index("| pass | certified@0.01")


def test_sections_are_in_the_fixed_order(tiny):
    text = render_markdown(tiny)
    titles = ["Verdict", "Threat model", "Certification", "Maps", "Attacks", "Model card", "Notes"]
    where = [text.index(f"## {i}. {t}") for i, t in enumerate(titles, 1)]
    assert where == sorted(where)


def _gfm():
    return MarkdownIt("commonmark").enable("table")


def test_renders_as_gfm_tables_with_escaped_cells(tiny):
    html = _gfm().render(render_markdown(tiny))
    assert html.count("<table>") == EXPECTED.count("\n| ---") == 13
    # The pipe inside a provenance value stays inside its cell, and markup is shown, not run.
    assert "<td>a | b &lt;i&gt;</td>" in html
    assert "<i>" not in html
    assert "<td>l_inf: ||delta|| = ||delta / w||_inf</td>" in html


def test_markup_in_notes_cannot_inject_html(tiny):
    evil = dataclasses.replace(tiny, notes=(Note("warning", "<script>alert(1)</script> *x* `y`"),))
    html = _gfm().render(render_markdown(evil))
    assert "<li>Warning: &lt;script&gt;alert(1)&lt;/script&gt; *x* `y`</li>" in html
    assert "<script>" not in html


def test_summary_is_the_report_when_it_fits(tiny):
    assert render_summary(tiny) == render_markdown(tiny)


def test_summary_is_cut_at_a_section_to_fit_the_limit(tiny):
    full = render_markdown(tiny)
    limit = full.index("## 4. Maps") + 100
    cut = render_summary(tiny, limit=limit)
    assert len(cut.encode()) <= limit
    assert "## 3. Certification" in cut and "## 4. Maps" not in cut
    assert cut.endswith("*The rest of this report is in report.md and index.html.*\n")


def test_summary_is_empty_when_not_even_the_title_fits(tiny, tmp_path):
    from sarob_audit.reports import output

    assert render_summary(tiny, limit=10) == ""
    summary = tmp_path / "summary.md"
    summary.write_bytes(b"x" * (output.SUMMARY_LIMIT - 20))
    assert output.append_step_summary(summary, tiny) == 0
    assert summary.stat().st_size == output.SUMMARY_LIMIT - 20


def test_markdown_has_no_images(tiny):
    text = render_markdown(tiny)
    assert "![" not in text and "<img" not in text and "data:" not in text
