"""Map data and figures: slices through chosen states, the dimension pair, continuous policies."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import torch
from matplotlib.figure import Figure

from sarob_audit import AbstractPolicy, ActionSpec, Grid
from sarob_audit.audit.maps import build_maps, choose_dims
from sarob_audit.certify import certify, sweep
from sarob_audit.certify.document import CertifyRecord, StatesSource
from sarob_audit.certify.maps import action_regions, certificate_map
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError
from sarob_audit.reports import figures


def document(policy, states, norm="inf", weights=None):
    """The certify record of ``states`` (what ``certify --json`` would print)."""
    certs = certify(policy, states, ThreatModel.for_policy(policy, norm, weights))
    source = StatesSource("file", path="states.npy")
    return CertifyRecord.from_certificates(policy, certs, eps=[0.05], source=source)


def smallest_rows(rec: CertifyRecord) -> list[dict]:
    """The record's smallest-certificate rows as the document writes them."""
    return [r.to_document() for r in rec.smallest]


@pytest.fixture(scope="module")
def cube():
    """A random 3-D policy (6x5x4 cells) and certificates of 40 random states."""
    policy = AbstractPolicy.mlp(Grid([0, 0, 0], [1.2, 1.0, 0.8], [0.2, 0.2, 0.2]), (16,), 3, seed=1)
    with torch.no_grad():  # sharper weights: three actions in three regions
        policy.net[0].weight.mul_(8)
        policy.net[0].bias.uniform_(-4, 4, generator=torch.Generator().manual_seed(1))
    states = np.random.default_rng(0).uniform([0, 0, 0], [1.2, 1.0, 0.8], size=(40, 3))
    return policy, sweep(policy), document(policy, states, weights="range")


def test_three_dims_get_slices_through_the_smallest_certificate_states(cube):
    policy, table, doc = cube
    maps, notes = build_maps(policy, table, doc, slices=3)
    dims, _ = choose_dims(doc, 3, np.array([1.2, 1.0, 0.8]))
    assert 1 <= len(maps.slices) <= 3
    whole = certificate_map(table, ThreatModel.build(table.grid, "inf", "range"))
    labels = action_regions(table).labels
    rows = {r["index"]: r for r in smallest_rows(doc)}
    for s in maps.slices:
        assert s.dims == dims
        (other,) = set(range(3)) - set(dims)
        cell = rows[s.through]["cell"]
        (f,) = s.fixed
        assert (f.dim, f.label, f.cell) == (other, f"s{other}", cell[other])
        assert (f.low, f.high) == (
            policy.grid.edges[other][f.cell],
            policy.grid.edges[other][f.cell + 1],
        )
        index = [slice(None)] * 3
        index[other] = cell[other]
        plane = tuple(index)
        assert np.array_equal(s.actions, table.actions[plane])
        assert np.array_equal(s.certificates, whole[plane])
        assert np.array_equal(s.regions, labels[plane])
        assert s.x_edges == tuple(policy.grid.edges[dims[0]]) and s.y_edges == tuple(
            policy.grid.edges[dims[1]]
        )
    assert len({f.cell for s in maps.slices for f in s.fixed}) == len(
        maps.slices
    )  # distinct slices
    assert maps.region_count == action_regions(table).count


def test_dimension_pair_follows_the_witnesses(cube):
    policy, table, doc = cube
    w = np.array([1.2, 1.0, 0.8])
    move = np.zeros(3)
    for r in smallest_rows(doc):
        if r["witness"] is not None:
            move += np.abs(np.array(r["witness"]) - np.array(r["state"])) / w
    want = tuple(sorted(int(d) for d in np.argsort(-move, kind="stable")[:2]))
    dims, reason = choose_dims(doc, 3, w)
    assert dims == want and "witnesses" in reason


