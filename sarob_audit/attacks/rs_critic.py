"""Robust Sarsa (RS) critics: learn ``Q_RS(s, a)`` of the fixed victim, and cache it safely.

Training (per the RS attack of the robust-RL literature):

1. Roll out the victim in its environment for ``data_episodes`` seeded episodes. With
   probability ``explore`` a step takes a random action instead of the victim's, so the critic
   also sees the value of actions the victim does not choose (for a deterministic victim the
   on-policy data alone would leave ``Q_RS(s, a != pi(s))`` unconstrained).
2. Fit ``Q_RS`` by TD towards the victim's own next action (Sarsa on the victim's policy),
   ``y = r + gamma (1 - terminated) Q_target(s', pi(s'))``, with a Polyak target network.
3. Add the smoothness regulariser ``reg * E[(Q(s, a + d*) - Q(s, a))^2]`` where ``d*`` is one
   sign-gradient step inside ``||d||_inf <= train_eps_t`` on the (scaled) action input and
   ``train_eps_t`` ramps linearly from 0 to ``train_eps`` over the first half of training.

Defaults follow the published ones: ``train_eps = 0.02``, ``reg = 0.1``, ``2e4`` steps.

The network takes the state scaled to ``[-1, 1]`` over the grid (a plain policy: over its
observation box, where bounded) and the action scaled to ``[-1, 1]`` (continuous) or one-hot
(discrete), and outputs one value.

Caching: a trained critic is written as a tensors-plus-JSON file (no pickled objects; read back
with ``torch.load(weights_only=True)``) named by a key over the victim's SHA-256, its
environment and every training setting. It lives next to the model file, in
``<model stem>.rs-cache/``; for a bundled model (inside the installed package), a model whose
folder is not writable, or an in-memory policy it lives in the user cache
(``$SAROB_AUDIT_CACHE``, else ``$XDG_CACHE_HOME/sarob-audit``, else ``~/.cache/sarob-audit``).
``$SAROB_AUDIT_CACHE``, when set, is used for every model.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from sarob_audit.attacks.configs import RSTraining
from sarob_audit.attacks.gradient import few_threads_for
from sarob_audit.attacks.interface import AttackContext
from sarob_audit.attacks.qfunction import Layout, QFunction, StateInput
from sarob_audit.core.checkpoint import policy_sha256, torch_save_atomic
from sarob_audit.core.policy import AbstractPolicy, build_network, mlp_arch
from sarob_audit.envs.rollout import to_env_action
from sarob_audit.errors import ConfigError
from sarob_audit.models import bundled_dir

FORMAT = "sarob-audit/rs-critic"
SCHEMA_VERSION = 1
BATCH = 256
POLYAK = 0.005
#: Episodes of critic data are reset with ``DATA_SEED_BASE + train_seed * 10_000 + i``, away from
#: the evaluation seeds.
DATA_SEED_BASE = 1_000_000


@dataclass(frozen=True)
class Transitions:
    """Critic training data from the victim's rollouts."""

    states: np.ndarray
    """``(N, n)``"""
    actions: np.ndarray
    """``(N, k)`` action inputs (scaled or one-hot) actually taken."""
    rewards: np.ndarray
    """``(N,)``"""
    next_states: np.ndarray
    """``(N, n)``"""
    next_actions: np.ndarray
    """``(N, k)`` the victim's action input at the next state."""
    terminated: np.ndarray
    """``(N,)`` 1.0 where the episode ended by termination (no bootstrap)."""


# ------------------------------------------------------------------ action encoding
def encode(policy: AbstractPolicy, actions: np.ndarray) -> np.ndarray:
    """Actions -> the critic's action input: one-hot (discrete) or scaled to ``[-1, 1]``."""
    spec = policy.action
    if spec.is_discrete:
        return np.eye(spec.size, dtype=np.float32)[np.asarray(actions, dtype=np.int64)]
    low, high = np.asarray(spec.low), np.asarray(spec.high)
    return ((np.asarray(actions) - (low + high) / 2) / ((high - low) / 2)).astype(np.float32)


def _random_actions(policy: AbstractPolicy, rng: np.random.Generator, count: int) -> np.ndarray:
    spec = policy.action
    if spec.is_discrete:
        return rng.integers(0, spec.size, size=count)
    return rng.uniform(spec.low, spec.high, size=(count, spec.size)).astype(np.float32)


