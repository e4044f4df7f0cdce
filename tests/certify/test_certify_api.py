"""The public entry points: ``sarob_audit.certify`` / ``sarob_audit.sweep``, option checks, timing."""

import dataclasses

import numpy as np
import pytest
import torch

import sarob_audit
from sarob_audit import AbstractPolicy, ActionSpec, Grid
from sarob_audit.certify import Norm, certify, sweep
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError


def _policy():
    return AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.125), (8,), 3, seed=2)


def test_top_level_names_are_the_functions():
    pol = _policy()
    states = np.random.default_rng(0).uniform(0, 1, size=(5, 2))
    table = sarob_audit.sweep(pol)
    assert sarob_audit.sweep is sweep
    assert np.array_equal(table.actions, sweep(pol).actions)
    got = sarob_audit.certify(pol, states, ThreatModel.for_policy(pol, "2"), table=table)
    want = certify(pol, states, ThreatModel.for_policy(pol, "2"), table=table)
    assert np.array_equal(got.radius, want.radius) and np.array_equal(
        got.witness_cell, want.witness_cell
    )
    from sarob_audit import certify as entry

    assert entry(pol, states).strategy.value == "global"
    from sarob_audit.certify.maps import certificate_map  # the sub-package still imports

    assert certificate_map(table).shape == (8, 8)


def test_cell_budget_must_be_positive():
    with pytest.raises(ConfigError, match="cell budget must be at least 1, got 0"):
        certify(_policy(), [[0.5, 0.5]], None, CertifyOptions("local", cell_budget=0))


def test_unknown_norm():
    with pytest.raises(ConfigError, match="unknown norm '3': use inf, 2 or 1"):
        pol = _policy()
        certify(pol, [[0.5, 0.5]], ThreatModel.for_policy(pol, norm="3"))
    with pytest.raises(ConfigError, match="unknown norm"):
        Norm.parse("max")


def test_seconds_include_the_sweep_of_a_handed_in_table():
    pol = _policy()
    table = sweep(pol)
    certs = certify(pol, [[0.5, 0.5]], table=table)
    assert certs.sweep_seconds == table.seconds > 0
    assert certs.seconds >= certs.sweep_seconds
    own = certify(pol, [[0.5, 0.5]], options=CertifyOptions("global"))
    assert 0 < own.sweep_seconds <= own.seconds
    local = certify(pol, [[0.5, 0.5]], options=CertifyOptions("local"))
    assert local.sweep_seconds == 0 and local.seconds > 0
    # The local strategy does not use a handed-in table, so its sweep is not counted.
    slow = dataclasses.replace(table, seconds=1000.0)  # a sweep that took 1000 s
    unused = certify(pol, [[0.5, 0.5]], options=CertifyOptions("local"), table=slow)
    assert unused.sweep_seconds == 0 and 0 < unused.seconds < 1000.0


class _ThreadProbe(torch.nn.Module):
    """A linear network that records torch's thread count at every forward pass."""

    def __init__(self, n_in: int):
        super().__init__()
        self.lin = torch.nn.Linear(n_in, 2)
        self.seen: list[int] = []

    def forward(self, x):
        self.seen.append(torch.get_num_threads())
        return self.lin(x)


@pytest.mark.parametrize(("cells_per_dim", "single"), [(16, True), (256, False)])
def test_small_sweeps_run_on_one_thread_and_restore_the_count(cells_per_dim, single):
    grid = Grid([0, 0], [1, 1], 1 / cells_per_dim)
    probe = _ThreadProbe(4)
    pol = AbstractPolicy.from_network(grid, probe, ActionSpec.discrete(2))
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        sweep(pol)
        assert torch.get_num_threads() == 2
        assert set(probe.seen) == ({1} if single else {2})
    finally:
        torch.set_num_threads(before)
