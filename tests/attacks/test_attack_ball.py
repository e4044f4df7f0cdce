"""The perturbation ball: samples stay inside, projections are projections, budgets hold as measured."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sarob_audit.attacks.ball import Ball
from sarob_audit.certify.norms import Norm

W = np.array([1.0, 0.5, 2.0])


@pytest.mark.parametrize("norm", list(Norm))
def test_uniform_and_corner_samples_lie_in_the_ball(norm):
    ball = Ball(norm, W)
    rng = np.random.default_rng(0)
    u = ball.uniform(rng, 2000, 0.3)
    assert (norm.of(u) <= 0.3).all()
    assert norm.of(u).max() > 0.25  # not collapsed to the centre
    c = ball.corners(rng, 200, 0.3)
    np.testing.assert_allclose(norm.of(c), 0.3, rtol=1e-12)


@pytest.mark.parametrize("norm", list(Norm))
def test_projection_lands_inside_and_keeps_inside_points(norm):
    ball = Ball(norm, W)
    gen = torch.Generator().manual_seed(0)
    u = torch.randn(500, 3, generator=gen, dtype=torch.float64)
    p = ball.project(u, 0.4)
    assert (torch.as_tensor(norm.of(p.numpy())) <= 0.4).all()
    small = u * 0.01
    torch.testing.assert_close(ball.project(small, 0.4), small)


def test_l1_projection_is_the_nearest_point():
    """Compare with a dense search over the l_1 sphere in 2-D."""
    ball = Ball(Norm.L1, np.ones(2))
    u = torch.tensor([[0.9, 0.4], [-0.2, 1.5], [0.05, -0.05]], dtype=torch.float64)
    p = ball.project(u, 0.5).numpy()
    t = np.linspace(0, 1, 20001)
    for k, row in enumerate(u.numpy()):
        if np.abs(row).sum() <= 0.5:
            np.testing.assert_allclose(p[k], row)
            continue
        sx, sy = np.sign(row[0]) or 1.0, np.sign(row[1]) or 1.0
        cand = np.stack([sx * 0.5 * t, sy * 0.5 * (1 - t)], axis=1)
        best = cand[np.argmin(((cand - row) ** 2).sum(axis=1))]
        np.testing.assert_allclose(p[k], best, atol=1e-4)


def test_contain_pulls_rows_back_within_the_measured_budget():
    ball = Ball(Norm.INF, np.array([0.3]))
    s = np.array([[0.1], [-7.3]])
    x = s + np.array([[0.3 * 0.2 + 1e-12], [-0.06]])
    y = ball.contain(s, x, 0.2)
    assert (ball.size(y - s) <= 0.2).all()
    np.testing.assert_allclose(y, x, atol=1e-9)


def test_ascent_direction_per_norm():
    g = torch.tensor([[3.0, -4.0]], dtype=torch.float64)
    z = torch.zeros(1, 2, dtype=torch.float64)
    assert Ball(Norm.INF, np.ones(2)).ascent(z, g, 0.1).tolist() == [[0.1, -0.1]]
    np.testing.assert_allclose(Ball(Norm.L2, np.ones(2)).ascent(z, g, 0.5).numpy(), [[0.3, -0.4]])
    assert Ball(Norm.L1, np.ones(2)).ascent(z, g, 0.1).tolist() == [[0.0, -0.1]]
    assert Ball(Norm.INF, np.ones(2)).ascent(z, torch.zeros_like(g), 0.1).tolist() == [[0.0, 0.0]]
