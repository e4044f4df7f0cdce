"""RowStreams: every row of a batched draw comes from its own episode's stream."""

import numpy as np
import pytest

from sarob_audit.attacks.ball import Ball
from sarob_audit.attacks.streams import RowStreams
from sarob_audit.core.threat import Norm


def streams(*keys):
    return [np.random.default_rng([9, k]) for k in keys]


@pytest.mark.parametrize(
    "draw",
    [
        lambda g, b: g.standard_normal((b, 3)),
        lambda g, b: g.uniform(-0.5, 0.5, size=(b, 2)),
        lambda g, b: g.uniform(size=(b, 1)),
        lambda g, b: g.exponential(size=(b, 4)),
        lambda g, b: g.choice([-1.0, 1.0], size=(b, 3)),
        lambda g, b: g.choice([-1.0, 1.0], size=b),
        lambda g, b: g.integers(0, 5, size=b),
        lambda g, b: g.normal(1.0, 2.0, size=(b, 2)),
        lambda g, b: g.random((b, 2)),
    ],
)
def test_row_j_is_episode_js_own_draw_whatever_its_batch(draw):
    batch = draw(RowStreams(streams(0, 1, 2)), 3)
    for j in range(3):
        alone = draw(RowStreams(streams(j)), 1)  # the episode in a batch of its own
        np.testing.assert_array_equal(batch[j], alone[0])
    pair = draw(RowStreams(streams(2, 0)), 2)  # another batch, another order
    np.testing.assert_array_equal(pair[0], batch[2])
    np.testing.assert_array_equal(pair[1], batch[0])


@pytest.mark.parametrize("norm", [Norm.INF, Norm.L2, Norm.L1])
def test_ball_draws_per_episode(norm):
    ball = Ball(norm, np.ones(3))
    batch = ball.uniform(RowStreams(streams(4, 5)), 2, 0.1)
    alone = ball.uniform(RowStreams(streams(5)), 1, 0.1)
    np.testing.assert_array_equal(batch[1], alone[0])
    corners = ball.corners(RowStreams(streams(4, 5)), 2, 0.1)
    np.testing.assert_array_equal(corners[0], ball.corners(RowStreams(streams(4)), 1, 0.1)[0])


def test_a_draw_not_per_row_is_refused():
    rows = RowStreams(streams(0, 1))
    with pytest.raises(ValueError, match=r"one row per episode \(2\), got size=\(3, 2\)"):
        rows.standard_normal((3, 2))
    with pytest.raises(ValueError, match="size=None"):
        rows.uniform()
    with pytest.raises(ValueError, match="scalar parameters only"):
        rows.uniform(np.zeros(2), np.ones(2), size=(2, 2))