def test_dims_option_chooses_and_orders_the_axes(cube):
    policy, table, doc = cube
    maps, _ = build_maps(policy, table, doc, dims=(2, 0))
    s = maps.slices[0]
    assert s.dims == (2, 0) and s.actions.shape == (4, 6)
    assert "--dims" in maps.dims_reason
    with pytest.raises(
        ConfigError, match="--dims 1,1: need two different dimensions between 0 and 2"
    ):
        build_maps(policy, table, doc, dims=(1, 1))
    with pytest.raises(ConfigError, match="--dims 0,3"):
        build_maps(policy, table, doc, dims=(0, 3))


def test_ball_radii_are_the_certify_radii(cube):
    policy, table, doc = cube
    maps, _ = build_maps(policy, table, doc)
    b = maps.ball
    state = np.array(b.state)[None, :]
    assert (
        b.radius_inf
        == certify(policy, state, ThreatModel.for_policy(policy, "inf", "range")).radius[0]
    )
    assert (
        b.radius_2 == certify(policy, state, ThreatModel.for_policy(policy, "2", "range")).radius[0]
    )
    assert b.index == next(r["index"] for r in smallest_rows(doc) if r["witness"] is not None)
    assert b.radius_inf == float(smallest_rows(doc)[0]["radius"])


def test_two_dims_show_the_whole_grid(hand_policy):
    doc = document(hand_policy, [[0.6, 0.5], [0.1, 0.1]])
    maps, _ = build_maps(hand_policy, sweep(hand_policy), doc)
    (s,) = maps.slices
    assert s.fixed == () and s.dims == (0, 1) and s.through == 0
    assert s.actions.tolist() == [[1] * 4, [1] * 4, [1] * 4, [0] * 4]
    assert "two-dimensional" in maps.dims_reason


def test_continuous_policy_certifies_the_cell_centres(hand_policy):
    policy = AbstractPolicy.mlp(
        Grid([0, 0], [1, 1], 0.125), (8,), action=ActionSpec.continuous([-1], [1], tau=0.05), seed=2
    )
    table = sweep(policy)
    doc = document(policy, [[0.3, 0.3], [0.7, 0.2]])
    maps, notes = build_maps(policy, table, doc)
    (s,) = maps.slices
    centres = policy.grid.cell_centre(policy.grid.unravel(np.arange(64)))
    want = certify(
        policy, centres, ThreatModel.for_policy(policy, "inf"), table=table
    ).radius.reshape(8, 8)
    assert np.array_equal(s.certificates, want)
    assert s.regions is None and maps.region_count == 0
    assert np.array_equal(s.actions, table.actions[..., 0])
    assert any("discrete actions only" in n.text for n in notes)


def test_no_table_means_no_maps(cube):
    policy, _, doc = cube
    maps, notes = build_maps(policy, None, doc)
    assert maps is None and "Maps were not drawn: they need the swept action table" in notes[0].text


@pytest.fixture(scope="module")
def slices(cube):
    policy, table, doc = cube
    return build_maps(policy, table, doc)[0]


def test_figures_are_matplotlib_figures_and_inline_svg(tiny, slices):
    card = dataclasses.replace(
        tiny.model, grid=dataclasses.replace(tiny.model.grid, labels=("a", "b", "c"))
    )
    made = [
        figures.action_map(slices.slices[0], card, discrete=True, state=slices.ball.state),
        figures.certificate_heatmap(slices.slices[0], card, "l_inf"),
        figures.ball_figure(slices.ball, slices.slices[0], card, discrete=True),
        figures.certificate_cdf(tiny.certification, "l_inf"),
        figures.returns_curves(tiny.attacks),
    ]
    assert all(isinstance(f, Figure) and f.axes for f in made)
    svgs = [figures.figure_svg(f, f"f{i}") for i, f in enumerate(made)]
    ids = [i for s in svgs for i in re.findall(r'\bid="([^"]+)"', s)]
    assert len(ids) == len(set(ids))  # prefixed: no clash when inlined in one page
    assert all(s.startswith("<svg") and "<?xml" not in s and "<dc:date>" not in s for s in svgs)
    assert figures.figure_svg(made[3], "f3") == svgs[3]  # deterministic


def test_palette_is_colour_blind_safe():
    assert figures.action_colours(3) == ["#E69F00", "#56B4E9", "#009E73"]
    assert len(set(figures.action_colours(12))) == 12