def collect(policy: AbstractPolicy, make_env, config: RSTraining, actions) -> Transitions:
    """Lockstep rollouts of the victim with ``explore`` random actions (see module docs)."""
    rng = np.random.default_rng([config.train_seed, 7])
    e = config.data_episodes
    envs = [make_env() for _ in range(e)]
    seeds = [DATA_SEED_BASE + config.train_seed * 10_000 + i for i in range(e)]
    obs = np.stack(
        [np.asarray(env.reset(seed=sd)[0], dtype=np.float64) for env, sd in zip(envs, seeds)]
    )
    active = np.ones(e, dtype=bool)
    rows: list[tuple] = []
    try:
        while active.any():
            live = np.flatnonzero(active)
            own = actions(obs[live])
            taken = own.copy()
            explore = rng.uniform(size=len(live)) < config.explore
            if explore.any():
                taken[explore] = _random_actions(policy, rng, int(explore.sum()))
            for j, i in enumerate(live):
                nxt, r, term, trunc, _ = envs[i].step(to_env_action(policy, taken[j]))
                rows.append(
                    (
                        obs[i].copy(),
                        taken[j],
                        float(r),
                        np.asarray(nxt, dtype=np.float64),
                        bool(term),
                    )
                )
                obs[i] = np.asarray(nxt, dtype=np.float64)
                if term or trunc:
                    active[i] = False
    finally:
        for env in envs:
            env.close()
    s = np.stack([r[0] for r in rows])
    s2 = np.stack([r[3] for r in rows])
    return Transitions(
        states=s,
        actions=encode(policy, np.stack([r[1] for r in rows])),
        rewards=np.array([r[2] for r in rows], dtype=np.float32),
        next_states=s2,
        next_actions=encode(policy, actions(s2)),
        terminated=np.array([r[4] for r in rows], dtype=np.float32),
    )


# ------------------------------------------------------------------ training
def critic_arch(policy: AbstractPolicy, hidden: int) -> dict:
    return mlp_arch([policy.observation.n + policy.action.size, hidden, hidden, 1], "relu")


def _scaled_states(policy: AbstractPolicy, states: np.ndarray) -> torch.Tensor:
    """States mapped to ``[-1, 1]`` over the grid (or a plain policy's observation box);
    a dimension without finite bounds passes unscaled."""
    low, high = policy.observation.low_array, policy.observation.high_array
    bounded = np.isfinite(low) & np.isfinite(high) & (high > low)
    centre = np.where(bounded, (low + high) / 2, 0.0)
    half = np.where(bounded, (high - low) / 2, 1.0)
    return torch.as_tensor((states - centre) / half, dtype=torch.float32)


