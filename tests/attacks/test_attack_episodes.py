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


def test_a_block_depends_only_on_its_seeds_and_its_stream(mc_policy):
    rng = np.random.default_rng(7)
    parts = _run(mc_policy, _gaussian, rng, 2)  # blocks (3, 4) and (5,)
    child = np.random.default_rng(7).spawn(2)[1]
    alone = _run(mc_policy, _gaussian, child, None, seeds=(5,))
    assert parts.returns[2] == alone.returns[0] and parts.changed[2] == alone.changed[0]
    again = _run(mc_policy, _gaussian, np.random.default_rng(7), 2)
    _same(again, parts)


def test_block_must_be_positive(mc_policy):
    with pytest.raises(ConfigError, match="block must be a positive number of episodes, got 0"):
        _run(mc_policy, None, np.random.default_rng(0), 0)
