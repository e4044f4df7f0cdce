"""Shared fixtures: tiny hand-checkable policies and saved checkpoints (fakes live in fakes.py)."""

from __future__ import annotations

import pytest

from fakes import threshold_policy
from sarob_audit import AbstractPolicy, Grid, save


@pytest.fixture
def hand_policy() -> AbstractPolicy:
    return threshold_policy()


@pytest.fixture
def saved_model(tmp_path):
    """A small discrete MountainCar-shaped checkpoint on disk."""
    grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.1, 0.01])
    policy = AbstractPolicy.mlp(grid, (16,), 3, env_id="MountainCar-v0", seed=0)
    policy.info = {"command": "test fixture", "seed": 0}
    path = tmp_path / "model.pt"
    save(policy, path)
    return path


@pytest.fixture(scope="session")
def ray_instance():
    """Ray connected to a fresh local instance with 2 CPUs (about 5 s), started once for the
    whole test session and stopped at its end; executors built meanwhile reuse it."""
    ray = pytest.importorskip("ray", reason="the ray extra is not installed")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        yield ray
    finally:
        ray.shutdown()
