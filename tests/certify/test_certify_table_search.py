"""The table search reads small l_1 / l_2 balls as one table slice: same answers as enumerating."""

import numpy as np
import pytest

import sarob_audit.certify.search as search
from sarob_audit import AbstractPolicy, Grid
from sarob_audit.certify import certify, sweep


@pytest.mark.parametrize("norm", ["2", "1"])
def test_dense_box_and_enumerated_ball_agree(monkeypatch, norm):
    grid = Grid([-1, -1, 0], [1, 1, 1], [0.125, 0.25, 0.125])
    pol = AbstractPolicy.mlp(grid, (16,), 4, seed=5)
    table = sweep(pol)
    rng = np.random.default_rng(0)
    edges = [e[rng.integers(0, len(e), 40)] for e in grid.edges]  # states on cell edges: ties
    states = np.concatenate([rng.uniform(-1.2, 1.2, size=(60, 3)), np.stack(edges, axis=1)])
    dense = certify(pol, states, norm, table=table)
    monkeypatch.setattr(search, "DENSE_BOX_CELLS", 0)
    enumerated = certify(pol, states, norm, table=table)
    assert np.array_equal(dense.radius, enumerated.radius)
    assert np.array_equal(dense.witness_cell, enumerated.witness_cell)
    assert np.isfinite(dense.radius).sum() > 50  # the policy has several actions here
