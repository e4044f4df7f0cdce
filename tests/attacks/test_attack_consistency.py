"""Every attack goes through the consistency check, and the check does catch a broken certificate."""

from __future__ import annotations

import numpy as np
import pytest

from sarob_audit.attacks import parse, run_attacks
from sarob_audit.attacks.consistency import ConsistencyCheck
from sarob_audit.certify.norms import Norm
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConsistencyError

RS_TINY = "train_steps=60,data_episodes=2"

DISCRETE = [
    ("gaussian", "sigma=0.01"),
    ("random", "eps=0.01,corners=true"),
    ("pgd", "eps=0.01,steps=3"),
    ("rs", f"eps=0.01,steps=3,{RS_TINY}"),
    ("cell", "eps=0.01"),
    ("cell", f"eps=0.01,by=rs,{RS_TINY}"),
]

CONTINUOUS = [
    ("gaussian", "sigma=0.05"),
    ("random", "eps=0.2"),
    ("pgd", "eps=0.2,steps=3"),
    ("mad", "eps=0.2,steps=3"),
    ("critic", "eps=0.2,steps=3"),
    ("rs", f"eps=0.2,steps=3,{RS_TINY}"),
    ("rs-mad", f"eps=0.2,steps=3,{RS_TINY}"),
    ("cell", "eps=0.2"),
    ("cell", f"eps=0.2,by=rs,{RS_TINY}"),
    ("cell", "eps=0.2,by=distance"),
]


def _specs(items):
    return [s for kind, text in items for s in parse(kind, text)]


@pytest.mark.parametrize("norm", [Norm.INF, Norm.L2])
def test_every_discrete_attack_passes_the_check(mc_policy, norm):
    report = run_attacks(
        mc_policy,
        _specs(DISCRETE),
        episodes=2,
        seed=0,
        threat=ThreatModel.for_policy(mc_policy, norm),
    )
    assert report.consistent
    changed = {r.label: r.consistency.checked for r in report.results}
    assert changed["pgd eps=0.01 steps=3"] > 0 and changed["cell eps=0.01"] > 0
    for r in report.results:
        assert r.consistency.steps == r.stats.steps
        assert r.consistency.checked == int(r.stats.changed.sum())
        assert r.consistency.min_margin >= 0 or r.consistency.checked == 0


def test_every_continuous_attack_passes_the_check(pendulum):
    report = run_attacks(
        pendulum,
        _specs(CONTINUOUS),
        episodes=2,
        seed=0,
        threat=ThreatModel.for_policy(pendulum, "inf"),
    )
    assert report.consistent
    for r in report.results:
        assert r.consistency.checked == int(r.stats.changed.sum())
        if r.spec.kind.value != "gaussian":
            assert r.stats.norm_max <= r.spec.budget
    assert {r.spec.kind.value for r in report.results if r.bpda} == {
        "pgd",
        "mad",
        "critic",
        "rs",
        "rs-mad",
    }


def test_the_check_flags_a_change_below_an_inflated_certificate():
    threat = ThreatModel(Norm.INF, (1.0,) * 2)
    check = ConsistencyCheck(threat, lambda s: np.full(len(s), 1.0), lambda a, b: a != b)
    s = np.zeros((3, 2))
    check(s, s + 0.1, np.array([0, 0, 0]), np.array([1, 0, 1]))
    res = check.result()
    assert res.checked == 2 and res.violations == 2 and not res.ok
    assert res.examples[0].size == pytest.approx(0.1) and res.examples[0].radius == 1.0


def test_run_attacks_raises_on_a_violation(mc_policy, monkeypatch):
    import sarob_audit.attacks.run as run_mod

    def lying(policy, threat, table, cell_budget):
        return lambda states: np.full(len(states), np.inf)

    monkeypatch.setattr(run_mod, "certificate_radii", lying)
    with pytest.raises(ConsistencyError, match="smaller than the state's certificate"):
        run_attacks(mc_policy, parse("cell", "eps=0.01"), episodes=1)
    report = run_attacks(mc_policy, parse("cell", "eps=0.01"), episodes=1, strict=False)
    assert not report.consistent
    assert any("below the certificate" in w for w in report.warnings)
