"""run_episodes in blocks: the executor seam for attack episodes."""

import numpy as np
import pytest

from sarob_audit.attacks import parse
from sarob_audit.attacks.episodes import env_factory, run_episodes
from sarob_audit.attacks.gaussian import GaussianAttack
from sarob_audit.attacks.interface import AttackContext
from sarob_audit.certify import sweep
from sarob_audit.certify.norms import Norm
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError
from sarob_audit.progress import null_progress


def _run(policy, attack, rng, block, seeds=(3, 4, 5)):
    ctx = AttackContext(policy, ThreatModel(Norm.INF, (1.0,) * policy.grid.n), sweep(policy))
    make = env_factory(policy, "MountainCar-v0")
    envs = [make() for _ in seeds]
    try:
        return run_episodes(
            ctx,
            envs,
            list(seeds),
            attack and attack(ctx),
            rng,
            progress=null_progress(),
            description="test",
            block=block,
        )
    finally:
        for env in envs:
            env.close()


def _gaussian(ctx):
    return GaussianAttack(parse("gaussian", "sigma=0.02")[0].config, ctx)


def _same(a, b):
    np.testing.assert_array_equal(a.returns, b.returns)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    np.testing.assert_array_equal(a.changed, b.changed)
    np.testing.assert_array_equal(a.capped, b.capped)


@pytest.mark.parametrize("block", [1, 2])
def test_clean_episodes_do_not_depend_on_the_block_size(mc_policy, block):
    whole = _run(mc_policy, None, np.random.default_rng(0), None)
    parts = _run(mc_policy, None, np.random.default_rng(0), block)
    _same(parts, whole)
    assert parts.norm_sum == whole.norm_sum == 0.0


@pytest.mark.parametrize("block", [1, 2])
def test_attacked_episodes_do_not_depend_on_the_block_size(mc_policy, block):
    whole = _run(mc_policy, _gaussian, np.random.default_rng(7), None)
    parts = _run(mc_policy, _gaussian, np.random.default_rng(7), block)  # e.g. (3, 4) and (5,)
    _same(parts, whole)
    assert parts.norm_sum == whole.norm_sum > 0 and parts.norm_max == whole.norm_max
    other = _run(mc_policy, _gaussian, np.random.default_rng(8), block)
    assert not np.array_equal(other.changed, whole.changed) or other.norm_sum != whole.norm_sum


def test_block_must_be_positive(mc_policy):
    with pytest.raises(ConfigError, match="block must be a positive number of episodes, got 0"):
        _run(mc_policy, None, np.random.default_rng(0), 0)


class CopyingExecutor:
    """Runs each unit on pickled copies of ``shared`` and the unit, as a remote worker would
    (with cloudpickle, as Ray does), in reverse order: what a unit changes in its copies never
    reaches the caller."""

    def map(self, fn, units, *, shared=None, bar=None, sizes=None):
        import cloudpickle  # a gymnasium dependency

        def copy(x):
            return cloudpickle.loads(cloudpickle.dumps(x))

        out = {}
        for i in reversed(range(len(units))):
            out[i] = fn(copy(shared), copy(units[i]))
            if bar is not None:
                bar.advance(1 if sizes is None else sizes[i])
        return [out[i] for i in range(len(units))]


def _checked_run(policy, executor, block):
    from sarob_audit.attacks.consistency import ConsistencyCheck, certificate_radii
    from sarob_audit.progress import RichProgress

    table = sweep(policy)
    threat = ThreatModel(Norm.INF, (1.0,) * policy.grid.n)
    # A drawing progress reporter in the context, as the command line passes one.
    ctx = AttackContext(policy, threat, table, progress=RichProgress())
    make = env_factory(policy, "MountainCar-v0")
    envs = [make() for _ in range(3)]
    check = ConsistencyCheck(
        threat, certificate_radii(policy, threat, table), policy.action.differs
    )
    try:
        stats = run_episodes(
            ctx,
            envs,
            [3, 4, 5],
            _gaussian(ctx),
            np.random.default_rng(1),
            check=check,
            progress=null_progress(),
            description="test",
            executor=executor,
            block=block,
        )
    finally:
        for env in envs:
            env.close()
    return stats, check.result()


@pytest.mark.parametrize("block", [None, 1, 2])
def test_blocks_run_on_copies_give_the_same_run_and_check(mc_policy, block):
    from sarob_audit.backends import LocalExecutor

    here, here_check = _checked_run(mc_policy, LocalExecutor(), block)
    there, there_check = _checked_run(mc_policy, CopyingExecutor(), block)
    _same(there, here)
    assert here_check.steps == int(here.lengths.sum()) > 0
    assert there_check == here_check
