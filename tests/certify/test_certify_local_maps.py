"""Local search budget, the certificate map and same-action regions."""

import numpy as np
import pytest
from scipy import ndimage

from fakes import random_policy, threshold_policy
from sarob_audit import AbstractPolicy, Grid
from sarob_audit.certify import certify, sweep
from sarob_audit.certify.maps import action_regions, certificate_map
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError, GridTooLargeError


def test_local_budget_gives_sound_lower_bound_marked_not_exact():
    policy = random_policy(4, seed=3)
    states = np.random.default_rng(0).uniform(
        policy.grid.low_array, policy.grid.high_array, (30, 4)
    )
    exact = certify(policy, states, ThreatModel.for_policy(policy, "inf"), CertifyOptions("global"))
    capped = certify(
        policy, states, ThreatModel.for_policy(policy, "inf"), CertifyOptions("local", 3)
    )
    assert not capped.all_exact
    assert np.all(capped.radius <= exact.radius)
    assert np.all(capped.cells_evaluated <= 3)
    same = capped.exact
    assert np.array_equal(capped.radius[same], exact.radius[same])
    assert np.all(capped.witness_cell[~same] == -1)


def _plane_policy_11d():
    """11-D policy whose action flips where x0 crosses 0.125 (Q0 = lower bound of x0, Q1 = 0.06)."""
    import torch
    from torch import nn

    from sarob_audit import ActionSpec
    from sarob_audit.core.policy import mlp_arch

    grid = Grid([-1.0] * 11, [1.0] * 11, 2 / 16)  # 16^11 = 1.8e13 cells
    net = nn.Sequential(nn.Linear(22, 2))
    with torch.no_grad():
        net[0].weight.zero_()
        net[0].bias.zero_()
        net[0].weight[0, 0] = 1.0
        net[0].bias[1] = 0.06
    return AbstractPolicy.from_network(grid, net, ActionSpec.discrete(2), arch=mlp_arch([22, 2]))


def test_too_large_to_sweep_says_how_large_and_what_to_do():
    policy = _plane_policy_11d()
    with pytest.raises(
        GridTooLargeError, match=r"grid has 1\.76e\+13 cells .*use --strategy local"
    ):
        certify(policy, np.zeros((1, 11)), options=CertifyOptions("global"))


@pytest.mark.parametrize(("chosen", "expected"), [("auto", "bab"), ("local", "local")])
@pytest.mark.parametrize("norm", ["inf", "2", "1"])
def test_searches_are_exact_on_an_11_dimensional_grid_without_a_table(norm, chosen, expected):
    policy = _plane_policy_11d()
    rng = np.random.default_rng(2)
    states = rng.uniform(-1, 1, size=(6, 11))
    states[:, 0] = [0.07, 0.1, 0.124, 0.125, 0.15, 0.18]  # within half a cell of the flip
    # auto picks bab for a grid this large
    c = certify(policy, states, ThreatModel.for_policy(policy, norm), CertifyOptions(chosen))
    assert c.strategy.value == expected and c.all_exact
    assert np.allclose(c.radius, np.abs(states[:, 0] - 0.125), rtol=1e-9, atol=0)
    assert np.all(policy.act(c.witness) != c.actions)
    assert c.cells_evaluated.max() < 100_000


@pytest.mark.parametrize("unit_weights", [True, False])
@pytest.mark.parametrize("norm", ["inf", "2", "1"])
def test_certificate_map_equals_certificates_of_cell_centres(norm, unit_weights):
    for seed in range(30):
        policy = random_policy(2 + seed % 3, seed=seed)
        grid = policy.grid
        table = sweep(policy)
        rng = np.random.default_rng(seed)
        w = np.ones(grid.n) if unit_weights else rng.uniform(0.5, 2.0, size=grid.n)
        centres = grid.cell_centre(grid.unravel(np.arange(grid.n_cells)))
        want = certify(policy, centres, ThreatModel.for_policy(policy, norm, w), table=table).radius
        got = certificate_map(table, ThreatModel.build(table.grid, norm, w)).reshape(-1)
        assert np.all((np.isinf(got) & np.isinf(want)) | np.isclose(got, want, rtol=1e-9))


def test_certificate_map_by_hand():
    table = sweep(threshold_policy())  # action 0 only in the last column (x >= 0.75)
    m = certificate_map(table, ThreatModel.build(table.grid, "inf"))
    assert np.allclose(m, np.array([0.625, 0.375, 0.125, 0.125])[:, None])  # rows are x


@pytest.mark.parametrize("norm", ["inf", "2", "1"])
def test_certificate_map_stripe_needs_the_shift_equal_to_the_bound(norm):
    # Action 1 in columns 2-3 of a 4x4 grid of unit cells: column 0's centre is 1.5 away
    # along one axis, exactly the single-axis bound, so that shift must still be applied.
    from sarob_audit.certify.sweep import ActionTable

    grid = Grid([0, 0], [4, 4], 1.0)
    actions = np.zeros((4, 4), dtype=np.int8)
    actions[:, 2:] = 1
    table = ActionTable(grid, threshold_policy().action, actions, 0.0)
    m = certificate_map(table, ThreatModel.build(table.grid, norm))
    assert np.allclose(m, np.array([1.5, 0.5, 0.5, 1.5])[None, :])


def test_regions_are_the_connected_components():
    policy = random_policy(3, seed=11)
    table = sweep(policy)
    regions = action_regions(table)
    assert regions.size.sum() == policy.grid.n_cells
    for a in np.unique(table.actions):
        _, count = ndimage.label(table.actions == a)
        assert (regions.action == a).sum() == count
    for r in range(regions.count):
        assert np.all(table.actions[regions.labels == r] == regions.action[r])
        assert (regions.labels == r).sum() == regions.size[r]


def test_regions_by_hand():
    regions = action_regions(sweep(threshold_policy()))
    assert sorted(regions.size.tolist()) == [4, 12]


def test_continuous_tables_have_no_map():
    from sarob_audit import ActionSpec

    grid = Grid([0, 0], [1, 1], 0.5)
    pol = AbstractPolicy.mlp(grid, (4,), action=ActionSpec.continuous([-1], [1], tau=0.1), seed=0)
    with pytest.raises(ConfigError, match="discrete"):
        certificate_map(sweep(pol))
