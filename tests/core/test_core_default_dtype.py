"""Networks run in an explicit dtype: ``torch.set_default_dtype(torch.float64)`` changes nothing.

The abstraction layer emits float32 features, so every network a checkpoint or a builder makes
must hold float32 weights whatever torch's default dtype is. A user who calls
``torch.set_default_dtype(torch.float64)`` (common in scientific code) before ``load`` must get
the same actions and the same sweep as everyone else.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sarob_audit import AbstractPolicy, Grid, load, save, sweep
from sarob_audit.models import resolve_model

GRID = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
STATES = np.array([[-0.5, 0.0], [0.3, -0.05], [-1.3, 0.08], [0.59, 0.069]])


@pytest.fixture
def float64_default():
    before = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(before)


@pytest.fixture
def bundled_reference():
    """Actions and sweep of the bundled default model under the usual float32 default."""
    policy = load(resolve_model(None))
    return (
        policy,
        policy.act(policy.grid.cell_centre(policy.grid.unravel([0, 5, 17]))),
        sweep(policy),
    )


def test_load_then_sweep_under_a_float64_default(bundled_reference, float64_default):
    reference, ref_acts, ref_table = bundled_reference
    policy = load(resolve_model(None))
    states = policy.grid.cell_centre(policy.grid.unravel([0, 5, 17]))
    assert np.array_equal(policy.act(states), ref_acts)
    table = sweep(policy)
    assert np.array_equal(table.actions, ref_table.actions)
    assert all(p.dtype == torch.float32 for p in policy.net.parameters())


def test_a_new_mlp_policy_under_a_float64_default(float64_default):
    policy = AbstractPolicy.mlp(GRID, (8,), 3, seed=0)
    assert policy.act(STATES).shape == (4,)  # the layer's float32 features through the network
    assert all(p.dtype == torch.float32 for p in policy.net.parameters())


def test_the_usual_default_keeps_float32_end_to_end(tmp_path):
    """The control for the two tests above."""
    policy = AbstractPolicy.mlp(GRID, (8,), 3, seed=0)
    save(policy, tmp_path / "m.pt")
    again = load(tmp_path / "m.pt")
    assert all(p.dtype == torch.float32 for p in again.net.parameters())
    assert np.array_equal(again.act(STATES), policy.act(STATES))


def test_trainer_networks_under_a_float64_default(float64_default):
    """The trainers' own networks (normalised MLPs, SAC's export head) are float32 too."""
    from sarob_audit.train.common import normalized_mlp

    net = normalized_mlp(GRID, [4, 8, 3], "relu", seed=0)
    assert all(p.dtype == torch.float32 for p in net.parameters())
    feats = torch.from_numpy(GRID.features(GRID.cell_index(STATES)))
    assert net(feats).dtype == torch.float32
