"""The robust term: neighbour search against brute force, the surrogate's value and gradient,
Eq. 6, and that minimising the surrogate really raises certificates."""

import numpy as np
import pytest
import torch

from fakes import random_policy
from sarob_audit import AbstractPolicy, ActionSpec, Grid
from sarob_audit.certify import certify, sweep
from sarob_audit.certify.norms import Norm, box_distance, resolve_weights
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError
from sarob_audit.train import robust as robust_mod
from sarob_audit.train.robust import (
    CertificateGuide,
    RobustConfig,
    combine,
    eq6_loss,
    robust_loss,
)


def _noisy_policy(grid, seed, n_actions=3):
    pol = AbstractPolicy.mlp(grid, (16,), n_actions, seed=seed)
    with torch.no_grad():
        pol.net[0].weight.mul_(8.0)  # many action boundaries, so many pairs to find
    return pol


def _states(grid, count, seed):
    rng = np.random.default_rng(seed)
    lo, hi = grid.low_array, grid.high_array
    pad = 0.1 * (hi - lo)  # some states outside the grid: clamped into edge cells
    return rng.uniform(lo - pad, hi + pad, size=(count, grid.n))


def _brute_pairs(policy, states, norm, weights, radius):
    """Per state: sorted (distance, flat cell) of every differing cell closer than radius."""
    grid = policy.grid
    every = grid.unravel(np.arange(grid.n_cells))
    acts = policy.cell_actions(every)
    lo, hi = grid.cell_region(every)
    w = resolve_weights(weights, grid.low_array, grid.high_array)
    out = []
    for s, a in zip(states, policy.act(states)):
        d = box_distance(s[None, :], lo, hi, w, norm)
        keep = (acts != a) & (d < radius)
        out.append(sorted(zip(d[keep], grid.ravel(every[keep]))))
    return out


CASES = [
    (Norm.INF, None, 0.02),
    (Norm.L2, "range", 0.08),
    (Norm.L1, (1.0, 0.1), 0.05),
]


@pytest.mark.parametrize("norm,weights,radius", CASES)
@pytest.mark.parametrize("use_table", [True, False])
def test_targets_match_brute_force(norm, weights, radius, use_table, monkeypatch):
    if not use_table:
        monkeypatch.setattr(robust_mod, "TABLE_LIMIT", 0)
    grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    policy = _noisy_policy(grid, seed=4)
    cfg = RobustConfig(k=0.5, target_radius=radius, norm=norm, weights=weights, cells_per_state=3)
    guide = CertificateGuide(policy, cfg)
    assert guide.uses_table is use_table
    states = _states(grid, 300, seed=1)
    got = guide.targets(states)
    brute = _brute_pairs(policy, states, norm, weights, radius)
    exact = certify(policy, states, ThreatModel.for_policy(policy, norm, weights)).radius
    assert any(brute), "the fake policy should have pairs to find"
    for i, pairs in enumerate(brute):
        mine = got.rows == i
        assert mine.sum() == min(3, len(pairs))
        want = np.array([d for d, _ in pairs[:3]])
        np.testing.assert_allclose(np.sort(got.distance[mine]), want, rtol=0, atol=1e-12)
        if pairs:  # the nearest pair is the witness: it sets eps_bar
            assert got.nearest[i] == pytest.approx(exact[i], abs=1e-12)
        else:
            assert np.isinf(got.nearest[i]) and exact[i] >= radius * (1 - 1e-12)
    assert np.all(policy.cell_actions(got.cells) != policy.act(states)[got.rows])
    np.testing.assert_array_equal(got.state_actions, policy.act(states)[got.rows])


def test_targets_in_higher_dimension_with_edge_cells():
    policy = random_policy(3, seed=7, n_actions=4)
    radius = 0.6
    guide = CertificateGuide(policy, RobustConfig(k=0.0, target_radius=radius, cells_per_state=50))
    states = _states(policy.grid, 120, seed=3)
    got = guide.targets(states)
    brute = _brute_pairs(policy, states, Norm.INF, None, radius)
    assert sum(len(p) for p in brute) == len(got) > 0
    for i, pairs in enumerate(brute):
        flat = np.sort(policy.grid.ravel(got.cells[got.rows == i]))
        np.testing.assert_array_equal(flat, np.sort([c for _, c in pairs]))


