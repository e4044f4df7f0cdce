"""Guarantees checked on the bundled default model (skipped while it is not installed).

* the exact cell attack is never weaker than PGD at the same eps: at every visited state where
  PGD changes the action, the cell attack changes it too;
* in episodes no attack beats a certificate, and Gaussian noise with sigma = 0 is the clean run.

Whether returns fall monotonically with eps is a property of the victim and the attack, not a
guarantee (one-step attacks can push a car into a better swing): ``run_attacks`` measures it and
warns, and the figures are reported rather than asserted.
"""

from __future__ import annotations

import numpy as np
import pytest

from sarob_audit.attacks import parse, run_attacks
from sarob_audit.attacks.cell import CellAttack
from sarob_audit.attacks.interface import AttackContext
from sarob_audit.attacks.pgd import PGDAttack
from sarob_audit.certify import sweep
from sarob_audit.core.checkpoint import load
from sarob_audit.core.threat import ThreatModel, Weights
from sarob_audit.models import DEFAULT_MODEL, bundled_models

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        DEFAULT_MODEL not in bundled_models(), reason="bundled default model not installed"
    ),
]

EPS = (0.01, 0.03, 0.05)


@pytest.fixture(scope="module")
def default_model():
    return load(bundled_models()[DEFAULT_MODEL])


def _visited(policy, episodes=5):
    from sarob_audit.envs.rollout import collect_states

    return collect_states(policy, policy.env_id, episodes=episodes, seed=0).states


@pytest.mark.parametrize("weights", [None, "range"])
def test_cell_changes_every_action_pgd_changes(default_model, weights):
    if not default_model.action.is_discrete:
        pytest.skip("the q-ranked cell attack is for discrete policies")
    ctx = AttackContext(
        default_model, ThreatModel.for_policy(default_model, "inf", weights), sweep(default_model)
    )
    states = _visited(default_model)
    clean = ctx.actions(states)
    for eps in EPS:
        pgd = PGDAttack(parse("pgd", f"eps={eps},steps=50")[0].config, ctx)
        cell = CellAttack(parse("cell", f"eps={eps}")[0].config, ctx, "cell")
        by_pgd = ctx.actions(pgd.perturb(states, clean, np.random.default_rng(0)).states) != clean
        by_cell = ctx.actions(cell.perturb(states, clean, None).states) != clean
        assert not (by_pgd & ~by_cell).any(), f"eps={eps}"


def test_episodes_are_consistent_and_sigma_zero_is_clean(default_model):
    budgets = "|".join(map(str, EPS))
    specs = (
        parse("gaussian", f"sigma=0|{budgets}")
        + parse("pgd", f"eps={budgets},steps=50")
        + parse("cell", f"eps={budgets}")
    )
    report = run_attacks(
        default_model,
        specs,
        episodes=10,
        seed=0,
        threat=ThreatModel.for_policy(default_model, weights=Weights.parse("range")),
    )
    assert report.consistent
    np.testing.assert_array_equal(report.result("gaussian sigma=0").returns, report.clean.returns)
