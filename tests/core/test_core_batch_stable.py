"""A state's network outputs do not depend on the batch it is evaluated in."""

import numpy as np
import torch

from sarob_audit import load
from sarob_audit.core.policy import MIN_ROWS, batch_stable
from sarob_audit.models import resolve_model


def test_rows_of_small_batches_equal_the_same_rows_of_a_large_one():
    policy = load(resolve_model("hopper-ddpg-robust"))  # continuous actions: last bits matter
    grid = policy.grid
    states = np.random.default_rng(1).uniform(grid.low_array, grid.high_array, (64, grid.n))
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # as attacks run networks of this size
    try:
        whole = policy.act(states)
        for size in (1, 2, 3, MIN_ROWS, 10):
            for start in (0, 7):
                np.testing.assert_array_equal(
                    policy.act(states[start : start + size]), whole[start : start + size]
                )
        x = torch.tensor(states, dtype=torch.float64, requires_grad=True)
        (grad,) = torch.autograd.grad(policy(x, straight_through=True).sum(), x)
        for size in (1, 2, 3):
            y = x[:size].detach().requires_grad_(True)
            (g,) = torch.autograd.grad(policy(y, straight_through=True).sum(), y)
            np.testing.assert_array_equal(g.numpy(), grad[:size].numpy())
    finally:
        torch.set_num_threads(before)


def test_padding_is_dropped_and_empty_batches_pass_through():
    net = torch.nn.Linear(3, 2)
    x = torch.randn(2, 3)
    assert batch_stable(net, x).shape == (2, 2)
    assert batch_stable(net, torch.zeros(0, 3)).shape == (0, 2)
