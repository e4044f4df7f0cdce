import numpy as np
import pytest

from sarob_audit.core.image import ImageGrid
from sarob_audit.core.policy import AbstractPolicy, cnn_arch, tiny_cnn_arch


@pytest.fixture(scope="session")
def tiny_policy():
    """A random tiny CNN on 2x12x12 frames with the paper's granularity 8 (32 cells)."""
    grid = ImageGrid((2, 12, 12), 0, 256, 8)
    return AbstractPolicy.cnn(grid, 3, arch=tiny_cnn_arch(grid.obs_shape, 3), seed=1)


@pytest.fixture(scope="session")
def micro_policy():
    """A CNN on 1x3x3 frames with 2 cells per pixel: 512 cell combinations to enumerate."""
    grid = ImageGrid((1, 3, 3), 0, 256, 128)
    arch = cnn_arch((2, 3, 3), [[3, 2, 1]], [4], 3, input_scale=1 / 64)
    return AbstractPolicy.cnn(grid, 3, arch=arch, seed=7)


@pytest.fixture
def frames():
    return np.random.default_rng(0).integers(0, 256, (6, 2, 12, 12)).astype(np.float64)
