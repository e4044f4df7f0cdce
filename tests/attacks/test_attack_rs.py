"""Robust Sarsa critics: trained once, cached safely next to the model, reused by a second run."""

from __future__ import annotations

import json

import numpy as np
import torch

from sarob_audit import load, save
from sarob_audit.attacks import parse, rs_critic, run_attacks
from sarob_audit.attacks.episodes import env_factory
from sarob_audit.attacks.interface import AttackContext
from sarob_audit.certify import sweep
from sarob_audit.certify.norms import Norm
from sarob_audit.core.threat import ThreatModel

TINY = "train_steps=40,data_episodes=2"


def _saved(policy, folder):
    path = save(policy, folder / "victim.pt")
    return load(path)


def test_critic_is_cached_next_to_the_model_and_reused(mc_policy, tmp_path, monkeypatch):
    monkeypatch.delenv("SAROB_AUDIT_CACHE")
    victim = _saved(mc_policy, tmp_path)
    specs = parse("rs", f"eps=0.01,steps=3,{TINY}")
    first = run_attacks(victim, specs, episodes=2)
    files = list((tmp_path / "victim.rs-cache").glob("rs-*.pt"))
    assert len(files) == 1
    art = first.artifacts[specs[0].label]["rs_critic"]
    assert art["origin"] == "trained" and art["path"] == str(files[0])
    second = run_attacks(victim, specs, episodes=2)
    assert second.artifacts[specs[0].label]["rs_critic"]["origin"] == "cache"
    np.testing.assert_array_equal(first.results[0].returns, second.results[0].returns)
    payload = torch.load(files[0], weights_only=True)  # plain tensors and JSON, no objects
    meta = json.loads(payload["meta"])
    assert meta["settings"]["train_steps"] == 40 and meta["env_id"] == "MountainCar-v0"


def test_cache_key_follows_the_model_and_the_training_settings(mc_policy, mc_mlp):
    a = parse("rs", f"eps=0.01,{TINY}")[0].config
    b = parse("rs", f"eps=0.05,steps=20,{TINY}")[0].config  # attack settings only: same critic
    c = parse("rs", "eps=0.01,train_steps=41,data_episodes=2")[0].config
    assert rs_critic.cache_key(mc_policy, a) == rs_critic.cache_key(mc_policy, b)
    assert rs_critic.cache_key(mc_policy, a) != rs_critic.cache_key(mc_policy, c)
    assert rs_critic.cache_key(mc_policy, a) != rs_critic.cache_key(mc_mlp, a)


def test_bundled_models_cache_in_the_user_folder(mc_policy, tmp_path, monkeypatch):
    monkeypatch.delenv("SAROB_AUDIT_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    data = tmp_path / "site" / "data"
    victim = _saved(mc_policy, data)
    monkeypatch.setattr(rs_critic, "bundled_dir", lambda: data)
    config = parse("rs", f"eps=0.01,{TINY}")[0].config
    path = rs_critic.cache_path(victim, config)
    assert path.parent == tmp_path / "xdg" / "sarob-audit" / "victim.rs-cache"
    monkeypatch.setenv("SAROB_AUDIT_CACHE", str(tmp_path / "mine"))
    assert rs_critic.cache_path(victim, config).parent == tmp_path / "mine" / "victim.rs-cache"


def test_a_corrupt_or_foreign_cache_file_is_retrained(mc_policy, tmp_path):
    config = parse("rs", f"eps=0.01,{TINY}")[0].config
    path = rs_critic.cache_path(mc_policy, config)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a checkpoint")
    assert rs_critic.load_critic(path, mc_policy, config) is None
    ctx = AttackContext(
        mc_policy, ThreatModel(Norm.INF, (1.0,) * 2), sweep(mc_policy), env_factory(mc_policy)
    )
    rs_critic.obtain(mc_policy, config, ctx, "rs")
    assert ctx.artifacts["rs"]["rs_critic"]["origin"] == "trained"
    assert rs_critic.load_critic(path, mc_policy, config) is not None
    other = parse("rs", "eps=0.01,train_steps=41,data_episodes=2")[0].config
    assert rs_critic.load_critic(path, mc_policy, other) is None  # key recorded in the file


def test_critic_learns_the_victims_values(mc_policy):
    """On MountainCar (-1 per step) a trained critic ranks states nearer the goal higher."""
    config = parse("rs", "eps=0.01,train_steps=1500,data_episodes=8")[0].config
    ctx = AttackContext(
        mc_policy, ThreatModel(Norm.INF, (1.0,) * 2), sweep(mc_policy), env_factory(mc_policy)
    )
    q = rs_critic.obtain(mc_policy, config, ctx, "rs")
    near = torch.tensor([[0.45, 0.03]], dtype=torch.float64)
    far = torch.tensor([[-0.5, 0.0]], dtype=torch.float64)
    push = torch.tensor([[0.0, 0.0, 1.0]])
    assert q.value(near, push).item() > q.value(far, push).item()
