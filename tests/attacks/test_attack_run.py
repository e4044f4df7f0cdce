"""run_attacks: seeds, reproducibility, Gaussian sigma=0, the JSON document and the sanity warnings."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from sarob_audit.attacks import SCHEMA, SCHEMA_VERSION, attack_document, parse, run_attacks
from sarob_audit.attacks.episodes import EpisodeStats
from sarob_audit.attacks.report import RunResult
from sarob_audit.attacks.run import sanity_warnings
from sarob_audit.core.threat import ThreatModel, Weights
from sarob_audit.errors import ConfigError
from sarob_audit.serialize import dumps


def _specs():
    return (
        parse("gaussian", "sigma=0|0.02")
        + parse("pgd", "eps=0.01,steps=3")
        + parse("cell", "eps=0.01")
    )


def test_gaussian_sigma_zero_reproduces_the_clean_returns(mc_policy):
    report = run_attacks(mc_policy, parse("gaussian", "sigma=0"), episodes=3, seed=5)
    zero = report.results[0]
    np.testing.assert_array_equal(zero.returns, report.clean.returns)
    np.testing.assert_array_equal(zero.stats.lengths, report.clean.stats.lengths)
    assert zero.stats.action_change_rate == 0 and zero.stats.mean_norm == 0


def test_episode_seeds_are_seed_plus_i_for_every_row(mc_policy):
    import gymnasium

    report = run_attacks(mc_policy, parse("gaussian", "sigma=0"), episodes=3, seed=11)
    assert report.seeds == [11, 12, 13]
    env = gymnasium.make("MountainCar-v0")
    for i, sd in enumerate(report.seeds):  # replay episode i by hand from reset(seed + i)
        obs, _ = env.reset(seed=sd)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(int(mc_policy.act(obs)[0]))
            total += r
            done = term or trunc
        assert total == report.clean.returns[i]


def test_same_seed_same_numbers(mc_policy):
    a = attack_document(run_attacks(mc_policy, _specs(), episodes=2, seed=3))
    b = attack_document(run_attacks(mc_policy, _specs(), episodes=2, seed=3))
    a.pop("timing"), b.pop("timing")
    assert dumps(a) == dumps(b)
    c = attack_document(run_attacks(mc_policy, parse("gaussian", "sigma=0.02"), episodes=2, seed=4))
    assert list(c["results"][0]["returns"]) != list(a["results"][1]["returns"])


def test_attack_streams_do_not_depend_on_the_order_of_attacks(mc_policy):
    g = parse("gaussian", "sigma=0.02")
    p = parse("pgd", "eps=0.01,steps=3")
    one = run_attacks(mc_policy, g + p, episodes=2).result("gaussian sigma=0.02")
    two = run_attacks(mc_policy, p + g, episodes=2).result("gaussian sigma=0.02")
    np.testing.assert_array_equal(one.returns, two.returns)


DOC_SCHEMA = {
    "type": "object",
    "required": [
        "schema",
        "schema_version",
        "model",
        "threat_model",
        "seeds",
        "clean",
        "results",
        "consistency",
        "bpda",
        "warnings",
        "timing",
    ],
    "properties": {
        "schema": {"const": SCHEMA},
        "schema_version": {"const": SCHEMA_VERSION},
        "model": {"type": "object", "required": ["sha256", "grid", "action"]},
        "threat_model": {
            "type": "object",
            "required": ["norm", "weights", "weights_kind", "units"],
        },
        "results": {
            "type": "array",
            "items": {
                "type": "object",
                "required": [
                    "label",
                    "attack",
                    "settings",
                    "mean",
                    "std",
                    "min",
                    "returns",
                    "action_change_rate",
                    "mean_perturbation",
                    "bpda",
                    "consistency",
                ],
            },
        },
        "consistency": {"type": "object", "required": ["ok", "checked_steps", "violations"]},
        "bpda": {"type": "object", "required": ["used", "attacks", "method"]},
        "timing": {"type": "object"},
    },
}


def test_document_is_strict_json_with_the_schema_fields(mc_policy):
    report = run_attacks(
        mc_policy,
        _specs(),
        episodes=2,
        seed=0,
        threat=ThreatModel.for_policy(mc_policy, weights=Weights.parse("range")),
    )
    doc = json.loads(dumps(attack_document(report)))
    jsonschema.validate(doc, DOC_SCHEMA)
    assert doc["seeds"] == [0, 1]
    assert doc["threat_model"]["weights_kind"] == "range"
    assert doc["threat_model"]["weights"] == pytest.approx([1.8, 0.14])
    assert [r["label"] for r in doc["results"]] == [s.label for s in _specs()]
    assert doc["bpda"]["used"] and doc["bpda"]["attacks"] == ["pgd eps=0.01 steps=3"]
    assert doc["baselines"][0]["label"] == "random eps=0.01 (baseline)"
    assert len(doc["clean"]["returns"]) == 2
    assert doc["consistency"]["ok"] is True
    cell = doc["results"][3]
    assert cell["exact_fraction"] == 1.0


def _row(label, kind_text, returns, changed=0):
    spec = parse(*kind_text)[0] if kind_text else None
    returns = np.asarray(returns, dtype=float)
    n = len(returns)
    stats = EpisodeStats(returns, np.full(n, 100), np.full(n, changed), np.zeros(n), 0.0, 0, 0)
    return RunResult(label, spec, stats, None, False)


def test_warning_when_a_gradient_attack_is_weaker_than_random_noise():
    clean = _row("clean", None, [-100, -101, -99])
    pgd = _row("pgd", ("pgd", "eps=0.1"), [-100, -101, -100])
    rnd = _row("random", ("random", "eps=0.1"), [-150, -160, -155])
    warnings = sanity_warnings(clean, [pgd], [rnd])
    assert len(warnings) == 1 and "weaker than random noise" in warnings[0]
    stronger = _row("pgd", ("pgd", "eps=0.1"), [-190, -200, -195])
    assert sanity_warnings(clean, [stronger], [rnd]) == []


def test_warning_when_return_rises_with_eps_beyond_noise():
    clean = _row("clean", None, [-100, -100])
    small = _row("pgd eps=0.1", ("pgd", "eps=0.1"), [-180, -181, -179])
    large = _row("pgd eps=0.2", ("pgd", "eps=0.2"), [-120, -121, -119])
    noisy = _row("pgd eps=0.2", ("pgd", "eps=0.2"), [-100, -260, -180])
    assert any("return rose" in w for w in sanity_warnings(clean, [small, large], []))
    assert not any("return rose" in w for w in sanity_warnings(clean, [small, noisy], []))


def test_bad_run_options(mc_policy):
    with pytest.raises(ConfigError, match="episodes must be at least 1"):
        run_attacks(mc_policy, _specs(), episodes=0)
    with pytest.raises(ConfigError, match="unknown norm"):
        run_attacks(mc_policy, _specs(), episodes=1, threat=ThreatModel.for_policy(mc_policy, "3"))
    with pytest.raises(ConfigError, match="--mad works on continuous-action policies only"):
        run_attacks(mc_policy, parse("mad", "eps=0.1"), episodes=1)
    with pytest.raises(ConfigError, match=r"--critic needs a checkpoint with a critic network"):
        run_attacks(mc_policy, parse("critic", "eps=0.1"), episodes=1)
    with pytest.raises(ConfigError, match="--rs-mad works on continuous-action policies only"):
        run_attacks(mc_policy, parse("rs-mad", "eps=0.1"), episodes=1)


def test_cell_by_q_needs_a_discrete_policy(pendulum):
    with pytest.raises(ConfigError, match="by=q ranks discrete actions"):
        run_attacks(pendulum, parse("cell", "eps=0.1,by=q"), episodes=1)


def test_tiny_differences_of_deterministic_returns_are_noise():
    clean = _row("clean", None, [-618, -618])
    rs = _row("rs", ("rs", "eps=0.4"), [-617, -617])  # 0.2% higher than random, zero spread
    rnd = _row("random", ("random", "eps=0.4"), [-618.2, -618.2])
    assert sanity_warnings(clean, [rs], [rnd]) == []
