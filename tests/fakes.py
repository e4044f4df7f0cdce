"""Small fakes for tests: hand-checkable and random abstract policies."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from sarob_audit import AbstractPolicy, ActionSpec, Grid
from sarob_audit.core.policy import build_network, mlp_arch


def threshold_policy(grid: Grid | None = None) -> AbstractPolicy:
    """Hand-checkable policy on [0, 1]^2 with cells of 0.25: action 0 iff x >= 0.75, else 1.

    Q0 = lower bound of x, Q1 = 0.6: the lower bound is 0.75 only in the last column.
    """
    grid = grid or Grid([0.0, 0.0], [1.0, 1.0], 0.25)
    net = nn.Sequential(nn.Linear(4, 2))
    with torch.no_grad():
        net[0].weight.zero_()
        net[0].bias.zero_()
        net[0].weight[0, 0] = 1.0
        net[0].bias[1] = 0.6
    return AbstractPolicy.from_network(grid, net, ActionSpec.discrete(2), arch=mlp_arch([4, 2]))


def velocity_policy(tilt: float = 0.0) -> AbstractPolicy:
    """MountainCar on an 18x14 grid: push in the direction of the velocity cell's midpoint
    (Q = +-50 * (lo + hi)), and with ``tilt`` a little more to the right as the position grows."""
    grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    arch = mlp_arch([4, 3])
    net = build_network(arch)
    with torch.no_grad():
        net[0].weight.zero_()
        net[0].bias.zero_()
        net[0].weight[0, 1] = net[0].weight[0, 3] = -50.0
        net[0].weight[2, 1] = net[0].weight[2, 3] = 50.0
        if tilt:
            net[0].weight[2, 0] = net[0].weight[2, 2] = tilt
            net[0].weight[0, 0] = net[0].weight[0, 2] = -tilt
        net[0].bias[1] = 0.05
    return AbstractPolicy(grid, net, ActionSpec.discrete(3), arch=arch, env_id="MountainCar-v0")


def random_policy(n: int, seed: int, n_actions: int = 3, hidden=(16,)) -> AbstractPolicy:
    """A random MLP on a random grid with per-dimension granularity."""
    rng = np.random.default_rng(seed)
    k = rng.integers(2, 7, size=n)
    g = rng.uniform(0.1, 1.0, size=n)
    low = rng.uniform(-2.0, 0.0, size=n)
    grid = Grid(low, low + k * g, g)
    return AbstractPolicy.mlp(grid, hidden, n_actions, seed=seed)
