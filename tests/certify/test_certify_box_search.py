"""The branch and bound against the global strategy, analytic certificates and sampled points."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from torch import nn

from fakes import random_policy
from sarob_audit import AbstractPolicy, ActionSpec, Grid
from sarob_audit.bounds import Relaxation
from sarob_audit.certify import certify
from sarob_audit.certify.box_search import SearchBudget, SearchOptions, box_search
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import BoundsError, ConfigError

EPS = np.finfo(np.float64).eps
PURE = SearchOptions(seed_cells=0)  # no outward enumeration first: the boxes do all the work


def global_certificates(policy, states, norm="inf", weights=None):
    threat = ThreatModel.build(policy.grid, norm, weights, policy.action.tau)
    return certify(policy, states, threat, CertifyOptions(Strategy.GLOBAL))


def assert_same_as_global(policy, states, norm, weights, options):
    ref = global_certificates(policy, states, norm, weights)
    threat = ThreatModel.build(policy.grid, norm, weights, policy.action.tau)
    out = box_search(policy, states, threat, options)
    safety = 1.0 - 8 * policy.grid.n * EPS  # certificate.py's rounding-down of finite radii
    radius = np.where(np.isfinite(out.radius), out.radius * safety, out.radius)
    assert out.exact.all()
    assert np.array_equal(radius, ref.radius)
    assert np.array_equal(out.cell, ref.witness_cell)
    assert np.array_equal(out.upper, out.radius)


@pytest.mark.parametrize("norm", ["inf", "2", "1"])
@pytest.mark.parametrize(
    "options", [PURE, SearchOptions(seed_cells=0, leaf_cells=1), SearchOptions()]
)
def test_equals_global_bit_for_bit(norm, options):
    policy = AbstractPolicy.mlp(
        Grid([-1, -1, 0], [1, 1, 1], [0.125, 0.25, 0.1]), (16, 16), 3, seed=2
    )
    states = np.random.default_rng(0).uniform([-1.2, -1, -0.1], [1.2, 1, 1.1], (25, 3))
    assert_same_as_global(policy, states, norm, "range", options)


@pytest.mark.parametrize("seed", range(4))
def test_equals_global_on_random_grids(seed):
    policy = random_policy(2 + seed % 3, seed, n_actions=2 + seed % 2, hidden=(12,))
    grid = policy.grid
    rng = np.random.default_rng(seed)
    states = rng.uniform(grid.low_array - 0.2, grid.high_array + 0.2, (15, grid.n))
    states[:5] = grid.cell_box(grid.cell_index(states[:5]))[0]  # on cell edges
    for norm in ("inf", "2"):
        assert_same_as_global(policy, states, norm, None, PURE)


def test_equals_global_for_continuous_actions():
    action = ActionSpec.continuous([-1.0, 0.0], [1.0, 2.0], tau=0.15)
    grid = Grid([-1, -1], [1, 1], 0.125)
    policy = AbstractPolicy.mlp(grid, (16,), action=action, activation="tanh", seed=4)
    states = np.random.default_rng(1).uniform(-1, 1, (20, 2))
    for norm in ("inf", "1"):
        assert_same_as_global(policy, states, norm, None, PURE)


# ------------------------------------------------------------------ analytic networks
def linear_policy(grid: Grid, w: np.ndarray, b: float, hidden: bool) -> AbstractPolicy:
    """Two actions with ``out_0 - out_1 = w . lowers + b``: action 1 exactly where it is < 0.

    With ``hidden`` the score passes through ``relu(score) - relu(-score)`` (the identity), so the
    bounds have activations to relax.
    """
    n = grid.n
    first = torch.zeros(2, 2 * n)
    first[0, :n] = torch.as_tensor(w, dtype=torch.float32)
    if not hidden:
        layer = nn.Linear(2 * n, 2)
        with torch.no_grad():
            layer.weight.copy_(first)
            layer.bias.copy_(torch.tensor([b, 0.0]))
        net = nn.Sequential(layer)
    else:
        l1, l2 = nn.Linear(2 * n, 2), nn.Linear(2, 2)
        with torch.no_grad():
            l1.weight.copy_(torch.stack([first[0], -first[0]]))
            l1.bias.copy_(torch.tensor([b, -b]))
            l2.weight.copy_(torch.tensor([[1.0, -1.0], [0.0, 0.0]]))
            l2.bias.zero_()
        net = nn.Sequential(l1, nn.ReLU(), l2)
    return AbstractPolicy.from_network(grid, net, ActionSpec.discrete(2))


def linf_certificate(grid: Grid, w, b, state) -> float:
    """Independent l_inf certificate of ``score(k) = sum_i w_i (L_i + k_i g_i) + b``.

    Within l_inf radius ``d`` the reachable indices of each dimension form a range, and the
    score is separable, so its minimum (maximum) over the reachable cells is the sum of each
    dimension's extreme: the certificate is the smallest per-dimension distance ``d`` at which
    the score can change sign.
    """
    lows = [grid.edges[i][:-1] for i in range(grid.n)]
    dists = []
    for i, e in enumerate(grid.edges):
        lo, hi = e[:-1].copy(), e[1:].copy()
        lo[0], hi[-1] = -np.inf, np.inf
        dists.append(np.maximum(0.0, np.maximum(lo - state[i], state[i] - hi)))
    k = grid.cell_index(state)[0]
    own = sum(w[i] * lows[i][k[i]] for i in range(grid.n)) + b
    for d in np.unique(np.concatenate(dists)):
        terms = [w[i] * lows[i][dists[i] <= d] for i in range(grid.n)]
        extreme = sum(t.min() if own > 0 else t.max() for t in terms) + b
        if (own > 0 and extreme < 0) or (own < 0 and extreme > 0):
            return float(d)
    return float("inf")


@pytest.mark.parametrize(
    ("n", "hidden"),
    [
        (11, False),
        (11, True),
        pytest.param(27, False, marks=pytest.mark.slow),
        pytest.param(27, True, marks=pytest.mark.slow),
    ],
)
def test_exact_in_high_dimensions_for_a_linear_score(n, hidden):
    rng = np.random.default_rng(n)
    grid = Grid([-1.0] * n, [1.0] * n, 0.125)  # 16 cells a dimension, dyadic edges
    w = rng.integers(-3, 4, size=n).astype(np.float64)
    b = 0.0625  # scores are multiples of 1/8 plus 1/16: never 0, never near a float32 tie
    policy = linear_policy(grid, w, b, hidden)
    states = rng.uniform(-1, 1, (6, n))
    out = box_search(policy, states, ThreatModel.build(grid, "inf"))
    expected = [linf_certificate(grid, w, b, s) for s in states]
    assert out.exact.all()
    np.testing.assert_array_equal(out.radius, expected)
    # The witnesses are verified: their cells take the other action.
    actions = policy.act(states)
    assert (policy.cell_actions(out.cell) != actions).all()


@pytest.mark.parametrize("n", [11, pytest.param(27, marks=pytest.mark.slow)])
def test_exact_in_high_dimensions_when_one_coordinate_decides(n):
    """Action 0 iff the lower bound of coordinate 3 is >= 0.25: the certificate is the distance
    to that threshold along coordinate 3 (or to the cell below it), whatever the rest."""
    grid = Grid([-1.0] * n, [1.0] * n, 0.125)
    w = np.zeros(n)
    w[3] = 1.0
    policy = linear_policy(grid, w, -0.25 + 0.0625, hidden=True)  # score > 0 iff lower >= 0.25
    rng = np.random.default_rng(0)
    states = rng.uniform(-1, 1, (8, n))
    out = box_search(policy, states, ThreatModel.build(grid, "2", "range"))
    x = states[:, 3]
    expected = np.where(x >= 0.25, x - np.nextafter(0.25, -np.inf), 0.25 - x) / 2.0
    assert out.exact.all()
    np.testing.assert_allclose(out.radius, np.maximum(expected, 0), rtol=1e-12, atol=1e-15)
    assert (out.boxes < 2000).all()


# ------------------------------------------------------------------ budgets and intervals
def test_a_budget_gives_a_certified_interval():
    policy = AbstractPolicy.mlp(Grid([-1] * 3, [1] * 3, 0.125), (16, 16), 3, seed=5)
    states = np.random.default_rng(2).uniform(-1, 1, (30, 3))
    ref = global_certificates(policy, states)
    tight = SearchOptions(budget=SearchBudget(cells=40, boxes=3), seed_cells=0)
    out = box_search(policy, states, ThreatModel.build(policy.grid, "inf"), tight)
    assert (~out.exact).sum() > 5
    assert (out.radius <= ref.radius * (1 + 1e-12)).all()  # sound lower bound
    assert (out.upper >= ref.radius).all()
    found = np.isfinite(out.upper)
    assert (policy.cell_actions(out.cell[found]) != policy.act(states[found])).all()
    assert np.array_equal(np.isinf(out.upper), (out.cell < 0).all(axis=1))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), norm=st.sampled_from(["inf", "2", "1"]))
@example(seed=861, norm="inf")  # a face point that rounds out to distance r at |s| = 0.75
def test_points_inside_the_radius_keep_the_action(seed, norm):
    """Random and nextafter points strictly inside the lower-bound ball keep the action."""
    rng = np.random.default_rng(seed)
    policy = AbstractPolicy.mlp(Grid([-1] * 3, [1] * 3, 0.25), (12,), 3, seed=seed % 7)
    state = rng.uniform(-1, 1, (1, 3))
    options = SearchOptions(budget=SearchBudget(cells=int(rng.integers(5, 200))), seed_cells=0)
    out = box_search(policy, state, ThreatModel.build(policy.grid, norm), options)
    # As certify reports it: rounded down a hair, so that state + delta cannot round outward.
    r = out.radius[0] * (1.0 - 8 * 3 * EPS)
    assume(np.isfinite(r) and r > 0)
    p = {"inf": np.inf, "2": 2, "1": 1}[norm]
    direction = rng.normal(size=(300, 3))
    direction /= np.linalg.norm(direction, ord=p, axis=1, keepdims=True)
    points = state + direction * r * rng.uniform(0, 1, (300, 1)) * (1 - 1e-9)
    if norm == "inf":  # the faces of the cube, one float inside
        points[:50] = state + np.nextafter(np.sign(direction[:50]) * r, 0)
    # The claim is about perturbations: a sum that rounds out to distance r (at a state far
    # larger than r) is stepped one float back towards the state until it lies inside.
    for _ in range(4):
        out_of_ball = np.linalg.norm(points - state, ord=p, axis=1) >= r
        points[out_of_ball] = np.nextafter(points[out_of_ball], state)
    assert (np.linalg.norm(points - state, ord=p, axis=1) < r).all()
    assert (policy.act(points) == policy.act(state)[0]).all()
    if np.isfinite(out.upper[0]):
        witness_lo, witness_hi = policy.grid.cell_region(out.cell)
        witness = np.minimum(np.maximum(state, witness_lo), np.nextafter(witness_hi, -np.inf))
        assert policy.act(witness)[0] != policy.act(state)[0]


def test_budgets_must_be_positive():
    with pytest.raises(ConfigError, match="the cells budget must be a whole number >= 1, got 0"):
        SearchBudget(cells=0)
    with pytest.raises(ConfigError, match="the boxes budget must be a whole number >= 1"):
        SearchBudget(boxes=-3)
    with pytest.raises(ConfigError, match="the seconds budget must be positive, got 0"):
        SearchBudget(seconds=0)


def test_an_unsupported_network_is_refused_with_the_layer_named():
    grid = Grid([0, 0], [1, 1], 0.5)
    net = nn.Sequential(nn.Linear(4, 4), nn.Softplus(), nn.Linear(4, 2))
    policy = AbstractPolicy.from_network(grid, net, ActionSpec.discrete(2))
    with pytest.raises(BoundsError, match="Softplus.*--strategy global still works"):
        box_search(policy, [[0.2, 0.2]])


def test_ibp_search_is_exact_too():
    policy = AbstractPolicy.mlp(Grid([-1] * 2, [1] * 2, 0.125), (8,), 2, seed=1)
    states = np.random.default_rng(3).uniform(-1, 1, (10, 2))
    options = SearchOptions(relaxation=Relaxation.IBP, seed_cells=0)
    assert_same_as_global(policy, states, "inf", None, options)
