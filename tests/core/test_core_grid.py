import numpy as np
import pytest
import torch

from sarob_audit import Grid
from sarob_audit.core.layer import AbstractionLayer
from sarob_audit.errors import GridError, StateError


def test_shape_and_cells_with_per_dimension_granularity():
    g = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    assert g.shape == (18, 14)
    assert g.n_cells == 252


@pytest.mark.parametrize(
    ("low", "high", "gran", "message"),
    [
        ([0.0], [1.0], [0.0], "granularity of dimension 0 must be positive"),
        ([0.0], [1.0], [-0.5], "granularity of dimension 0 must be positive"),
        ([0.0], [1.0], [0.3], "does not divide the bounds"),
        ([0.0], [np.inf], [0.5], "infinite bounds"),
        ([1.0], [0.0], [0.5], "needs low < high"),
        ([0.0, 0.0], [1.0], [0.5], "high has 1 values but the grid has 2 dimensions"),
    ],
)
def test_invalid_grids_name_the_problem(low, high, gran, message):
    with pytest.raises(GridError, match=message):
        Grid(low, high, gran)


def test_cell_index_clamps_and_assigns_edges_upwards():
    g = Grid([0.0], [1.0], 0.25)
    idx = g.cell_index([[-3.0], [0.0], [0.25], [0.2499999], [0.999], [1.0], [7.0]])
    assert idx[:, 0].tolist() == [0, 0, 1, 0, 3, 3, 3]


def test_one_ulp_either_side_of_every_edge():
    g = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    for i, edges in enumerate(g.edges):
        for j, e in enumerate(edges[1:-1], start=1):
            s = np.zeros((3, 2))
            s[:, i] = [np.nextafter(e, -np.inf), e, np.nextafter(e, np.inf)]
            s[:, 1 - i] = g.low[1 - i] + g.granularity[1 - i] / 2
            assert g.cell_index(s)[:, i].tolist() == [j - 1, j, j]
            lo, hi = g.cell_region(g.cell_index(s))
            assert np.all((lo <= s) & (s < hi))


def test_layer_matches_grid_on_boundary_floats():
    g = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    layer = AbstractionLayer(g)
    edges = np.concatenate([g.edges[0], g.edges[0] - 1e-3])
    xs = np.concatenate([np.nextafter(edges, -np.inf), edges, np.nextafter(edges, np.inf)])
    vs = np.resize(np.concatenate([g.edges[1], np.nextafter(g.edges[1], -np.inf)]), xs.shape)
    s = np.stack([xs, vs], axis=1)
    ours = layer.cell_index(torch.as_tensor(s)).numpy()
    assert np.array_equal(ours, g.cell_index(s))
    feats = layer(torch.as_tensor(s)).numpy()
    assert np.array_equal(feats, g.features(g.cell_index(s)))


def test_layer_order_is_lowers_then_uppers():
    g = Grid([0.0, 10.0], [1.0, 20.0], [0.5, 5.0])
    out = AbstractionLayer(g)(torch.tensor([[0.7, 12.0]], dtype=torch.float64))
    assert out.tolist() == [[0.5, 10.0, 1.0, 15.0]]


def test_straight_through_keeps_value_and_passes_gradient():
    g = Grid([0.0, 0.0], [1.0, 1.0], 0.25)
    layer = AbstractionLayer(g)
    x = torch.tensor([[0.3, 0.6]], requires_grad=True)
    plain = layer(x)
    assert not plain.requires_grad  # the true floor has no gradient
    ste = layer(x, straight_through=True)
    assert torch.equal(ste.detach(), plain)
    ste.sum().backward()
    assert x.grad.tolist() == [[2.0, 2.0]]


@pytest.mark.parametrize(
    ("states", "message"),
    [
        (np.zeros((3, 3)), r"expected \(B, 2\)"),
        (np.array([[0.1, np.nan]]), "non-finite value nan in dimension 1"),
        (np.array([[np.inf, 0.1]]), "non-finite value inf in dimension 0"),
    ],
)
def test_bad_states(states, message):
    g = Grid([0.0, 0.0], [1.0, 1.0], 0.25)
    with pytest.raises(StateError, match=message):
        g.cell_index(states)


def test_vector_grids_observe_n_vectors_and_batch_a_single_state():
    grid = Grid([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 0.5)
    assert grid.obs_shape == (3,)
    assert grid.check_states([0.1, 0.2, 0.3]).shape == (1, 3)
    assert grid.check_states(np.zeros((4, 3))).shape == (4, 3)
    with pytest.raises(StateError, match=r"expected \(B, 3\)"):
        grid.check_states(np.zeros((4, 3, 1)))
