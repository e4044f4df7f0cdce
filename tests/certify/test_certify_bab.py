"""The bab strategy through certify(): the global table's exact certificates, certified
intervals when a budget runs out, sampled falsification, the command line and auto's choice."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from torch import nn
from typer.testing import CliRunner

from fakes import random_policy
from sarob_audit import AbstractPolicy, ActionSpec, Grid, save
from sarob_audit.certify import certify
from sarob_audit.certify.certificate import action_table, resolve_strategy
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.cli.app import app
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError

BAB = CertifyOptions(Strategy.BAB, seconds_budget=float("inf"))  # deterministic budgets only
ORD = {"inf": np.inf, "2": 2, "1": 1}


def _both(policy, states, norm, weights, tau=None):
    threat = ThreatModel.build(
        policy.grid, norm, weights, policy.action.tau if tau is None else tau
    )
    ref = certify(policy, states, threat, CertifyOptions(Strategy.GLOBAL))
    return ref, certify(policy, states, threat, BAB)


def assert_same(ref, got):
    assert got.strategy is Strategy.BAB and got.all_exact
    for name in ("radius", "upper", "witness", "witness_cell", "witness_action", "actions"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)


@pytest.mark.parametrize("norm", ["inf", "2", "1"])
@pytest.mark.parametrize("weights", [None, "range", "0.5,2,1"])
def test_equals_the_global_table_bit_for_bit(norm, weights):
    policy = AbstractPolicy.mlp(Grid([-1, -1, 0], [1, 1, 1], [0.125, 0.25, 0.1]), (16,), 3, seed=2)
    states = np.random.default_rng(0).uniform([-1.2, -1, -0.1], [1.2, 1, 1.1], (20, 3))
    assert_same(*_both(policy, states, norm, weights))


@pytest.mark.parametrize("seed", range(3))
def test_equals_the_global_table_on_random_grids(seed):
    policy = random_policy(2 + seed, seed, n_actions=2 + seed % 2, hidden=(12,))
    grid = policy.grid
    states = np.random.default_rng(seed).uniform(grid.low_array - 0.2, grid.high_array + 0.2)
    states = np.vstack([states, grid.cell_box(grid.cell_index(states))[0]])  # and a cell corner
    for norm in ("inf", "1"):
        assert_same(*_both(policy, states, norm, None))


@pytest.mark.parametrize("tau", [0.0, 0.1, 0.3])
def test_equals_the_global_table_for_continuous_actions(tau):
    action = ActionSpec.continuous([-1.0, 0.0], [1.0, 2.0], tau=0.1)
    policy = AbstractPolicy.mlp(
        Grid([-1, -1], [1, 1], 0.125), (16,), action=action, activation="tanh", seed=4
    )
    states = np.random.default_rng(1).uniform(-1.1, 1.1, (15, 2))
    for norm in ("inf", "2"):
        assert_same(*_both(policy, states, norm, None, tau))


def test_a_budget_gives_a_certified_interval_around_the_certificate():
    policy = AbstractPolicy.mlp(Grid([-1] * 3, [1] * 3, 0.125), (16, 16), 3, seed=4)
    states = np.random.default_rng(2).uniform(-1, 1, (30, 3))
    threat = ThreatModel.build(policy.grid, "2", "range")
    ref = certify(policy, states, threat, CertifyOptions(Strategy.GLOBAL))
    got = certify(
        policy, states, threat, CertifyOptions(Strategy.BAB, cell_budget=100, box_budget=2)
    )
    assert np.isfinite(ref.radius).all()
    interval = ~got.exact & np.isfinite(got.upper)  # a witness found, not proved nearest
    assert interval.sum() > 5 and got.exact.sum() > 5
    assert (got.cells_evaluated <= 100).all()
    assert (got.radius <= ref.radius).all()
    assert (ref.radius <= got.upper).all()
    np.testing.assert_array_equal(got.upper[got.exact], got.radius[got.exact])
    found = got.has_witness
    assert (policy.act(got.witness[found]) != got.actions[found]).all()  # verified witnesses
    assert np.isinf(got.upper[~found]).all()


def test_a_seconds_budget_stops_a_search_with_an_interval():
    grid = Grid([-1.0] * 11, [1.0] * 11, 2 / 16)
    policy = AbstractPolicy.mlp(grid, (32,), 3, seed=0)
    states = np.random.default_rng(1).uniform(-1, 1, (3, 11))
    got = certify(policy, states, options=CertifyOptions(Strategy.BAB, seconds_budget=1e-6))
    assert got.strategy is Strategy.BAB
    assert (got.radius <= got.upper).all()
    assert ~got.exact.all()


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    norm=st.sampled_from(["inf", "2", "1"]),
    cells=st.integers(5, 300),
)
def test_points_inside_the_radius_keep_the_action_and_the_witness_does_not(seed, norm, cells):
    rng = np.random.default_rng(seed)
    policy = AbstractPolicy.mlp(Grid([-1] * 3, [1] * 3, 0.25), (12,), 3, seed=seed % 7)
    state = rng.uniform(-1, 1, (1, 3))
    options = CertifyOptions(Strategy.BAB, cell_budget=cells, box_budget=int(rng.integers(1, 50)))
    out = certify(policy, state, ThreatModel.build(policy.grid, norm), options)
    r, p = out.radius[0], ORD[norm]
    if np.isfinite(out.upper[0]):  # the witness is verified, at distance upper
        assert policy.act(out.witness)[0] != out.actions[0]
        d = np.linalg.norm(out.witness - state, ord=p, axis=1)[0]
        assert r <= d  # a sound radius never passes a verified witness
        if out.exact[0]:  # the witness's distance, up to an ulp a coordinate and the rounding
            np.testing.assert_allclose(d, out.upper[0], rtol=1e-12)
        else:
            assert d <= out.upper[0]
    assume(np.isfinite(r) and r > 0)
    direction = rng.normal(size=(300, 3))
    direction /= np.linalg.norm(direction, ord=p, axis=1, keepdims=True)
    points = state + direction * r * rng.uniform(0, 1, (300, 1))
    if norm == "inf":  # the faces of the cube, one float inside
        points[:50] = state + np.nextafter(np.sign(direction[:50]) * r, 0)
    # s + nextafter(r, 0) can round out to distance r where |s| >> r: step such points back
    # towards the state until they lie strictly inside, and check that they do.
    for _ in range(4):
        outside = np.linalg.norm(points - state, ord=p, axis=1) >= r
        points[outside] = np.nextafter(points[outside], state)
    assert (np.linalg.norm(points - state, ord=p, axis=1) < r).all()
    assert (policy.act(points) == out.actions[0]).all()


# ---------------------------------------------------------------- options and auto's choice
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"box_budget": 0}, "the box budget must be at least 1, got 0"),
        ({"box_budget": 2.5}, "the box budget must be a whole number, got 2.5"),
        ({"cell_budget": -1}, "the cell budget must be at least 1, got -1"),
        ({"seconds_budget": 0}, "the seconds budget must be a positive number of seconds, got 0"),
        ({"seconds_budget": float("nan")}, "the seconds budget must be a positive number"),
        ({"seconds_budget": "soon"}, "the seconds budget must be a positive number"),
    ],
)
def test_bad_budgets_are_refused_in_one_line(kwargs, message):
    with pytest.raises(ConfigError, match=message) as info:
        CertifyOptions(Strategy.BAB, **kwargs)
    assert "\n" not in str(info.value)


def test_auto_picks_bab_on_a_grid_too_large_to_sweep():
    grid = Grid([-1.0] * 11, [1.0] * 11, 2 / 16)
    policy = AbstractPolicy.mlp(grid, (8,), 2, seed=0)
    assert resolve_strategy(grid, Strategy.AUTO) is Strategy.BAB
    assert resolve_strategy(Grid([0, 0], [1, 1], 0.25), Strategy.AUTO) is Strategy.GLOBAL
    assert action_table(policy, Strategy.AUTO) is None  # never sweeps
    got = certify(policy, np.zeros((2, 11)))
    assert got.strategy is Strategy.BAB and (got.radius <= got.upper).all()


def test_auto_falls_back_to_local_where_the_bounds_cannot_go():
    grid = Grid([-1.0] * 11, [1.0] * 11, 2 / 16)
    net = nn.Sequential(nn.Linear(22, 4), nn.Softplus(), nn.Linear(4, 2))
    policy = AbstractPolicy.from_network(grid, net, ActionSpec.discrete(2))
    assert certify(policy, np.zeros((1, 11))).strategy is Strategy.LOCAL
    with pytest.raises(ConfigError, match="Softplus"):
        certify(policy, np.zeros((1, 11)), options=CertifyOptions(Strategy.BAB))


# ---------------------------------------------------------------- command line
runner = CliRunner()


def _cli(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


@pytest.fixture
def model_and_states(tmp_path):
    policy = AbstractPolicy.mlp(Grid([-1] * 3, [1] * 3, 0.125), (16, 16), 3, seed=4)
    states = np.random.default_rng(2).uniform(-1, 1, (12, 3))
    np.save(tmp_path / "s.npy", states)
    return save(policy, tmp_path / "m.pt"), tmp_path / "s.npy", policy, states


def test_cli_certify_bab_json_matches_the_global_table(model_and_states):
    path, states_file, policy, states = model_and_states
    result = _cli("certify", path, "--states", states_file, "--strategy", "bab", "--json")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    want = certify(policy, states, ThreatModel.for_policy(policy, "inf"))
    assert np.isfinite(want.radius).all()
    assert doc["strategy"] == "bab" and doc["summary"]["exact_share"] == 1.0
    per = doc["per_state"]
    np.testing.assert_array_equal(np.array(per["radius"], dtype=float), want.radius)
    np.testing.assert_array_equal(np.array(per["upper"], dtype=float), want.radius)
    assert all(r["upper"] == r["radius"] for r in doc["smallest"])


def test_cli_certify_bab_reports_certified_intervals(model_and_states):
    path, states_file, policy, states = model_and_states
    args = ("certify", path, "--states", states_file, "--strategy", "bab")
    result = _cli(*args, "--cell-budget", 10, "--box-budget", 1, "--json")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    want = certify(policy, states, ThreatModel.for_policy(policy, "inf"))
    lower = np.array(doc["per_state"]["radius"], dtype=float)
    upper = np.array([float(v) for v in doc["per_state"]["upper"]])
    assert (lower <= want.radius).all() and (want.radius <= upper).all()
    not_exact = doc["summary"]["not_exact"]
    assert not_exact > 0 and doc["summary"]["exact_share"] == (12 - not_exact) / 12
    text = _cli(*args, "--cell-budget", 10, "--box-budget", 1)
    assert "certified intervals (radius <= eps_bar <= upper)" in text.stdout
    assert "raise --seconds-budget, --box-budget or --cell-budget" in text.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--box-budget", "0"], "--box-budget must be at least 1, got 0"),
        (["--cell-budget", "-2"], "--cell-budget must be at least 1, got -2"),
        (["--seconds-budget", "0"], "--seconds-budget must be a positive number of seconds"),
        (["--seconds-budget", "-1.5"], "--seconds-budget must be a positive number of seconds"),
    ],
)
def test_cli_bad_budgets_give_one_line_and_a_non_zero_exit(model_and_states, args, message):
    path, states_file, _, _ = model_and_states
    result = _cli("certify", path, "--states", states_file, "--strategy", "bab", *args)
    assert result.exit_code != 0
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