@pytest.mark.parametrize("continuous", [False, True])
@pytest.mark.parametrize("size", [32, 24])
def test_blocks_match_each_block_searched_alone(size, continuous):
    """Block j holds exactly the pairs of rows j*size .. (j+1)*size - 1, renumbered from 0."""
    grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    if continuous:
        spec = ActionSpec.continuous([-1.0], [1.0], tau=0.05)
        policy = AbstractPolicy.mlp(grid, (16,), action=spec, seed=3)
        with torch.no_grad():
            policy.net[0].weight.mul_(8.0)
    else:
        policy = _noisy_policy(grid, 4)
    guide = CertificateGuide(policy, RobustConfig(k=0.5, target_radius=0.03))
    states = _states(grid, 64, seed=2)
    whole = guide.targets(states)
    blocks = guide.blocks(whole, size)
    assert len(blocks) == -(-64 // size)
    assert sum(len(b) for b in blocks) == len(whole) > 0
    for j, block in enumerate(blocks):
        alone = guide.targets(states[j * size : (j + 1) * size])
        np.testing.assert_array_equal(block.rows.numpy(), alone.rows)
        np.testing.assert_array_equal(block.state_actions.numpy(), alone.state_actions)
        torch.testing.assert_close(block.x, guide.cell_features(alone.cells), rtol=0, atol=0)


def test_stencil_too_large_is_refused():
    grid = Grid([0.0, 0.0], [1.0, 1.0], 0.01)
    with pytest.raises(ConfigError, match="target radius 0.5 spans .* cells around each state"):
        CertificateGuide(
            AbstractPolicy.mlp(grid, (4,), 2, seed=0), RobustConfig(k=0.5, target_radius=0.5)
        )


@pytest.mark.parametrize(
    "changes,message",
    [
        ({"k": 1.5}, "robust k must lie in \\[0, 1\\]"),
        ({"target_radius": 0.0}, "target radius must be a positive number"),
        ({"margin": -1.0}, "robust margin must be >= 0"),
        ({"cells_per_state": 0}, "cells per state must be at least 1"),
        ({"norm": "7"}, "unknown norm"),
    ],
)
def test_bad_config_is_named(changes, message):
    with pytest.raises(ConfigError, match=message):
        RobustConfig(**changes).validate()


def test_discrete_hinge_value_and_gradient_equal_the_plain_hinge():
    torch.manual_seed(0)
    z = torch.randn(40, 4, requires_grad=True)
    a = torch.randint(0, 4, (40,))
    loss = robust_loss(z, a, ActionSpec.discrete(4), margin=0.3, n_states=16)
    loss.backward()
    mine = z.grad.clone()
    z.grad = None
    own = z.gather(1, a.view(-1, 1)).squeeze(1)
    rival = z.scatter(1, a.view(-1, 1), float("-inf")).max(dim=1).values
    plain = torch.relu(0.3 - (own - rival)).sum() / 16
    plain.backward()
    assert loss.item() == pytest.approx(plain.item(), rel=1e-6)
    assert torch.allclose(mine, z.grad)
    assert mine.abs().sum() > 0


def test_hinge_is_zero_once_the_margin_is_met():
    z = torch.tensor([[2.0, 0.0, 1.0]], requires_grad=True)
    spec = ActionSpec.discrete(3)
    assert robust_loss(z, torch.tensor([0]), spec, margin=0.5, n_states=1).item() == 0.0
    assert robust_loss(z, torch.tensor([0]), spec, margin=1.5, n_states=1).item() == pytest.approx(
        0.5
    )


def test_continuous_penalty_is_squared_action_distance():
    spec = ActionSpec.continuous([-2.0], [2.0])
    out = torch.zeros(2, 1, requires_grad=True)  # action 0.0 at both cells
    target = torch.tensor([[1.0], [-0.5]])
    loss = robust_loss(out, target, spec, margin=0.0, n_states=4)
    assert loss.item() == pytest.approx((1.0 + 0.25) / 4)
    loss.backward()
    assert out.grad.abs().sum() > 0


def test_no_pairs_gives_zero_with_a_graph():
    z = torch.zeros(0, 3, requires_grad=True)
    loss = robust_loss(
        z, torch.zeros(0, dtype=torch.long), ActionSpec.discrete(3), margin=0.1, n_states=8
    )
    assert loss.item() == 0.0 and loss.requires_grad


def test_eq6():
    assert eq6_loss([1.0, 3.0]) == pytest.approx(0.5)
    assert eq6_loss([0.1, np.inf]) == 0.0
    assert eq6_loss([0.0, 0.0]) == np.inf


def test_combine_with_k_one_is_the_nominal_loss_itself():
    nominal = torch.tensor(2.0, requires_grad=True)
    assert combine(nominal, torch.tensor(5.0), 1.0) is nominal
    assert combine(nominal, torch.tensor(5.0), 0.25).item() == pytest.approx(0.25 * 2 + 0.75 * 5)


def test_minimising_the_surrogate_raises_certificates():
    """Gradient steps on the surrogate alone push every batch certificate to the target."""
    grid = Grid([0.0, 0.0], [1.0, 1.0], 0.05)
    policy = _noisy_policy(grid, seed=2)
    radius = 0.1  # a fraction of each dimension's range
    cfg = RobustConfig(k=0.0, target_radius=radius, margin=0.2, weights="range")
    guide = CertificateGuide(policy, cfg)
    states = _states(grid, 64, seed=5)
    before = certify(
        policy, states, ThreatModel.for_policy(policy, weights="range"), table=sweep(policy)
    ).radius
    assert np.mean(before < radius) > 0.15
    opt = torch.optim.Adam(policy.net.parameters(), lr=1e-2)
    for _ in range(300):
        guide.refresh()
        pairs = guide.targets(states)
        if len(pairs) == 0:
            break
        out = policy.cell_outputs(torch.from_numpy(pairs.cells))
        loss = robust_loss(
            out, torch.from_numpy(pairs.state_actions), policy.action, margin=0.2, n_states=64
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = certify(
        policy, states, ThreatModel.for_policy(policy, weights="range"), table=sweep(policy)
    ).radius
    assert np.mean(after < radius) < 0.5 * np.mean(before < radius)
    assert np.median(after) >= np.median(before)


def test_ramp_grows_the_radius_linearly():
    cfg = RobustConfig(k=0.5, target_radius=0.04, ramp_start=0.25, ramp_end=0.75)
    assert [cfg.radius_at(p) for p in (0.0, 0.2, 0.25, 0.5, 0.75, 1.0)] == pytest.approx(
        [0.0, 0.0, 0.0, 0.02, 0.04, 0.04]
    )
    assert RobustConfig(k=0.5, target_radius=0.04).radius_at(0.0) == 0.04
    assert RobustConfig(k=1.0, target_radius=0.04).radius_at(0.5) == 0.0
    on_at_half = RobustConfig(k=0.5, target_radius=0.04, ramp_start=0.5, ramp_end=0.5)
    assert [on_at_half.radius_at(p) for p in (0.49, 0.5, 1.0)] == [0.0, 0.04, 0.04]
    with pytest.raises(ConfigError, match="ends"):
        RobustConfig(k=0.5, ramp_start=0.6, ramp_end=0.2).validate()


def test_smaller_radius_finds_a_subset():
    grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    guide = CertificateGuide(_noisy_policy(grid, 4), RobustConfig(k=0.5, target_radius=0.03))
    states = _states(grid, 200, seed=8)
    full, part = guide.targets(states), guide.targets(states, radius=0.01)
    assert 0 < len(part) < len(full)
    assert np.all(part.distance < 0.01)


@pytest.mark.parametrize("norm", [Norm.INF, Norm.L2])
def test_axis_stencil_finds_exactly_the_differing_axis_cells_within_the_radius(norm, monkeypatch):
    """Grids too large for a table and a box stencil (11-D and up) search along the axes: every
    pair is a differing cell within the radius, and every such cell on an axis is found."""
    monkeypatch.setattr(robust_mod, "TABLE_LIMIT", 0)
    monkeypatch.setattr(robust_mod, "MAX_STENCIL", 20)
    policy = random_policy(4, seed=11, n_actions=3)
    radius = 0.9
    cfg = RobustConfig(k=0.5, target_radius=radius, norm=norm, cells_per_state=1000)
    guide = CertificateGuide(policy, cfg)
    assert guide.axis_only and not guide.uses_table
    states = _states(policy.grid, 150, seed=5)
    got = guide.targets(states)
    grid = policy.grid
    own = grid.cell_index(states)
    found = 0
    for i, pairs in enumerate(_brute_pairs(policy, states, norm, None, radius)):
        on_axis = [
            (d, c)
            for d, c in pairs
            if np.count_nonzero(grid.unravel(np.array([c]))[0] - own[i]) == 1
        ]
        mine = got.rows == i
        np.testing.assert_array_equal(
            np.sort(grid.ravel(got.cells[mine])), np.sort([c for _, c in on_axis])
        )
        np.testing.assert_allclose(
            np.sort(got.distance[mine]), [d for d, _ in on_axis], rtol=0, atol=1e-12
        )
        found += len(on_axis)
    assert found > 0
