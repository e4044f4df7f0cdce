"""DQN on image observations: the Nature CNN (or a small CNN) behind the image layer.

The loop is :mod:`sarob_audit.train.dqn`'s (epsilon-greedy acting, replay, a target network,
the TD loss with Huber, gradient clipping), with what images need:

* **A replay buffer that stores every frame once** (:class:`FrameReplay`). An observation is a
  stack of ``C`` frames and the next observation shares ``C - 1`` of them; the buffer keeps a ring
  of single ``uint8`` frames and, per transition, the ring positions of the frames of ``obs`` and
  of ``next_obs``. A step pushes one new frame (all ``C`` after a reset, whatever the stacking
  wrapper padded with: the pointers reproduce each observation exactly, which
  :meth:`FrameReplay.add` checks). 100k transitions of 4x84x84 frames take about 0.9 GB
  (``benchmarks/bench_replay_memory.py`` measures it) instead of 5.6 GB for ``obs`` and
  ``next_obs`` stored whole.
* **The certificate-guided term for images.** For each batch frame, the pixels closest to a cell
  edge (within ``robust_pixels``, pixel units) are moved into their nearest neighbouring cell:
  once all of them (the corner of the reachable box the nearest edges span) and once a random
  half. Those cells get the hinge :func:`~sarob_audit.train.robust.robust_loss` towards the
  frame's greedy action, mixed as ``k * TD + (1 - k) * hinge`` (paper Eq. 5). With ``k = 1`` no
  pair is built.
* Atari rewards are clipped to ``[-1, 1]`` for the TD target (training only) and the game ends
  on life loss for training only (:func:`~sarob_audit.envs.atari.make_atari`).
* Every ``eval_every`` steps once learning has started, ``eval_episodes`` greedy whole games score
  the weights and the run keeps the best ones (:class:`~sarob_audit.train.common.BestWeights`): a
  DQN's greedy return can peak and fall back within a short budget. Checks before the first
  update would score the untrained network, which on Freeway (mostly UP) beats what 100,000
  steps learn.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from sarob_audit.core.image import ImageGrid
from sarob_audit.core.policy import AbstractPolicy, nature_cnn_arch, tiny_cnn_arch
from sarob_audit.envs.atari import is_atari, is_image_env, make_image_env
from sarob_audit.errors import ConfigError
from sarob_audit.progress import Progress, note
from sarob_audit.train.common import (
    BestWeights,
    TrainLog,
    TrainResult,
    linear_schedule,
    run_training,
)
from sarob_audit.train.dqn import DQNConfig, TDLoss
from sarob_audit.train.robust import combine, robust_loss

ARCHS = {"nature": nature_cnn_arch, "tiny": tiny_cnn_arch}
__all__ = ["FrameReplay", "ImageDQNConfig", "edge_pairs", "is_image_env", "train"]


@dataclass(frozen=True)
class ImageDQNConfig(DQNConfig):
    """DQN settings for image observations (defaults: the Nature DQN's, scaled to a budget)."""

    env_id: str = "sarob_audit/Pixels-v0"
    steps: int = 50_000
    arch: str = "auto"
    """``nature`` (32x8x8 s4, 64x4x4 s2, 64x3x3 s1, dense 512), ``tiny``, or ``auto``: the
    Nature CNN on frames of at least 36x36 (the smallest it fits), else the tiny one."""
    granularity: float = 8.0
    """Cell width in pixel levels (8: the paper's 8/256)."""
    buffer_size: int = 100_000
    batch_size: int = 32
    learning_rate: float = 1e-4
    learning_starts: int = 10_000
    train_frequency: int = 4
    target_update: int = 1_000
    epsilon_end: float = 0.01
    exploration_fraction: float = 0.1
    max_grad_norm: float | None = 10.0
    td_loss: TDLoss = TDLoss.HUBER
    n_step: int = 1
    """TD targets over this many rewards before bootstrapping (1: the Nature DQN; Rainbow uses
    3, and Atari-100k agents 10 or 20): one update carries a reward back up to this many steps
    instead of one."""
    clip_rewards: bool = True
    """Clip rewards to [-1, 1] for the TD target (Atari only)."""
    robust_pixels: float = 3.0
    """Certificate-guided term: pixels within this many levels of a cell edge are moved."""
    log_every: int = 5_000
    eval_every: int = 10_000
    """Every this many steps, play ``eval_episodes`` greedy games (from ``eval_seed``) and keep
    the weights that score best (0: keep the last weights)."""
    eval_episodes: int = 2

    def validate(self) -> ImageDQNConfig:
        if self.arch not in (*ARCHS, "auto"):
            raise ConfigError(f"unknown CNN {self.arch!r} (known: {', '.join(ARCHS)})")
        if self.n_step < 1:
            raise ConfigError(f"n_step must be at least 1, got {self.n_step}")
        if not self.robust_pixels > 0:
            raise ConfigError(f"robust_pixels must be positive, got {self.robust_pixels}")
        super().validate()
        return self


class FrameReplay:
    """A replay buffer of stacked-frame transitions that stores each frame once (see above)."""

    def __init__(self, capacity: int, frame_shape: tuple[int, int, int]) -> None:
        c, h, w = frame_shape
        self.capacity, self.stack = int(capacity), c
        # Each transition pushes one frame except after a reset (c); the slack keeps every
        # stored transition's frames alive for episodes of at least c steps, and sample()
        # skips any transition whose frames were overwritten.
        self.n_frames = self.capacity + self.capacity // 4 + 2 * c
        self.frames = np.zeros((self.n_frames, h, w), dtype=np.uint8)
        self.obs_ptr = np.zeros((self.capacity, c), dtype=np.int64)  # global frame numbers
        self.next_ptr = np.zeros((self.capacity, c), dtype=np.int64)
        self.actions = np.zeros(self.capacity, dtype=np.int64)
        self.rewards = np.zeros(self.capacity, dtype=np.float32)
        self.dones = np.zeros(self.capacity, dtype=np.float32)
        self.ends = np.zeros(self.capacity, dtype=bool)  # the episode ended (done or truncated)
        self.pushed = 0  # frames pushed so far (global numbering)
        self.size = 0
        self.pos = 0
        self._cur: np.ndarray | None = None  # global frame numbers of the current observation
        self._cur_obs: np.ndarray | None = None

    @property
    def nbytes(self) -> int:
        arrays = (
            self.frames,
            self.obs_ptr,
            self.next_ptr,
            self.actions,
            self.rewards,
            self.dones,
            self.ends,
        )
        return sum(a.nbytes for a in arrays)

    def _push(self, frame: np.ndarray) -> int:
        self.frames[self.pushed % self.n_frames] = frame
        self.pushed += 1
        return self.pushed - 1

    def _pointers(self, obs: np.ndarray) -> np.ndarray:
        """Frame numbers of ``obs``: reuse the current observation's last ``C - 1`` frames when
        they match, else push every frame."""
        if self._cur_obs is not None and np.array_equal(obs[:-1], self._cur_obs[1:]):
            return np.append(self._cur[1:], self._push(obs[-1]))
        return np.array([self._push(f) for f in obs], dtype=np.int64)

    def start(self, obs: np.ndarray) -> None:
        """Begin an episode at ``obs`` (C, H, W) uint8."""
        obs = np.asarray(obs, dtype=np.uint8)
        self._cur, self._cur_obs = np.array([self._push(f) for f in obs]), obs

    def add(
        self, action: int, reward: float, next_obs: np.ndarray, done: bool, end: bool = False
    ) -> None:
        """Store ``(current obs, action, reward, next_obs, done)``; ``next_obs`` becomes current.
        ``end`` marks the last step of an episode that was truncated rather than done, so that
        multi-step returns do not run on into the next episode."""
        next_obs = np.asarray(next_obs, dtype=np.uint8)
        nxt = self._pointers(next_obs)
        i = self.pos
        self.obs_ptr[i], self.next_ptr[i] = self._cur, nxt
        self.actions[i], self.rewards[i], self.dones[i] = action, reward, float(done)
        self.ends[i] = bool(done or end)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self._cur, self._cur_obs = nxt, next_obs

    def _gather(self, ptr: np.ndarray) -> np.ndarray:
        return self.frames[ptr % self.n_frames]  # (B, C, H, W)

    def sample(self, batch: int, rng: np.random.Generator, n_step: int = 1, gamma: float = 1.0):
        """``(obs, actions, returns, next_obs, dones, discounts)`` of ``batch`` live transitions.

        With ``n_step = n`` each transition's return is the discounted sum of up to ``n``
        rewards from it onwards, stopping at the episode's end or at the newest transition;
        ``next_obs`` and ``dones`` are those of the last step summed, and ``discounts`` is
        ``gamma ** m`` for the ``m`` steps summed. The TD target is
        ``returns + discounts * (1 - dones) * max Q(next_obs)``; ``n_step = 1`` is one-step DQN.
        """
        oldest = self.pushed - self.n_frames
        idx = rng.integers(0, self.size, size=batch)
        stale = self.obs_ptr[idx].min(axis=1) < oldest
        while stale.any():  # transitions whose frames were overwritten (very short episodes)
            idx[stale] = rng.integers(0, self.size, size=int(stale.sum()))
            stale = self.obs_ptr[idx].min(axis=1) < oldest
        available = (self.pos - 1 - idx) % self.capacity + 1  # idx up to the newest, inclusive
        returns = np.zeros(batch, dtype=np.float64)
        discounts = np.ones(batch, dtype=np.float64)
        last, alive = idx.copy(), np.ones(batch, dtype=bool)
        for k in range(n_step):
            j = (idx + k) % self.capacity
            returns += np.where(alive, discounts * self.rewards[j], 0.0)
            discounts = np.where(alive, discounts * gamma, discounts)
            last = np.where(alive, j, last)
            alive &= ~self.ends[j] & (k + 1 < available)
        return (
            self._gather(self.obs_ptr[idx]),
            self.actions[idx],
            returns.astype(np.float32),
            self._gather(self.next_ptr[last]),
            self.dones[last],
            discounts.astype(np.float32),
        )


def edge_pairs(grid: ImageGrid, frames: np.ndarray, radius: float, rng) -> np.ndarray:
    """``(2B, C, H, W)`` cell indices: per frame, its pixels within ``radius`` of a cell edge
    moved into the nearest neighbouring cell, all of them and a random half of them.
    ``uint8`` frames are indexed by table (:meth:`ImageGrid.byte_index`)."""
    idx = grid.byte_index(frames) if frames.dtype == np.uint8 else grid.cell_index(frames)
    frames = frames.astype(np.float64)
    lo, hi = grid.cell_box(idx)
    top = np.asarray(grid.channel_cells).reshape(1, -1, 1, 1) - 1
    d_down = np.where(idx > 0, frames - lo, np.inf)
    d_up = np.where(idx < top, hi - frames, np.inf)
    step = np.where(d_up < d_down, 1, -1)
    near = np.minimum(d_up, d_down) < radius
    all_moved = idx + np.where(near, step, 0)
    half = idx + np.where(near & (rng.random(idx.shape) < 0.5), step, 0)
    return np.concatenate([all_moved, half])


def make_policy(config: ImageDQNConfig, seed: int) -> AbstractPolicy:
    env = make_image_env(config.env_id, training=True)
    try:
        shape, n_actions = tuple(env.observation_space.shape), int(env.action_space.n)
    finally:
        env.close()
    if len(shape) != 3:
        raise ConfigError(f"{config.env_id!r} observations are {shape}, not (C, H, W) frames")
    grid = ImageGrid(shape, 0, 256, config.granularity)
    name = config.arch
    if name == "auto":
        name = "nature" if min(shape[1:]) >= 36 else "tiny"
    arch = ARCHS[name](shape, n_actions)
    return AbstractPolicy.cnn(grid, n_actions, arch=arch, env_id=config.env_id, seed=seed)


def train(config: ImageDQNConfig, *, seed: int, progress: Progress | None = None) -> TrainResult:
    """Train a CNN DQN on an image environment; the same ``(config, seed)`` gives the same run."""
    return run_training("dqn", _train, config, seed, progress)


def _train(config: ImageDQNConfig, seed: int, bar) -> TrainResult:
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    policy = make_policy(config, seed)
    grid: ImageGrid = policy.grid
    q_net, layer = policy.net, policy.layer
    target = policy.clone().net.eval()
    optimizer = torch.optim.Adam(q_net.parameters(), lr=config.learning_rate, eps=1.5e-4)
    buffer = FrameReplay(config.buffer_size, grid.obs_shape)
    rng = np.random.default_rng(seed)
    env = make_image_env(config.env_id, training=True)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    buffer.start(obs)
    clip = config.clip_rewards and is_atari(config.env_id)
    n_actions = policy.action.size
    selection = BestWeights(policy, config, q=q_net)
    returns, history, episode_return = [], [], 0.0
    last = (float("nan"), 0.0, 0)  # nominal loss, surrogate, pairs of the last update

    def features(x: np.ndarray) -> torch.Tensor:
        x = np.asarray(x)
        if x.dtype == np.uint8:  # Atari frames: the layer's output by table lookup
            return torch.from_numpy(grid.byte_features(x))
        return layer(torch.as_tensor(x, dtype=torch.float64))

    for step in range(config.steps):
        epsilon = linear_schedule(
            config.epsilon_start,
            config.epsilon_end,
            int(config.exploration_fraction * config.steps),
            step,
        )
        if rng.random() < epsilon:
            action = int(rng.integers(n_actions))
        else:
            with torch.no_grad():
                action = int(q_net(features(np.asarray(obs)[None])).argmax(dim=1)[0])
        next_obs, reward, terminated, truncated, _ = env.step(action)
        episode_return += float(reward)
        r = float(np.clip(reward, -1, 1)) if clip else float(reward)
        buffer.add(action, r, next_obs, terminated, end=truncated)
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            next_obs, _ = env.reset()
            buffer.start(next_obs)
        obs = next_obs

        if step >= config.learning_starts and step % config.train_frequency == 0:
            last = _learn(
                config,
                policy,
                target,
                optimizer,
                buffer.sample(config.batch_size, rng, config.n_step, config.gamma),
                features,
                rng,
            )
        if step % config.target_update == 0:
            target.load_state_dict(q_net.state_dict())
        if (step + 1) % config.log_every == 0 or step + 1 == config.steps:
            recent = float(np.mean(returns[-10:])) if returns else float("nan")
            history.append(_log_row(step + 1, len(returns), recent, last, epsilon))
            note(bar, history[-1].news())
        validate = config.eval_every and (step + 1) % config.eval_every == 0
        if validate and step >= config.learning_starts:  # never the untrained network
            selection.check(step + 1)  # greedy games; keeps the best weights so far
        bar.advance(1)
    env.close()
    selected = selection.finish()
    policy.info["protocol"] = "atari" if is_atari(config.env_id) else "image"
    return TrainResult(
        policy=policy.eval(),
        algo="dqn",
        seed=seed,
        steps=config.steps,
        history=tuple(history),
        seconds=time.perf_counter() - t0,
        selected_step=selected,
        validation=tuple(selection.scores),
    )


def _learn(config: ImageDQNConfig, policy, target, optimizer, batch, features, rng):
    """One TD update on a sampled ``batch``, with the robust term's edge pairs when it is on;
    returns the nominal loss, the surrogate (0 without pairs) and how many pairs there were."""
    o, a, rew, o2, d, disc = batch
    q_net, grid, rc = policy.net, policy.grid, config.robust
    with torch.no_grad():
        next_q = target(features(o2)).max(dim=1).values
        y = torch.as_tensor(rew) + torch.as_tensor(disc) * (1 - torch.as_tensor(d)) * next_q
    x = features(o)
    pairs = None
    if rc.enabled:
        cells = edge_pairs(grid, o, config.robust_pixels, rng)
        pairs = torch.from_numpy(grid.features(cells))
        x = torch.cat([x, pairs])
    out = q_net(x)
    b = config.batch_size
    q = out[:b].gather(1, torch.as_tensor(a).view(-1, 1)).squeeze(1)
    nominal = F.smooth_l1_loss(q, y) if config.td_loss.value == "huber" else F.mse_loss(q, y)
    surrogate = None
    if pairs is not None:
        greedy = out[:b].detach().argmax(dim=1).repeat(2)
        surrogate = robust_loss(out[b:], greedy, policy.action, margin=rc.margin, n_states=b)
    loss = combine(nominal, surrogate, rc.k)
    optimizer.zero_grad()
    loss.backward()
    if config.max_grad_norm is not None:
        torch.nn.utils.clip_grad_norm_(q_net.parameters(), config.max_grad_norm)
    optimizer.step()
    kept = float(surrogate.detach()) if surrogate is not None else 0.0
    return float(nominal.detach()), kept, 0 if pairs is None else len(pairs)


def _log_row(step: int, episodes: int, recent: float, last: tuple, epsilon: float) -> TrainLog:
    """The progress row of ``step``: DQN logs no Eq. 6, certificate or action-range columns."""
    nominal, surrogate, pairs = last
    nan = float("nan")
    return TrainLog(
        step, episodes, recent, nominal, surrogate, nan, nan, nan, float(pairs), epsilon
    )


def greedy_games(policy, env_id: str, episodes: int, seed: int) -> tuple[list[float], list]:
    """Returns of seeded greedy whole games (game ``i`` reset with ``seed + i``; no life-loss
    terminal, rewards unclipped) and every frame the policy acted on."""
    env = make_image_env(env_id)
    returns, frames = [], []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            total, done = 0.0, False
            while not done:
                frames.append(np.asarray(obs))
                obs, r, term, trunc, _ = env.step(int(policy.act(np.asarray(obs)[None])[0]))
                total, done = total + float(r), term or trunc
            returns.append(total)
    finally:
        env.close()
    return returns, frames


def evaluate_images(policy: AbstractPolicy, env_id: str, *, episodes: int, seed: int) -> dict:
    """Mean return over seeded greedy episodes (whole games: no life-loss terminal, rewards
    unclipped) and certified lower bounds (pixel units) of up to 16 visited frames, evenly
    spaced over all games' frames; each game's return and each frame's bound are kept too."""
    from sarob_audit.certify.image import certify_frames

    returns, frames = greedy_games(policy, env_id, episodes, seed)
    pick = np.unique(np.linspace(0, len(frames) - 1, min(16, len(frames))).astype(int))
    certs = certify_frames(policy, np.stack(frames)[pick].astype(np.float64), attack=False)
    return {
        "episodes": episodes,
        "seed": seed,
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "states": int(len(pick)),
        "norm": "inf",
        "weights": "pixel units",
        "median_certificate": float(np.median(certs.lower)),
        "mean_certificate": float(np.mean(certs.lower)),
        "returns": [float(r) for r in returns],
        "frame_lower": [float(v) for v in certs.lower],
    }