def train(policy: AbstractPolicy, data: Transitions, config: RSTraining, progress) -> nn.Module:
    """Fit ``Q_RS`` to ``data`` by TD with the smoothness regulariser; returns the network."""
    gen = torch.Generator().manual_seed(config.train_seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.train_seed)
        net = build_network(critic_arch(policy, config.hidden))
    target = copy.deepcopy(net)
    for p in target.parameters():
        p.requires_grad_(False)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    s, s2 = _scaled_states(policy, data.states), _scaled_states(policy, data.next_states)
    a, a2 = torch.as_tensor(data.actions), torch.as_tensor(data.next_actions)
    r, done = torch.as_tensor(data.rewards), torch.as_tensor(data.terminated)
    n = len(r)
    ramp = max(1, config.train_steps // 2)
    with progress.task("training RS critic", total=config.train_steps) as bar:
        for t in range(config.train_steps):
            idx = torch.randint(0, n, (min(BATCH, n),), generator=gen)
            sb, ab = s[idx], a[idx]
            with torch.no_grad():
                y = r[idx] + config.gamma * (1 - done[idx]) * target(
                    torch.cat([s2[idx], a2[idx]], 1)
                ).squeeze(1)
            q = net(torch.cat([sb, ab], 1)).squeeze(1)  # (b,)
            loss = ((q - y) ** 2).mean()
            eps_t = config.train_eps * min(1.0, t / ramp)
            if config.reg > 0 and eps_t > 0:
                loss = loss + config.reg * _smoothness(net, sb, ab, q, eps_t, gen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            with torch.no_grad():
                for pt, p in zip(target.parameters(), net.parameters()):
                    pt.lerp_(p, POLYAK)
            if t % 500 == 499 or t == config.train_steps - 1:
                bar.advance(500 if t % 500 == 499 else (t % 500) + 1)
    return net.eval()


def _smoothness(net, s, a, q, eps: float, gen) -> torch.Tensor:
    """``E[(Q(s, a + d*) - Q(s, a))^2]`` with ``d*`` one sign step from a random start."""
    d = (torch.rand(a.shape, generator=gen) * 2 - 1) * eps
    d.requires_grad_(True)
    gap = (net(torch.cat([s, a + d], 1)).squeeze(1) - q.detach()) ** 2
    (g,) = torch.autograd.grad(gap.sum(), d)
    d = (d.detach() + eps * g.sign()).clamp(-eps, eps)
    return ((net(torch.cat([s, a + d], 1)).squeeze(1) - q) ** 2).mean()


# ------------------------------------------------------------------ cache
def cache_key(policy: AbstractPolicy, config: RSTraining) -> str:
    sha = policy.source.sha256 if policy.source else policy_sha256(policy)
    blob = json.dumps(
        {
            "model": sha,
            "env": policy.env_id,
            "settings": asdict(config.training()),
            "v": SCHEMA_VERSION,
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def user_cache_dir() -> Path:
    if os.environ.get("SAROB_AUDIT_CACHE"):
        return Path(os.environ["SAROB_AUDIT_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sarob-audit"


def _is_bundled(path: Path) -> bool:
    try:
        path.resolve().relative_to(bundled_dir().resolve())
        return True
    except ValueError:
        return "site-packages" in path.resolve().parts


def cache_path(policy: AbstractPolicy, config: RSTraining) -> Path:
    """Where the critic of ``policy`` trained with ``config`` is (or will be) cached."""
    name = f"rs-{cache_key(policy, config)}.pt"
    source = policy.source.path if policy.source else None
    if os.environ.get("SAROB_AUDIT_CACHE") or source is None or _is_bundled(Path(source)):
        stem = Path(source).stem if source else "policy"
        return user_cache_dir() / f"{stem}.rs-cache" / name
    source = Path(source)
    if not os.access(source.parent, os.W_OK):
        return user_cache_dir() / f"{source.stem}.rs-cache" / name
    return source.parent / f"{source.stem}.rs-cache" / name


def save_critic(
    path: Path, policy: AbstractPolicy, net: nn.Module, config: RSTraining, info: dict
) -> None:
    meta = {
        "key": cache_key(policy, config),
        "arch": critic_arch(policy, config.hidden),
        "settings": asdict(config.training()),
        "env_id": policy.env_id,
        **info,
    }
    payload = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "meta": json.dumps(meta, sort_keys=True),
        "tensors": {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()},
    }
    torch_save_atomic(payload, path)


def load_critic(path: Path, policy: AbstractPolicy, config: RSTraining) -> nn.Module | None:
    """The cached network, or ``None`` when the file is missing, foreign, stale or unreadable."""
    if not path.is_file():
        return None
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        meta = json.loads(payload["meta"])
        if payload.get("format") != FORMAT or payload.get("schema_version") != SCHEMA_VERSION:
            return None
        if meta.get("key") != cache_key(policy, config):
            return None
        net = build_network(meta["arch"])
        net.load_state_dict(payload["tensors"], strict=True)
    except Exception:  # an unreadable cache entry is retrained, never trusted
        return None
    return net.eval()


def obtain(policy: AbstractPolicy, config: RSTraining, ctx: AttackContext, label: str) -> QFunction:
    """The RS critic for ``config``: from the cache when there, else trained and cached."""
    if ctx.make_env is None:
        raise ConfigError("the RS critic learns from rollouts: this run has no environment")
    t0 = time.perf_counter()
    path = cache_path(policy, config)
    key = f"rs-critic:{cache_key(policy, config)}"
    net, origin = ctx.memo.get(key), "shared"
    if net is None:
        net, origin = load_critic(path, policy, config), "cache"
    if net is None:
        origin = "trained"
        with few_threads_for(policy):
            data = collect(policy, ctx.make_env, config, ctx.actions)
            net = train(policy, data, config, ctx.progress)
        try:
            save_critic(path, policy, net, config, {"transitions": len(data.rewards)})
        except OSError as exc:
            ctx.notes.append(f"could not cache the RS critic at {path}: {exc}")
    ctx.memo[key] = net
    ctx.artifacts[label] = {
        "rs_critic": {"path": str(path), "origin": origin, "key": cache_key(policy, config)}
    }
    ctx.timing[f"{label}: rs critic"] = time.perf_counter() - t0
    if origin != "shared":
        done = "reused from" if origin == "cache" else "trained and cached at"
        ctx.notes.append(f"RS critic {done} {path}")
    return QFunction(net, policy, StateInput.SCALED, Layout.STATE_ACTION, scaled_actions=True)
