"""Episodes cut by the step cap are flagged; the run sweeps at most once and never when local."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sarob_audit.attacks import attack_document, episodes, parse, run_attacks
from sarob_audit.certify import certificate
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.certify.sweep import sweep
from sarob_audit.errors import ConfigError
from sarob_audit.serialize import dumps


def _no_sweep(*args, **kwargs):
    raise AssertionError("the run swept the policy")


def test_episodes_cut_by_the_cap_are_flagged(mc_policy, monkeypatch):
    monkeypatch.setattr(episodes, "MAX_EPISODE_STEPS", 30)  # MountainCar episodes last longer
    report = run_attacks(mc_policy, parse("gaussian", "sigma=0.01"), episodes=2, seed=0)
    for row in report.rows:
        assert row.stats.capped_episodes == 2
        assert np.array_equal(row.stats.lengths, [30, 30])
    doc = json.loads(dumps(attack_document(report)))
    assert [r["capped_episodes"] for r in (doc["clean"], *doc["results"])] == [2, 2]
    assert (
        "clean: 2 of 2 episodes were cut at the cap of 30 steps before they ended: "
        "their returns are partial" in report.notes
    )
    assert any(n.startswith("gaussian sigma=0.01: 2 of 2 episodes") for n in report.notes)


def test_complete_episodes_are_not_flagged(mc_policy):
    report = run_attacks(mc_policy, parse("gaussian", "sigma=0.01"), episodes=2, seed=0)
    assert all(r.stats.capped_episodes == 0 for r in report.rows)
    assert not any("cap" in n for n in report.notes)
    assert attack_document(report)["clean"]["capped_episodes"] == 0


def test_capped_episodes_show_in_the_table_notes(mc_policy, monkeypatch):
    from rich.console import Console

    from sarob_audit.cli import attack_cmd

    monkeypatch.setattr(episodes, "MAX_EPISODE_STEPS", 30)
    report = run_attacks(mc_policy, parse("gaussian", "sigma=0.01"), episodes=2, seed=0)
    console = Console(record=True, width=200)
    monkeypatch.setattr(attack_cmd, "out", console)
    attack_cmd.render(report)
    assert console.export_text().count("2 capped") == 2  # the clean row and the attacked row


def test_local_strategy_never_sweeps(mc_policy, monkeypatch):
    monkeypatch.setattr(certificate, "sweep", _no_sweep)  # every sweep goes through it
    specs = parse("pgd", "eps=0.02,steps=3") + parse("cell", "eps=0.02")
    local = run_attacks(mc_policy, specs, episodes=2, seed=0, options=CertifyOptions("local"))
    assert local.certificate_strategy == "local" and "sweep" not in local.timing
    monkeypatch.undo()
    glob = run_attacks(mc_policy, specs, episodes=2, seed=0, options=CertifyOptions("global"))
    assert glob.certificate_strategy == "global"
    # the same numbers either way: the table only speeds up lookups
    for a, b in zip(local.rows, glob.rows):
        assert np.array_equal(a.returns, b.returns)
        assert a.stats.action_change_rate == b.stats.action_change_rate


def test_a_given_table_is_reused_not_swept_again(mc_policy, monkeypatch):
    table = sweep(mc_policy)
    monkeypatch.setattr(certificate, "sweep", _no_sweep)  # every sweep goes through it
    report = run_attacks(mc_policy, parse("cell", "eps=0.02"), episodes=2, seed=0, table=table)
    assert report.certificate_strategy == "global" and "sweep" not in report.timing


def test_a_table_of_another_grid_is_refused(mc_policy, mc_mlp):
    with pytest.raises(ConfigError, match="swept from another grid"):
        run_attacks(mc_policy, parse("cell", "eps=0.02"), episodes=1, table=sweep(mc_mlp))


def test_an_unknown_strategy_is_refused(mc_policy):
    with pytest.raises(ConfigError, match="unknown strategy 'fast'"):
        run_attacks(
            mc_policy, parse("cell", "eps=0.02"), episodes=1, options=CertifyOptions("fast")
        )
