"""The executor seam of certification: sweeps and certificate shards through any executor."""

import numpy as np
import pytest

from sarob_audit import AbstractPolicy, Grid
from sarob_audit.certify import certify, sweep
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.core.policy import ActionSpec
from sarob_audit.core.threat import ThreatModel


class Shuffled:
    """Runs the units here in reverse order and returns the results in order (as a remote
    backend may), counting the units it was given."""

    def __init__(self):
        self.units = 0

    def map(self, fn, units, *, shared=None, bar=None, sizes=None):
        self.units += len(units)
        out = {i: fn(shared, units[i]) for i in reversed(range(len(units)))}
        if bar is not None:
            bar.advance(sum(sizes) if sizes is not None else len(units))
        return [out[i] for i in range(len(units))]


def _policy(continuous=False):
    grid = Grid([0, 0, 0], [1, 1, 1], 0.125)
    if continuous:
        spec = ActionSpec.continuous([-1.0], [1.0], tau=0.05)
        return AbstractPolicy.mlp(grid, (16,), action=spec, seed=4)
    return AbstractPolicy.mlp(grid, (16,), 3, seed=4)


@pytest.mark.parametrize("continuous", [False, True])
def test_a_sweep_in_many_blocks_through_any_executor_is_the_plain_sweep(continuous):
    policy = _policy(continuous)
    executor = Shuffled()
    got = sweep(policy, chunk=8, executor=executor)  # 64 blocks of 8 cells
    assert executor.units == 64
    every = policy.grid.unravel(np.arange(policy.grid.n_cells))
    want = policy.cell_actions(every).reshape(got.actions.shape)
    np.testing.assert_array_equal(got.actions, want)
    np.testing.assert_array_equal(got.actions, sweep(policy).actions)


@pytest.mark.parametrize("strategy", ["global", "local", "bab"])
def test_certificate_shards_through_any_executor_give_the_same_certificates(strategy):
    policy = _policy()
    states = np.random.default_rng(0).uniform(-0.2, 1.2, size=(40, 3))
    threat = ThreatModel.build(policy.grid, "2", "range")
    options = CertifyOptions(strategy)
    plain = certify(policy, states, threat, options)
    executor = Shuffled()
    got = certify(policy, states, threat, options, executor=executor)
    assert executor.units >= (1 if strategy == "global" else 3)
    names = ("radius", "exact", "upper", "witness", "witness_cell", "witness_action", "actions")
    for name in names:
        np.testing.assert_array_equal(getattr(got, name), getattr(plain, name))
    assert got.threat == plain.threat == threat


class Workers(Shuffled):
    """A :class:`Shuffled` executor that says it has ``workers`` of them."""

    def __init__(self, workers):
        super().__init__()
        self.workers = workers


def test_shards_fill_every_worker_and_stay_at_most_the_local_size():
    from sarob_audit.certify.certifier import LOCAL_SHARD_STATES, UNITS_PER_WORKER, shard_states

    assert shard_states(1000, 1) == LOCAL_SHARD_STATES
    for n_states, n_workers in ((64, 2), (40, 4), (3, 8), (10_000, 2)):
        size = shard_states(n_states, n_workers)
        assert 1 <= size <= LOCAL_SHARD_STATES
        units = -(-n_states // size)
        assert units >= min(n_states, UNITS_PER_WORKER * n_workers) or size == LOCAL_SHARD_STATES


@pytest.mark.parametrize("strategy", ["local", "bab"])
def test_smaller_shards_for_more_workers_give_the_same_certificates(strategy):
    policy = _policy()
    states = np.random.default_rng(1).uniform(-0.2, 1.2, size=(40, 3))
    threat = ThreatModel.build(policy.grid, "inf")
    options = CertifyOptions(strategy)
    one = certify(policy, states, threat, options, executor=Workers(1))
    four = Workers(4)
    got = certify(policy, states, threat, options, executor=four)
    assert four.units == 40  # one state a unit: 40 states for 4 workers of 8 units each
    for name in ("radius", "exact", "upper", "witness", "witness_cell", "witness_action"):
        np.testing.assert_array_equal(getattr(got, name), getattr(one, name))
