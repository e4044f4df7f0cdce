"""PPO on an abstraction-layer actor, nominal or certificate-guided (discrete or continuous).

One visible loop in the style of cleanrl: collect a rollout of ``num_steps`` environment steps,
estimate advantages with GAE, then run ``update_epochs`` passes of shuffled minibatches over
the clipped surrogate objective

    r_t(theta) = pi(a_t | s_t) / pi_old(a_t | s_t)
    L_actor    = -mean_t min(r_t A_t, clip(r_t, 1 - clip_coef, 1 + clip_coef) A_t)
                 - ent_coef * mean_t entropy(pi(. | s_t))      (the nominal loss of Eq. 5)
    L_value    = mean_t (V(s_t) - R_t)^2,        R_t = A_t + V_old(s_t)

    delta_t = r_t + gamma * (1 - end_t) * V(s_{t+1}) - V(s_t)
    A_t     = delta_t + gamma * lambda * (1 - end_t) * A_{t+1}              (GAE)

The certificate-guided term of :mod:`sarob_audit.train.robust` joins the actor loss as
``k * L_actor + (1 - k) * L_surrogate``; the value network is trained nominally either way.

The policy distribution sits on the actor's outputs ``z`` (the network after the layer):

* discrete actions: ``Categorical(logits=z)``; the saved policy acts by ``argmax z``, and the
  surrogate is the margin hinge on the logits of nearby differing cells;
* continuous actions: a Gaussian ``u ~ N(z, exp(log_std))`` with a state-independent learned
  ``log_std``, and the environment receives the squashed ``low + (tanh(u) + 1) / 2 (high -
  low)`` (the action spec's own map). Ratios are taken in ``u``, where the squash's Jacobian
  cancels. The saved policy acts by the mean, ``squash(z)``, and the surrogate is the squared
  distance of nearby cells' mean actions to the state's own (``action_tau`` as in DDPG).

A time-limit truncation is not a failure: its reward gets ``gamma * V(final observation)``
added before the episode's advantages are cut, so only a real termination stops bootstrapping.

The checkpoint holds the actor alone. PPO's critic is a state value ``V(s)``, not the
``Q(s, a)`` that critic-based attacks need, so it is not stored as ``extras["critic"]``; attack
a PPO policy with a Robust Sarsa critic (``--rs``) instead.

>>> from sarob_audit.train.ppo import PPOConfig, train
>>> result = train(PPOConfig(env_id="CartPole-v1", steps=256, num_steps=128, log_every=128), seed=0)
>>> result.policy.action.is_discrete, [row.step for row in result.history]
(True, [128, 256])
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import gymnasium
import numpy as np
import torch
import torch.nn.functional as F
from torch.distributions import Categorical, Normal

from sarob_audit.core.policy import AbstractPolicy, ActionSpec, mlp_arch
from sarob_audit.envs.defaults import action_labels, make_env
from sarob_audit.errors import ConfigError
from sarob_audit.progress import Progress, note
from sarob_audit.train.common import (
    BestWeights,
    StateStats,
    TrainLog,
    TrainResult,
    fold_normalizer,
    log_row,
    normalized_mlp,
    observe,
    run_training,
)
from sarob_audit.train.config import TrainConfig
from sarob_audit.train.robust import CertificateGuide, combine, robust_loss


@dataclass(frozen=True)
class PPOConfig(TrainConfig):
    """Everything a PPO run needs besides its seed."""

    env_id: str = "CartPole-v1"
    activation: str = "tanh"
    learning_rate: float = 2.5e-4
    log_every: int = 2_048
    anneal_lr: bool = True
    """Decay the step size linearly to 0 over the run."""
    num_steps: int = 512
    """Environment steps per rollout."""
    gae_lambda: float = 0.95
    """GAE's lambda (1: Monte Carlo returns, 0: one-step TD)."""
    num_minibatches: int = 4
    """Minibatches per pass over a rollout."""
    update_epochs: int = 4
    """Passes over each rollout."""
    clip_coef: float = 0.2
    """Ratios are clipped to ``[1 - clip_coef, 1 + clip_coef]``."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus in the actor loss."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    max_grad_norm: float = 0.5
    """Clip each network's gradient norm to this value."""
    normalize_advantages: bool = True
    """Standardise advantages within each minibatch."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this before learning (logged returns are unscaled)."""
    init_log_std: float = 0.0
    """Continuous: initial log standard deviation of the Gaussian on the actor's outputs."""
    action_tau: float = 0.0
    """Continuous: certificates treat actions within this l_inf distance as the same (stored in
    the checkpoint's action spec); the robust term pushes only cells beyond it."""

    def validate(self) -> PPOConfig:
        """Return ``self``, or raise :class:`ConfigError` naming the first bad value."""
        self._check(
            ("num_steps", "num_minibatches", "update_epochs", "max_grad_norm", "reward_scale"),
            ("ent_coef", "vf_coef", "clip_coef", "action_tau"),
        )
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ConfigError(f"gae_lambda must lie in [0, 1], got {self.gae_lambda}")
        if self.num_minibatches > self.num_steps:
            raise ConfigError(
                f"num_minibatches ({self.num_minibatches}) exceeds num_steps ({self.num_steps}): "
                "use fewer minibatches or longer rollouts"
            )
        if not math.isfinite(self.init_log_std):
            raise ConfigError(f"init_log_std must be a finite number, got {self.init_log_std}")
        self.robust.validate()
        return self


