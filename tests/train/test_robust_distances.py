"""The guide's pair distances equal ``Norm.of`` on the per-dimension gaps, bit for bit.

The guide lays the gaps out dimension-first and takes the norm over the leading axis; training
reproducibility (the bundled checkpoints) relies on that giving exactly the values of a norm
over the trailing axis.
"""

import numpy as np
import pytest

from fakes import random_policy
from sarob_audit.certify.norms import Norm
from sarob_audit.train.robust import CertificateGuide, RobustConfig


def _gaps(guide, states, pair_rows, pair_cells):
    """``(M, n)`` gap from each pair's state to its cell, as the one-line formula states it."""
    grid = guide.policy.grid
    g, w = grid.granularity_array, guide.weights
    own = grid.cell_index(states)[pair_rows]  # (M, n)
    offset = pair_cells - own
    corner = np.where(offset > 0, offset, offset + 1) * g / w
    frac = (states[pair_rows] - (grid.low_array + own * g)) / w
    return np.maximum(0.0, np.sign(offset).astype(np.float64) * (corner - frac))


@pytest.mark.parametrize("norm", list(Norm))
@pytest.mark.parametrize("n", [1, 2, 3])
def test_pair_distances_are_the_norm_of_the_gaps_exactly(norm, n):
    policy = random_policy(n, seed=11 + n, n_actions=3)
    cfg = RobustConfig(k=0.0, target_radius=0.5, norm=norm, cells_per_state=50)
    guide = CertificateGuide(policy, cfg)
    rng = np.random.default_rng(n)
    lo, hi = policy.grid.low_array, policy.grid.high_array
    states = rng.uniform(lo, hi, size=(200, n))
    got = guide.targets(states)
    assert len(got) > 0, "the fake policy should have pairs to find"
    want = norm.of(_gaps(guide, states, got.rows, got.cells))
    np.testing.assert_array_equal(got.distance, want)
