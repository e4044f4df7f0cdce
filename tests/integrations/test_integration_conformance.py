"""Checking an observation function against the grid at its edges, and the floor rule."""

from __future__ import annotations

import gymnasium
import numpy as np

from sarob_audit import AbstractPolicy, Grid
from sarob_audit.envs.defaults import default_grid
from sarob_audit.integrations import AbstractionWrapper
from sarob_audit.integrations.conformance import (
    action_disagreement,
    compare_observations,
    floor_cell_index,
    floor_features,
    floor_thresholds,
    near_edge_states,
)

CARTPOLE_16 = Grid(
    [-2.4, -2.5, -0.21, -3.0], [2.4, 2.5, 0.21, 3.0], np.array([4.8, 5, 0.42, 6]) / 16
)


def test_the_wrapper_agrees_at_every_edge():
    for env_id in ("MountainCar-v0", "CartPole-v1"):
        env = AbstractionWrapper(gymnasium.make(env_id))
        report = compare_observations(env.observation, env.grid)
        assert report.edges_disagreeing == 0 and report.first is None
        assert report.edges == sum(k + 1 for k in env.grid.shape)
        assert "agrees with the grid at all" in report.describe()


def test_the_floor_rule_names_the_cell_below_at_an_edge():
    grid = CARTPOLE_16
    e1 = grid.edges[0][1]  # -2.4 + 0.3 is -2.1, but -2.1 - -2.4 rounds to 0.2999999999999998
    assert (e1 - grid.low[0]) / grid.granularity[0] < 1.0  # so floor gives cell 0
    s = np.array([[e1, 0.0, 0.0, 0.0]])
    assert grid.cell_index(s)[0, 0] == 1 and floor_cell_index(grid, s)[0, 0] == 0
    report = compare_observations(lambda x: floor_features(grid, x)[0], grid)
    assert report.first == (0, float(e1), "at")
    assert 0 < report.edges_disagreeing <= report.interior_edges
    assert sum(report.by_side.values()) >= report.edges_disagreeing


def test_the_floor_rule_agrees_away_from_edges():
    grid = default_grid("CartPole-v1")
    rng = np.random.default_rng(0)
    idx = np.stack([rng.integers(0, k, 500) for k in grid.shape], axis=1)
    lo, hi = grid.cell_box(idx)
    s = lo + rng.uniform(0.01, 0.99, lo.shape) * (hi - lo)  # well inside each cell
    assert np.array_equal(floor_cell_index(grid, s), idx)


def test_near_edge_states_are_within_an_ulp_of_an_interior_edge():
    grid = Grid([0.0, -1.0], [1.0, 1.0], [0.125, 0.25])
    states = near_edge_states(grid, 200, np.random.default_rng(1))
    for i, e in enumerate(grid.edges):
        gap = np.abs(states[:, i, None] - e[None, 1:-1]).min(axis=1)
        assert (gap <= np.spacing(np.abs(e).max())).all()


def test_action_disagreement_counts_floor_actions():
    grid = CARTPOLE_16
    policy = AbstractPolicy.mlp(grid, (16,), 2, seed=0)
    states = near_edge_states(grid, 2000, np.random.default_rng(2))
    share = action_disagreement(policy, states)
    floor_actions = policy.cell_actions(floor_cell_index(grid, states))
    assert share == np.mean(floor_actions != policy.act(states))


def test_floor_thresholds_reproduce_the_floor_rule_on_every_float_probed():
    grid = CARTPOLE_16
    thresholds = floor_thresholds(grid)
    rng = np.random.default_rng(3)
    cols = []
    for t in thresholds:  # each threshold, one float below and above, and random states
        picks = rng.choice(t, 3000)
        side = rng.integers(-1, 2, 3000)
        v = np.where(side < 0, np.nextafter(picks, -np.inf), picks)
        cols.append(np.where(side > 0, np.nextafter(v, np.inf), v))
    states = np.concatenate([np.stack(cols, axis=1), near_edge_states(grid, 3000, rng)])
    by_thresholds = np.stack(
        [np.searchsorted(t, states[:, i], side="right") for i, t in enumerate(thresholds)], axis=1
    )
    assert np.array_equal(by_thresholds, floor_cell_index(grid, states))
    moved = sum(int(np.sum(t != e[1:-1])) for t, e in zip(thresholds, grid.edges))
    assert (
        moved == compare_observations(lambda x: floor_features(grid, x)[0], grid).edges_disagreeing
    )