class Rollout:
    """One rollout's transitions; states are kept raw and as layer features."""

    def __init__(self, length: int, n: int, action: ActionSpec) -> None:
        self.states = np.zeros((length, n), dtype=np.float64)
        self.cells = np.zeros((length, n), dtype=np.int64)
        self.feats = np.zeros((length, 2 * n), dtype=np.float32)
        if action.is_discrete:
            self.actions = np.zeros(length, dtype=np.int64)
        else:  # the Gaussian sample u before the squash
            self.actions = np.zeros((length, action.size), dtype=np.float32)
        self.logprobs = np.zeros(length, dtype=np.float32)
        self.values = np.zeros(length, dtype=np.float32)
        self.rewards = np.zeros(length, dtype=np.float32)
        self.ends = np.zeros(length, dtype=np.float32)  # 1.0: the episode ended after step t

    def advantages(self, t_end: int, next_value: float, gamma: float, lam: float) -> np.ndarray:
        """GAE over steps ``0 .. t_end - 1``; ``next_value`` is V of the state after the last."""
        adv = np.zeros(t_end, dtype=np.float32)
        running = 0.0
        for t in reversed(range(t_end)):
            v_next = next_value if t == t_end - 1 else self.values[t + 1]
            keep = 1.0 - self.ends[t]
            delta = self.rewards[t] + gamma * keep * v_next - self.values[t]
            running = delta + gamma * lam * keep * running
            adv[t] = running
        return adv


@dataclass(frozen=True)
class Batch:
    """A minibatch of rollout steps as tensors."""

    x: torch.Tensor
    """``(B, 2n)`` layer features of the states."""
    actions: torch.Tensor
    """``(B,)`` discrete actions, or ``(B, m)`` Gaussian samples before the squash."""
    logprobs: torch.Tensor
    """``(B,)`` log-probabilities of the actions under the rollout's policy."""
    advantages: torch.Tensor
    """``(B,)`` GAE advantages."""
    returns: torch.Tensor
    """``(B,)`` value targets ``A + V_old``."""


@dataclass
class Networks:
    """The actor, its log-std (continuous), the value network, and the action spec."""

    actor: torch.nn.Module
    value: torch.nn.Module
    log_std: torch.nn.Parameter | None
    action: ActionSpec

    def distribution(self, out: torch.Tensor):
        """The action distribution on actor outputs ``(B, m)``."""
        if self.action.is_discrete:
            return Categorical(logits=out)
        return Normal(out, self.log_std.exp().expand_as(out))

    def log_prob(self, dist, actions: torch.Tensor) -> torch.Tensor:
        """``(B,)`` log-probabilities (summed over continuous action dimensions)."""
        lp = dist.log_prob(actions)
        return lp if self.action.is_discrete else lp.sum(dim=1)

    def entropy(self, dist) -> torch.Tensor:
        """``(B,)`` entropies (of the Gaussian before the squash, for continuous actions)."""
        ent = dist.entropy()
        return ent if self.action.is_discrete else ent.sum(dim=1)

    def actor_parameters(self) -> list[torch.nn.Parameter]:
        extra = [] if self.log_std is None else [self.log_std]
        return [*self.actor.parameters(), *extra]


