"""A local Ray instance with 2 CPUs, started once for the whole test session (about 5 s)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def ray_instance():
    """Ray connected to a fresh local instance; executors built meanwhile reuse it."""
    ray = pytest.importorskip("ray", reason="the ray extra is not installed")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        yield ray
    finally:
        ray.shutdown()
