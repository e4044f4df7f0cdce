"""Small fixed-weight policies for the attack tests (MountainCar discrete, Pendulum continuous)."""

from __future__ import annotations

import pytest
import torch

from fakes import velocity_policy
from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import AbstractPolicy, ActionSpec, Extra, build_network, mlp_arch


def mlp_policy(seed: int = 0) -> AbstractPolicy:
    """MountainCar: a random-weight MLP on a finer grid (many small certificates)."""
    grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.05, 0.005])
    return AbstractPolicy.mlp(grid, hidden=(16,), n_actions=3, env_id="MountainCar-v0", seed=seed)


def bumpy_policy(seed: int = 0) -> AbstractPolicy:
    """A 2-D policy on [0, 1]^2 whose three actions form many regions (small certificates)."""
    pol = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.02), hidden=(32,), n_actions=3, seed=seed)
    with torch.no_grad():
        pol.net[0].weight.mul_(12)
        pol.net[0].bias.uniform_(-6, 6, generator=torch.Generator().manual_seed(seed))
    return pol.eval()


def pendulum_policy(with_critic: bool = False) -> AbstractPolicy:
    """Pendulum: a seeded MLP controller, optionally with a seeded state-action critic."""
    grid = Grid([-1, -1, -8], [1, 1, 8], [0.25, 0.25, 2.0])
    pol = AbstractPolicy.mlp(
        grid,
        hidden=(16,),
        action=ActionSpec.continuous([-2.0], [2.0]),
        env_id="Pendulum-v1",
        seed=3,
    )
    if with_critic:
        arch = mlp_arch([3 + 1, 16, 1])
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(5)
            critic = build_network(arch)
        pol = AbstractPolicy(
            pol.grid,
            pol.net,
            pol.action,
            arch=pol.arch,
            env_id=pol.env_id,
            extras={"critic": Extra(arch, critic, {"state_input": "raw"})},
        )
    return pol.eval()


@pytest.fixture
def mc_policy() -> AbstractPolicy:
    return velocity_policy()


@pytest.fixture
def mc_mlp() -> AbstractPolicy:
    return mlp_policy()


@pytest.fixture
def bumpy() -> AbstractPolicy:
    return bumpy_policy()


@pytest.fixture
def pendulum() -> AbstractPolicy:
    return pendulum_policy(with_critic=True)


@pytest.fixture
def pendulum_plain() -> AbstractPolicy:
    return pendulum_policy(with_critic=False)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    """RS critics never land in the real user cache during tests."""
    monkeypatch.setenv("SAROB_AUDIT_CACHE", str(tmp_path / "user-cache"))


@pytest.fixture(autouse=True)
def _one_thread():
    """Tiny networks: intra-op threads only add spin-wait overhead (run_attacks does the same)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