def actor_loss(
    nets: Networks,
    batch: Batch,
    config: PPOConfig,
    pair_x: torch.Tensor | None = None,
    pair_targets: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """Eq. 5 on the actor: ``k * (clipped objective - entropy bonus) + (1 - k) * surrogate``.

    The pairs' cells ride along in the actor's forward pass. ``pair_targets`` are, for discrete
    actions, the pairs' states' actions ``(M,)``; for continuous actions the batch rows of the
    pairs ``(M,)``, whose (detached) mean actions are the targets.

    Returns (loss, nominal, surrogate, mean entropy).
    """
    b = len(batch.advantages)
    use_pairs = pair_x is not None and config.robust.enabled
    out = nets.actor(torch.cat([batch.x, pair_x]) if use_pairs else batch.x)  # (B [+ M], m)
    dist = nets.distribution(out[:b])
    ratio = (nets.log_prob(dist, batch.actions) - batch.logprobs).exp()  # (B,)
    adv = batch.advantages
    if config.normalize_advantages and b > 1:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    clipped = ratio.clamp(1.0 - config.clip_coef, 1.0 + config.clip_coef)
    entropy = nets.entropy(dist).mean()
    nominal = -torch.min(ratio * adv, clipped * adv).mean() - config.ent_coef * entropy
    surrogate = None
    if use_pairs:
        rc, spec = config.robust, nets.action
        if spec.is_discrete:
            target = pair_targets
        else:
            target = spec.to_actions(out[:b]).detach()[pair_targets]  # (M, m)
        surrogate = robust_loss(out[b:], target, spec, margin=rc.margin, n_states=b)
    return combine(nominal, surrogate, config.robust.k), nominal, surrogate, entropy.detach()


def value_loss(nets: Networks, batch: Batch) -> torch.Tensor:
    """``mean (V(s) - R)^2``."""
    return F.mse_loss(nets.value(batch.x).squeeze(1), batch.returns)


def make_networks(config: PPOConfig, seed: int) -> tuple[AbstractPolicy, Networks]:
    """A fresh actor policy and value network on the configured grid (weights from ``seed``)."""
    env = make_env(config.env_id)
    try:
        space = env.action_space
        if isinstance(space, gymnasium.spaces.Discrete):
            action = ActionSpec.discrete(int(space.n), action_labels(config.env_id))
        elif isinstance(space, gymnasium.spaces.Box):
            action = ActionSpec.continuous(space.low, space.high, config.action_tau)
        else:
            raise ConfigError(
                f"PPO needs Discrete or Box actions but {config.env_id!r} has {space}"
            )
    finally:
        env.close()
    if action.is_discrete and config.action_tau:
        raise ConfigError(
            f"action_tau applies to continuous actions, but {config.env_id!r} has discrete ones"
        )
    grid = config.grid
    actor = normalized_mlp(grid, [2 * grid.n, *config.hidden, action.size], config.activation, seed)
    value = normalized_mlp(grid, [2 * grid.n, *config.hidden, 1], config.activation, seed + 1)
    with torch.no_grad():  # a near-uniform (discrete) or centred (continuous) initial policy
        actor[-1].weight.mul_(0.01)
        actor[-1].bias.zero_()
    log_std = None
    if not action.is_discrete:
        log_std = torch.nn.Parameter(
            torch.full((action.size,), float(config.init_log_std), dtype=torch.float32)
        )
    policy = AbstractPolicy(grid, actor, action, env_id=config.env_id)
    return policy, Networks(actor, value, log_std, action)


def export_policy(policy: AbstractPolicy, config: PPOConfig) -> AbstractPolicy:
    """The trained actor as a plain-MLP policy (argmax of logits, or the squashed mean)."""
    arch = mlp_arch([2 * policy.grid.n, *config.hidden, policy.action.size], config.activation)
    net = fold_normalizer(policy.net, arch)
    return AbstractPolicy(policy.grid, net, policy.action, arch=arch, env_id=policy.env_id).eval()


def train(config: PPOConfig, *, seed: int, progress: Progress | None = None) -> TrainResult:
    """Train a PPO policy; the same ``(config, seed)`` gives the same weights.

    Args:
        config: the run's settings (see :class:`PPOConfig`).
        seed: seeds the networks, the action sampling, the minibatch order and the environment.
        progress: optional progress reporter (one bar over the environment steps).
    """
    return run_training("ppo", _train, config, seed, progress)


def _train(config: PPOConfig, seed: int, bar) -> TrainResult:
    t0 = time.perf_counter()
    rc = config.robust
    # --- setup: networks, optimisers, the robust guide, seeded randomness ---------------------
    policy, nets = make_networks(config, seed)
    grid, spec = policy.grid, policy.action
    actor_opt = torch.optim.Adam(nets.actor_parameters(), lr=config.learning_rate, eps=1e-5)
    value_opt = torch.optim.Adam(nets.value.parameters(), lr=config.learning_rate, eps=1e-5)
    guide = CertificateGuide(policy, rc)
    rng = np.random.default_rng(seed)
    sampler = torch.Generator().manual_seed(seed)
    env = make_env(config.env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    cell, feats = observe(grid, obs)  # (n,), (2n,)
    returns: list[float] = []
    episode_return = 0.0
    history: list[TrainLog] = []
    last = {
        "nominal": float("nan"),
        "surrogate": 0.0,
        "pairs": 0,
        "updates": 0,
        "exploration": float("nan"),
    }
    selection = BestWeights(policy, config, actor=nets.actor, log_std=nets.log_std)
    batch_states = None
    buf = Rollout(config.num_steps, grid.n, spec)
    stats = StateStats(grid.n)  # of every visited state, for --weights std
    step = 0

    while step < config.steps:
        length = min(config.num_steps, config.steps - step)
        if config.anneal_lr:
            for opt in (actor_opt, value_opt):
                opt.param_groups[0]["lr"] = config.learning_rate * (1.0 - step / config.steps)
        # --- act: sample from the current policy for one rollout -----------------------------
        for t in range(length):
            sample, action, logprob, value = _act(nets, feats, sampler)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            episode_return += float(reward)
            reward = float(reward) * config.reward_scale
            if truncated and not terminated:
                # A time limit is not a failure: bootstrap from the state the episode stopped in.
                with torch.no_grad():
                    stop = torch.from_numpy(grid.features(grid.cell_index(next_obs)))
                    reward += config.gamma * float(nets.value(stop)[0, 0])
            buf.states[t], buf.cells[t], buf.feats[t] = obs, cell, feats
            buf.actions[t] = sample[0].numpy() if not spec.is_discrete else action
            buf.logprobs[t], buf.values[t], buf.rewards[t] = logprob, value, reward
            buf.ends[t] = float(terminated or truncated)
            if terminated or truncated:
                returns.append(episode_return)
                episode_return = 0.0
                next_obs, _ = env.reset()
            obs = next_obs
            cell, feats = observe(grid, obs)
            step += 1
            bar.advance(1)

            # --- log: exact certificates (and Eq. 6) on the last minibatch -------------------
            log_due = step % config.log_every == 0 or step == config.steps
            if log_due and t < length - 1:  # at a rollout's end, log after its update instead
                row = log_row(step, returns, last, batch_states, guide, rc, last["exploration"])
                history.append(row)
                note(bar, history[-1].news())

            # --- select: keep the actor that does best on held-out validation episodes -------
            if config.eval_every and step % config.eval_every == 0:
                selection.check(step)

        # --- advantages: GAE over the rollout ------------------------------------------------
        with torch.no_grad():
            next_value = float(nets.value(torch.from_numpy(feats)[None])[0, 0])
        adv = buf.advantages(length, next_value, config.gamma, config.gae_lambda)  # (T,)
        ret = adv + buf.values[:length]  # (T,) value targets
        stats.add(buf.states[:length])

        # --- learn: update_epochs passes of shuffled minibatches ----------------------------
        radius = rc.radius_at(step / config.steps)  # 0 until the robust term switches on
        idx, nominal, surrogate, entropy = _learn(
            nets, (actor_opt, value_opt), buf, adv, ret, length, config, guide, radius, rng, last
        )
        batch_states = buf.states[idx]
        last["nominal"] = float(nominal.detach())
        last["surrogate"] = float(surrogate.detach()) if surrogate is not None else 0.0
        last["exploration"] = (
            float(entropy) if spec.is_discrete else float(nets.log_std.detach().exp().mean())
        )
        if log_due:
            row = log_row(step, returns, last, batch_states, guide, rc, last["exploration"])
            history.append(row)
            note(bar, history[-1].news())

    env.close()
    selected = selection.finish()
    return TrainResult(
        policy=export_policy(policy, config),
        algo="ppo",
        seed=seed,
        steps=config.steps,
        history=tuple(history),
        seconds=time.perf_counter() - t0,
        selected_step=selected,
        validation=tuple(selection.scores),
        state_std=stats.std(),
        state_count=stats.count,
    )


def _act(nets: Networks, feats: np.ndarray, sampler: torch.Generator):
    """One draw from the current policy at layer features ``feats`` ``(2n,)``: the raw sample,
    the action the environment takes, its log-probability and the state's value."""
    with torch.no_grad():
        x = torch.from_numpy(feats)[None]  # (1, 2n)
        dist = nets.distribution(nets.actor(x))
        sample = _sample(dist, sampler)  # (1,) or (1, m)
        logprob = float(nets.log_prob(dist, sample)[0])
        value = float(nets.value(x)[0, 0])
    if nets.action.is_discrete:
        action = int(sample[0])
    else:
        action = nets.action.to_actions(sample)[0].numpy().astype(np.float32)
    return sample, action, logprob, value


def _learn(nets, opts, buf, adv, ret, length, config, guide, radius, rng, last):
    """``update_epochs`` passes of shuffled minibatches over one rollout.

    Each pass shuffles the rollout with ``rng`` and, while the robust term is on (``radius >
    0``), searches the shuffled states' neighbour pairs once (``guide.round_blocks``), one block
    per minibatch. Counts updates and pairs into ``last``; returns the last minibatch's rows and
    its nominal loss, surrogate and entropy.
    """
    mb = math.ceil(length / config.num_minibatches)
    for _ in range(config.update_epochs):
        order = rng.permutation(length)  # (T,)
        epoch_pairs = None
        if radius > 0:  # one neighbour search per pass, on the shuffled states
            epoch_pairs = guide.round_blocks(buf.states[order], buf.cells[order], radius, mb)
        for start in range(0, length, mb):
            idx = order[start : start + mb]
            batch = Batch(
                x=torch.from_numpy(buf.feats[idx]),
                actions=torch.from_numpy(buf.actions[idx]),
                logprobs=torch.from_numpy(buf.logprobs[idx]),
                advantages=torch.from_numpy(adv[idx]),
                returns=torch.from_numpy(ret[idx]),
            )
            pair_x = pair_t = None
            if epoch_pairs is not None:
                pairs = epoch_pairs[start // mb]
                pair_x = pairs.x  # (M, 2n)
                pair_t = pairs.state_actions if nets.action.is_discrete else pairs.rows  # (M,)
                last["pairs"] += len(pairs)
            nominal, surrogate, entropy = _update(nets, opts, batch, config, pair_x, pair_t)
            last["updates"] += 1
    return idx, nominal, surrogate, entropy


def _update(nets, opts, batch, config, pair_x, pair_t):
    """One gradient step of the actor (Eq. 5 with the surrogate) and one of the value network."""
    actor_opt, value_opt = opts
    loss_a, nominal, surrogate, entropy = actor_loss(nets, batch, config, pair_x, pair_t)
    actor_opt.zero_grad()
    loss_a.backward()
    torch.nn.utils.clip_grad_norm_(nets.actor_parameters(), config.max_grad_norm)
    actor_opt.step()
    loss_v = config.vf_coef * value_loss(nets, batch)
    value_opt.zero_grad()
    loss_v.backward()
    torch.nn.utils.clip_grad_norm_(nets.value.parameters(), config.max_grad_norm)
    value_opt.step()
    return nominal, surrogate, entropy


def _sample(dist, generator: torch.Generator) -> torch.Tensor:
    """One draw from ``dist`` using ``generator`` (torch's ``sample`` takes none)."""
    if isinstance(dist, Categorical):
        return torch.multinomial(dist.probs, 1, generator=generator).squeeze(1)  # (1,)
    noise = torch.randn(dist.loc.shape, generator=generator)
    return dist.loc + dist.scale * noise  # (1, m)
