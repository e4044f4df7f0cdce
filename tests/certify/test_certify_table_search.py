"""The global strategy's block search against an enumeration of every cell, float for float.

The enumeration below is written independently of the library: cell regions from ``L + j g``
(edge cells unbounded), the weighted gap per dimension, the distance combined in dimension
order, and the nearest differing cell chosen by distance, then the sum of gaps, then C order.
Radius (after the safety rounding), witness cell and witness point must be identical.
"""

import numpy as np
import pytest
import torch

import sarob_audit.certify.search as search
from fakes import random_policy
from sarob_audit import AbstractPolicy, ActionSpec, Grid
from sarob_audit.certify import certify, sweep
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.core.threat import ThreatModel

NORMS = ["inf", "2", "1"]


def interesting_states(policy, rng, count):
    """Random states (some outside the bounds), then states on cell edges and one ulp either side."""
    grid = policy.grid
    span = grid.high_array - grid.low_array
    low, high = grid.low_array - 0.5 * span, grid.high_array + 0.5 * span
    states = [rng.uniform(low, high, size=(count, grid.n))]
    for i, e in enumerate(grid.edges):
        base = rng.uniform(grid.low_array, grid.high_array, size=(len(e), grid.n))
        for shifted in (np.nextafter(e, -np.inf), e, np.nextafter(e, np.inf)):
            b = base.copy()
            b[:, i] = shifted
            states.append(b)
    return np.concatenate(states)


def enumerate_nearest(grid, cell_actions, differs, state, norm: str, w):
    """``(radius, cell)`` of the nearest differing cell by visiting every cell; ``(inf, None)``."""
    axes = [np.arange(k) for k in grid.shape]
    idx = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, grid.n)  # C order
    low, g, k = np.asarray(grid.low), np.asarray(grid.granularity), np.asarray(grid.shape)
    lo = np.where(idx == 0, -np.inf, low + idx * g)
    hi = np.where(idx == k - 1, np.inf, low + (idx + 1) * g)
    gap = np.maximum(0.0, np.maximum(lo - state, state - hi)) / w  # (N, n)
    part = gap * gap if norm == "2" else gap
    total, gaps = part[:, 0], gap[:, 0]
    for i in range(1, grid.n):
        total = np.maximum(total, part[:, i]) if norm == "inf" else total + part[:, i]
        gaps = gaps + gap[:, i]
    other = np.flatnonzero(differs(cell_actions))
    if not len(other):
        return np.inf, None
    best = other[np.lexsort((other, gaps[other], total[other]))[0]]
    radius = np.sqrt(total[best]) if norm == "2" else total[best]
    return radius * (1.0 - 8 * grid.n * np.finfo(np.float64).eps), idx[best]


def assert_same_as_enumeration(policy, table, states, norm, w, spec=None):
    spec = spec or policy.action
    tau = None if spec.is_discrete else spec.tau
    got = certify(
        policy,
        states,
        ThreatModel.for_policy(policy, norm, w, tau),
        CertifyOptions("global"),
        table=table,
    )
    flat = table.flat
    for k, s in enumerate(states):
        own = got.actions[k]

        def differs(a, own=own):
            return spec.differs(a, np.broadcast_to(own, a.shape))

        radius, cell = enumerate_nearest(policy.grid, flat, differs, s, norm, w)
        assert got.radius[k] == radius, (k, s, got.radius[k], radius)
        if cell is None:
            assert got.witness_cell[k].tolist() == [-1] * policy.grid.n
            continue
        assert got.witness_cell[k].tolist() == cell.tolist(), (k, s)
        lo, hi = policy.grid.cell_region(cell[None])
        closest = np.minimum(np.maximum(s, lo[0]), np.nextafter(hi[0], -np.inf))
        assert np.array_equal(got.witness[k], closest)
    assert got.all_exact
    return got


@pytest.mark.parametrize("block_cells", [1, 8, 256])
@pytest.mark.parametrize("norm", NORMS)
def test_block_search_equals_enumeration_on_random_grids(monkeypatch, norm, block_cells):
    monkeypatch.setattr(search, "BLOCK_CELLS", block_cells)
    rng = np.random.default_rng(7 + block_cells)
    for n in (2, 3, 4):
        for trial in range(2):
            policy = random_policy(n, seed=100 * n + trial, n_actions=2 + trial)
            w = rng.uniform(0.5, 2.0, size=n)
            states = interesting_states(
                policy, rng, 10
            )  # outside the bounds, on edges, one ulp off
            assert_same_as_enumeration(policy, sweep(policy), states, norm, w)


@pytest.mark.parametrize("norm", NORMS)
def test_ties_on_a_symmetric_grid(norm):
    # States at cell centres and on edges of a uniform grid: many cells at exactly one distance.
    grid = Grid([0.0] * 3, [1.0] * 3, 0.125)
    policy = AbstractPolicy.mlp(grid, (8,), 3, seed=3)
    centres = grid.cell_centre(np.random.default_rng(0).integers(0, 8, size=(30, 3)))
    edges = np.random.default_rng(1).integers(0, 9, size=(30, 3)) * 0.125
    states = np.concatenate([centres, edges])
    got = assert_same_as_enumeration(policy, sweep(policy), states, norm, np.ones(3))
    assert np.isfinite(got.radius).sum() > 30  # the policy has several actions here


@pytest.mark.parametrize("norm", NORMS)
def test_continuous_actions_with_tolerance(norm):
    grid = Grid([-1.0, -1.0, 0.0], [1.0, 1.0, 1.0], [0.25, 0.25, 0.2])
    spec = ActionSpec.continuous([-1, -1], [1, 1], tau=0.3)
    policy = AbstractPolicy.mlp(grid, (16,), action=spec, seed=2)
    rng = np.random.default_rng(4)
    states = interesting_states(policy, rng, 20)
    w = rng.uniform(0.5, 2.0, size=3)
    table = sweep(policy)
    radii = [
        assert_same_as_enumeration(policy, table, states, norm, w, spec.with_tau(tau)).radius
        for tau in (0.0, 0.3, 0.6)  # one table read with several tolerances
    ]
    assert np.isfinite(radii[0]).all()
    assert np.all(radii[0] <= radii[1]) and np.all(radii[1] <= radii[2])  # fewer cells differ


def test_no_differing_cell_anywhere_is_infinite():
    grid = Grid([0.0, 0.0], [1.0, 1.0], 0.25)
    policy = AbstractPolicy.mlp(grid, (4,), 2, seed=0)
    with torch.no_grad():
        policy.net[-1].weight.zero_()
        policy.net[-1].bias.copy_(torch.tensor([1.0, 0.0]))  # action 0 everywhere
    got = certify(
        policy, [[0.1, 0.2], [3.0, -1.0]], ThreatModel.for_policy(policy, "2"), table=sweep(policy)
    )
    assert np.isinf(got.radius).all() and not got.has_witness.any()


@pytest.mark.parametrize("norm", NORMS)
def test_tight_memory_caps_give_the_same_answers(monkeypatch, norm):
    # Few, large blocks; one state per batch; one block per round; the table summarised in slabs.
    monkeypatch.setattr(search, "MAX_BLOCKS", 4)
    monkeypatch.setattr(search, "WORK_VALUES", 64)
    rng = np.random.default_rng(11)
    policy = random_policy(3, seed=5, n_actions=3)
    states = interesting_states(policy, rng, 10)
    assert_same_as_enumeration(policy, sweep(policy), states, norm, rng.uniform(0.5, 2.0, size=3))
