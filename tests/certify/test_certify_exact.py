"""Certificates against an independent brute force, and sampled falsification of the guarantee."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fakes import random_policy, threshold_policy
from sarob_audit.certify import certify, sweep
from sarob_audit.certify.norms import Norm
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.core.threat import ThreatModel

NORMS = ["inf", "2", "1"]


def brute_force(policy, state, norm: str, w) -> float:
    """Enumerate every cell: region from L + j g (edge cells unbounded), distance, minimum."""
    grid = policy.grid
    axes = [np.arange(k) for k in grid.shape]
    idx = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, grid.n)
    low, g, k = np.asarray(grid.low), np.asarray(grid.granularity), np.asarray(grid.shape)
    lo = np.where(idx == 0, -np.inf, low + idx * g)
    hi = np.where(idx == k - 1, np.inf, low + (idx + 1) * g)
    actions = policy.cell_actions(idx)
    own = policy.act(state[None])[0]
    gap = np.maximum(0.0, np.maximum(lo - state, state - hi)) / w
    dist = {"inf": gap.max(axis=1), "2": np.sqrt((gap**2).sum(axis=1)), "1": gap.sum(axis=1)}[norm]
    other = actions != own
    return float(dist[other].min()) if other.any() else float("inf")


def interesting_states(policy, rng, count):
    """Random states (some outside the bounds) plus states on cell edges and one ulp either side."""
    grid = policy.grid
    low, high = grid.low_array, grid.high_array
    span = high - low
    states = [rng.uniform(low - 0.5 * span, high + 0.5 * span, size=(count, grid.n))]
    for i, e in enumerate(grid.edges):
        pick = rng.choice(e, size=3)
        base = rng.uniform(low, high, size=(3, grid.n))
        for direction in (-np.inf, None, np.inf):
            b = base.copy()
            b[:, i] = pick if direction is None else np.nextafter(pick, direction)
            states.append(b)
    return np.concatenate(states)


def assert_radii_equal(got, want):
    both_inf = np.isinf(got) & np.isinf(want)
    close = np.isclose(got, want, rtol=1e-9, atol=0.0)
    assert np.all(both_inf | close), (got[~(both_inf | close)], want[~(both_inf | close)])


def test_hand_checked_case(hand_policy):
    # action 0 iff x >= 0.75; states and their distances to the other region are by hand
    c = certify(
        hand_policy,
        [[0.3, 0.6], [0.9, 0.1], [0.75, 0.2], [5.0, -3.0]],
        ThreatModel.for_policy(hand_policy, "inf"),
    )
    assert c.actions.tolist() == [1, 0, 0, 0]
    assert np.allclose(c.radius, [0.45, 0.15, 0.0, 4.25])
    assert c.witness[0].tolist() == [0.75, 0.6]
    assert c.witness[1].tolist() == [np.nextafter(0.75, -np.inf), 0.1]
    assert c.witness_action.tolist() == [0, 1, 1, 1]
    weighted = certify(
        hand_policy, [[0.3, 0.5]], ThreatModel.for_policy(hand_policy, "2", weights=[0.5, 1.0])
    )
    assert np.isclose(weighted.radius[0], 0.9)


def test_single_action_everywhere_is_infinite():
    pol = threshold_policy()
    with __import__("torch").no_grad():
        pol.net[0].bias[1] = -5.0  # Q1 below Q0 everywhere
    c = certify(pol, [[0.1, 0.1]], ThreatModel.for_policy(pol, "2"))
    assert np.isinf(c.radius[0]) and not c.has_witness[0]


@pytest.mark.parametrize("n", [2, 3, 4])
@pytest.mark.parametrize("norm", NORMS)
def test_global_and_local_equal_brute_force(n, norm):
    rng = np.random.default_rng(100 + n)
    for trial in range(3):
        policy = random_policy(n, seed=10 * n + trial)
        w = rng.uniform(0.5, 2.0, size=n)
        states = interesting_states(policy, rng, 8)
        want = np.array([brute_force(policy, s, norm, w) for s in states])
        table = sweep(policy)
        for strategy in ("global", "local"):
            got = certify(
                policy,
                states,
                ThreatModel.for_policy(policy, norm, w),
                CertifyOptions(strategy),
                table=table if strategy == "global" else None,
            )
            assert got.strategy.value == strategy and got.all_exact
            assert_radii_equal(got.radius, want)


def test_range_weights_measure_fractions_of_each_dimension():
    policy = random_policy(3, seed=7)
    grid = policy.grid
    states = np.random.default_rng(0).uniform(grid.low_array, grid.high_array, size=(10, 3))
    frac = certify(policy, states, ThreatModel.for_policy(policy, "inf", weights="range"))
    want = [brute_force(policy, s, "inf", grid.high_array - grid.low_array) for s in states]
    assert_radii_equal(frac.radius, np.array(want))


def _inside_points(state, radius, w, norm: Norm, rng, count):
    """Random points with ||(p - s) / w|| < radius, measured on the floats actually produced."""
    n = len(state)
    if norm is Norm.INF:
        u = rng.uniform(-1, 1, size=(count, n))
    else:
        u = rng.normal(size=(count, n))
        u /= norm.of(u)[:, None]
        u *= rng.uniform(0, 1, size=(count, 1))
    scale = rng.choice([1.0, 1 - 1e-9, 1 - 1e-15], size=(count, 1))
    return state + u * scale * radius * w


def _boundary_points(state, witness, radius, w, grid):
    """Points hugging the nearest differing cell from the inside, and edges inside the ball."""
    pts = [np.nextafter(witness, state)]  # one ulp back towards the state in every coordinate
    for i, e in enumerate(grid.edges):
        for edge in e:
            if abs(edge - state[i]) / w[i] < radius:
                for d in (-np.inf, np.inf):
                    p = state.copy()
                    p[i] = np.nextafter(edge, d)
                    pts.append(p)
    return np.array(pts)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(2, 3),
    seed=st.integers(0, 10_000),
    norm=st.sampled_from(NORMS),
    strategy=st.sampled_from(["global", "local"]),
)
def test_sound_and_tight_property(n, seed, norm, strategy):
    policy = random_policy(n, seed=seed, n_actions=2 + seed % 3)
    rng = np.random.default_rng(seed)
    grid = policy.grid
    w = rng.uniform(0.5, 2.0, size=n)
    state = interesting_states(policy, rng, 1)[rng.integers(0, 1 + 3 * 3 * n)]
    c = certify(
        policy, state[None], ThreatModel.for_policy(policy, norm, w), CertifyOptions(strategy)
    )
    nrm, r, a = Norm.parse(norm), c.radius[0], c.actions[0]
    want = brute_force(policy, state, norm, w)
    assert np.isinf(r) == np.isinf(want)
    if np.isinf(r):
        return
    assert np.isclose(r, want, rtol=1e-9)
    pts = np.concatenate(
        [
            _inside_points(state, r, w, nrm, rng, 300),
            _boundary_points(state, c.witness[0], r, w, grid),
        ]
    )
    inside = nrm.of(np.abs(pts - state) / w) < r
    assert inside.any() or r == 0.0  # a state on an edge can have a certificate of 0
    assert np.all(policy.act(pts[inside]) == a)
    witness = c.witness[0]
    assert policy.act(witness[None])[0] != a and c.witness_action[0] == policy.act(witness[None])[0]
    dist = nrm.of(np.abs(witness - state) / w)
    assert dist >= r and np.isclose(dist, r, rtol=1e-9, atol=1e-12)
