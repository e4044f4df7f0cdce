"""Bounds over boxes of cells against an exhaustive enumeration of every cell in each box."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from torch import nn

from sarob_audit.bounds import Box, PolicyBounds, Relaxation, cell_box, output_bounds
from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import AbstractPolicy, ActionSpec
from sarob_audit.errors import StateError

#: Edges such as -1.2 + 3 * 0.1 are not float32 numbers: the features are rounded.
GRID = Grid([-1.2, -0.07, 0.3], [0.6, 0.07, 0.9], [0.1, 0.01, 0.05])  # 18 x 14 x 12


def random_cell_boxes(rng, grid: Grid, count: int, most: int = 4):
    shape = np.asarray(grid.shape)
    lo = rng.integers(0, shape, size=(count, grid.n))
    span = rng.integers(0, most, size=(count, grid.n))
    return lo, np.minimum(lo + span, shape - 1)


def cells_of(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Every cell index of one box, ``(C, n)``."""
    return np.array(list(itertools.product(*(range(a, b + 1) for a, b in zip(lo, hi)))))


@pytest.mark.parametrize("activation", ["relu", "tanh", "elu", "silu", "gelu"])
@pytest.mark.parametrize("relaxation", list(Relaxation))
def test_cell_box_bounds_contain_every_cell(activation, relaxation):
    rng = np.random.default_rng(0)
    policy = AbstractPolicy.mlp(GRID, (24, 24), 3, activation=activation, seed=1)
    lo, hi = random_cell_boxes(rng, GRID, 150)
    blo, bhi = PolicyBounds(policy).output_bounds(lo, hi, relaxation)
    boxes = [cells_of(a, b) for a, b in zip(lo, hi)]
    owner = np.repeat(np.arange(len(boxes)), [len(c) for c in boxes])
    with torch.no_grad():
        out = policy.cell_outputs(torch.as_tensor(np.concatenate(boxes))).double().numpy()
    assert (out >= blo[owner]).all() and (out <= bhi[owner]).all()


@pytest.mark.parametrize("relaxation", list(Relaxation))
def test_discrete_proofs_hold_for_every_cell(relaxation):
    rng = np.random.default_rng(2)
    policy = AbstractPolicy.mlp(GRID, (16, 16), 3, seed=3)
    bounds = PolicyBounds(policy)
    lo, hi = random_cell_boxes(rng, GRID, 300, most=3)
    reference = policy.cell_actions(lo)
    proved = bounds.proves(lo, hi, reference, relaxation)
    assert proved.sum() > 20  # the check below has cases to bite on
    for b in np.flatnonzero(proved):
        assert (policy.cell_actions(cells_of(lo[b], hi[b])) == reference[b]).all()
    # A box whose cells disagree is never proved.
    for b in np.flatnonzero(~proved):
        if len(set(policy.cell_actions(cells_of(lo[b], hi[b])))) > 1:
            assert not proved[b]


@pytest.mark.parametrize("relaxation", list(Relaxation))
def test_continuous_proofs_hold_for_every_cell(relaxation):
    rng = np.random.default_rng(4)
    action = ActionSpec.continuous([-1.0, 0.0], [1.0, 2.0], tau=0.05)
    policy = AbstractPolicy.mlp(GRID, (16,), action=action, activation="tanh", seed=5)
    with torch.no_grad():
        for p in policy.net.parameters():
            p.mul_(0.3)  # a calmer policy, so that some boxes are within tau
    lo, hi = random_cell_boxes(rng, GRID, 300, most=3)
    reference = policy.cell_actions(lo)
    proved = PolicyBounds(policy).proves(lo, hi, reference, relaxation)
    assert proved.sum() > 20
    for b in np.flatnonzero(proved):
        acts = policy.cell_actions(cells_of(lo[b], hi[b]))
        ref = np.repeat(reference[b : b + 1], len(acts), axis=0)
        assert not action.differs(acts, ref).any()


def test_folding_is_tighter_than_independent_features():
    """IBP over the folded first layer is inside IBP over 2n independent features: a theorem
    up to rounding, since ``|W_lo + W_hi| <= |W_lo| + |W_hi|``."""
    rng = np.random.default_rng(6)
    policy = AbstractPolicy.mlp(GRID, (32, 32), 3, seed=7)
    lo, hi = random_cell_boxes(rng, GRID, 200, most=6)
    flo, fhi = PolicyBounds(policy).output_bounds(lo, hi, Relaxation.IBP)
    feat_lo = np.concatenate(GRID.cell_box(lo), axis=1)  # (B, 2n): lowers and uppers of lo
    feat_hi = np.concatenate(GRID.cell_box(hi), axis=1)
    flat = Box(feat_lo.astype(np.float32), feat_hi.astype(np.float32))
    ulo, uhi = output_bounds(policy.net, flat, Relaxation.IBP)
    # The gap d spans the float32 rounding of all of a dimension's edges (about 1e-8 wide),
    # which a single cell's independent features do not: hence the small tolerance.
    assert (fhi - flo <= uhi - ulo + 1e-6).all()
    assert np.median((fhi - flo) / (uhi - ulo)) < 0.9


def test_folding_by_hand():
    """``out = lower - upper`` is ``-g`` in every cell: the folded bound is a point."""
    grid = Grid([0.0], [4.0], [0.25])
    net = nn.Linear(2, 1)
    with torch.no_grad():
        net.weight.copy_(torch.tensor([[1.0, -1.0]]))
        net.bias.zero_()
    policy = AbstractPolicy.from_network(grid, nn.Sequential(net), ActionSpec.discrete(1))
    for relaxation in Relaxation:
        lo, hi = PolicyBounds(policy).output_bounds([[0]], [[15]], relaxation)
        assert lo[0, 0] <= -0.25 <= hi[0, 0]
        # What remains is the allowance for float32 execution, gamma(3) (|lower| + |upper|).
        assert hi[0, 0] - lo[0, 0] < 4e-6


def test_cell_box_features_and_gaps():
    box = cell_box(GRID, [[0, 0, 0]], [[17, 13, 11]])
    lowers = [e.astype(np.float32) for e in GRID.edges]
    assert np.array_equal(box.lower[0, :3], [lowers[i][0] for i in range(3)])
    assert np.array_equal(box.upper[0, :3], [lowers[i][-2] for i in range(3)])
    gaps = box.lower[0, 3:], box.upper[0, 3:]
    assert (gaps[0] < np.asarray(GRID.granularity)).all()
    assert (gaps[1] > np.asarray(GRID.granularity)).all()


def test_bad_cell_boxes_are_refused():
    with pytest.raises(StateError, match=r"0 <= lo <= hi < \(18, 14, 12\)"):
        cell_box(GRID, [[0, 0, 0]], [[18, 0, 0]])
    with pytest.raises(StateError, match="0 <= lo <= hi"):
        cell_box(GRID, [[2, 0, 0]], [[1, 0, 0]])
    with pytest.raises(StateError, match=r"\(B, 3\)"):
        cell_box(GRID, [[0, 0]], [[0, 0]])
