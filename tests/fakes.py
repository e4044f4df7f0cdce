"""Small fakes for tests: hand-checkable and random abstract policies."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from sarob_audit import AbstractPolicy, ActionSpec, Grid
from sarob_audit.core.policy import mlp_arch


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


def random_policy(n: int, seed: int, n_actions: int = 3, hidden=(16,)) -> AbstractPolicy:
    """A random MLP on a random grid with per-dimension granularity."""
    rng = np.random.default_rng(seed)
    k = rng.integers(2, 7, size=n)
    g = rng.uniform(0.1, 1.0, size=n)
    low = rng.uniform(-2.0, 0.0, size=n)
    grid = Grid(low, low + k * g, g)
    return AbstractPolicy.mlp(grid, hidden, n_actions, seed=seed)
