"""The sb3 import builds its network in float32 whatever torch's default dtype."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from integrations.sb3_layout import base_data, dqn_tensors

from sarob_audit.envs.defaults import default_grid
from sarob_audit.integrations import import_sb3

GRID = default_grid("MountainCar-v0")


@pytest.fixture
def float64_default():
    before = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(before)


def test_import_under_a_float64_default_is_float32(sb3_zip, float64_default):
    path = sb3_zip(base_data("DQN", GRID), dqn_tensors([4, 8, 3], seed=1))
    policy = import_sb3(path, "MountainCar-v0")
    assert all(p.dtype == torch.float32 for p in policy.net.parameters())
    states = GRID.cell_centre(GRID.unravel(np.arange(GRID.n_cells)))
    torch.set_default_dtype(torch.float32)
    reference = import_sb3(path, "MountainCar-v0")
    assert np.array_equal(policy.act(states), reference.act(states))
