"""Figures stay readable: the close-up at any radius, coinciding curves still visible."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sarob_audit.reports import figures
from sarob_audit.reports.jsonfmt import load_results

EXAMPLE = Path(__file__).parents[2] / "reports" / "example" / "results.json"


@pytest.fixture(scope="module")
def example():
    return load_results(EXAMPLE)


@pytest.mark.parametrize("radius", [3.4e-05, 2.4e-4, 0.05])
def test_close_up_spans_three_radii_at_any_radius(example, radius):
    b, s = example.maps.ball, example.maps.slices[0]
    i, j = b.dims
    step = np.zeros(len(b.state))
    step[i] = radius * b.weights[i]
    tiny = dataclasses.replace(
        b,
        radius_inf=radius,
        radius_2=radius,
        witness_inf=tuple(np.add(b.state, step)),
        witness_2=tuple(np.add(b.state, step)),
    )
    (x0, x1), (y0, y1) = figures.ball_window(tiny, s)
    assert (x1 - x0) == pytest.approx(6 * radius * b.weights[i])
    assert (y1 - y0) == pytest.approx(6 * radius * b.weights[j])
    assert x0 < tiny.witness_inf[i] < x1  # the witness is inside and apart from the state
    fig = figures.ball_figure(tiny, s, example.model, discrete=True)
    ax = fig.axes[0]
    assert ax.get_xlim() == pytest.approx((x0, x1))
    gx = s.x_edges[1] - s.x_edges[0]
    insets = [a for a in ax.child_axes if a.get_xlabel() == "around the state"]
    assert len(insets) == (1 if x1 - x0 < gx else 0)  # cells around, when zoomed below one
    bars = [c for c in ax.artists if "AnchoredOffsetbox" in type(c).__name__]
    assert len(bars) == 1  # the scale bar of one radius


def test_close_up_without_a_finite_radius_shows_cells(example):
    b, s = example.maps.ball, example.maps.slices[0]
    none = dataclasses.replace(b, radius_inf=np.inf, radius_2=np.inf)
    (x0, x1), _ = figures.ball_window(none, s)
    assert x1 - x0 == pytest.approx(5 * (s.x_edges[1] - s.x_edges[0]))


def test_coinciding_return_curves_differ_in_style_and_order(example):
    fig = figures.returns_curves(example.attacks)
    bars = {c.get_label(): c for c in fig.axes[0].containers}
    lines = [bars["pgd steps=50"].lines[0], bars["cell"].lines[0]]
    pgd, cell = lines
    assert pgd.get_linestyle() != cell.get_linestyle()
    assert pgd.get_markersize() > cell.get_markersize()  # the later curve sits inside
    assert cell.get_zorder() > pgd.get_zorder()
    assert not np.array_equal(pgd.get_xdata(), cell.get_xdata())  # shifted sideways
    assert np.allclose(pgd.get_xdata(), cell.get_xdata(), atol=0.002)  # by 1% of the range
