"""SAC on an abstraction-layer actor, nominal or certificate-guided (continuous actions).

One visible loop in the style of cleanrl: a replay buffer, twin critics with Polyak-averaged
targets, a tanh-squashed Gaussian actor and automatic entropy tuning. With the actor's mean
``z(s)`` and log-std ``l(s)`` (two heads of one network), an action is

    u = z(s) + exp(l(s)) * xi,   xi ~ N(0, I),     a = c + h * tanh(u)

with ``c, h`` the centre and half-range of the action box (the action spec's own squash), and

    log pi(a | s) = log N(u; z, exp(l)) - sum_j log(h_j (1 - tanh(u_j)^2) + 1e-6)
    y_i       = r_i + gamma * (1 - done_i) * (min_k Q_target_k(s'_i, a'_i) - alpha log pi(a'_i | s'_i))
    L_critic  = sum_k mean_i (Q_k(s_i, a_i) - y_i)^2
    L_actor   = mean_i (alpha log pi(a_i | s_i) - min_k Q_k(s_i, a_i))      (the nominal loss of Eq. 5)
    L_alpha   = -mean_i log(alpha) (log pi(a_i | s_i) + target_entropy)

The certificate-guided term of :mod:`sarob_audit.train.robust` joins the actor loss as
``k * L_actor + (1 - k) * L_surrogate``, on the actor's **deterministic** action
``c + h tanh(z)``: nearby cells whose mean action differs from the state's by more than
``action_tau`` are pulled towards it (``||mu(c) - mu(cell(s))||^2``). The critics are trained
nominally either way.

The saved policy acts by the mean, ``c + h tanh(z(s))``: the checkpoint holds the mean head
alone (the log-std head only matters while sampling). It carries the first critic as
``policy.extras["critic"]`` in the layout DDPG uses, so a critic attack can use it:
``critic(features (2n), action (m)) -> Q``.

>>> from sarob_audit.train.sac import SACConfig, train
>>> result = train(SACConfig(env_id="Pendulum-v1", steps=300, learning_starts=100), seed=0)
>>> sorted(result.policy.extras), result.policy.arch["sizes"]
(['critic'], [6, 64, 64, 1])
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from sarob_audit.core.policy import AbstractPolicy, ActionSpec, Extra, mlp_arch
from sarob_audit.errors import ConfigError
from sarob_audit.progress import Progress, note
from sarob_audit.train.common import (
    Batch,
    BestWeights,
    Collector,
    ReplayBuffer,
    ReplayRound,
    TrainLog,
    TrainResult,
    continuous_actions,
    fold_normalizer,
    frozen,
    log_row,
    normalized_mlp,
    run_training,
)
from sarob_audit.train.config import ActorCriticConfig
from sarob_audit.train.ddpg import critic_value
from sarob_audit.train.robust import CertificateGuide, combine, robust_loss

#: The log-std head's output is squashed into this range.
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclass(frozen=True)
class SACConfig(ActorCriticConfig):
    """Everything a SAC run needs besides its seed."""

    steps: int = 20_000
    learning_rate: float = 3e-4
    alpha: float = 0.2
    """Initial entropy temperature (fixed when ``autotune`` is off)."""
    autotune: bool = True
    """Tune the temperature so that the policy's entropy tracks ``target_entropy``."""
    target_entropy: float | None = None
    """Entropy the temperature aims for; None is ``-m`` (minus the action dimension)."""

    def validate(self) -> SACConfig:
        """Return ``self``, or raise :class:`ConfigError` naming the first bad value."""
        self._check(("alpha",))
        if self.target_entropy is not None and not math.isfinite(self.target_entropy):
            raise ConfigError(f"target_entropy must be a finite number, got {self.target_entropy}")
        self.robust.validate()
        return self


@dataclass
class Networks:
    """The actor (mean and log-std heads), twin critics and their targets, and the action spec."""

    actor: torch.nn.Module
    """``(B, 2n) -> (B, 2m)``: the mean ``z`` in the first ``m`` outputs, the raw log-std after."""
    critic1: torch.nn.Module
    critic2: torch.nn.Module
    critic1_target: torch.nn.Module
    critic2_target: torch.nn.Module
    log_alpha: torch.Tensor
    """The log of the entropy temperature (trained when autotuning)."""
    action: ActionSpec

    def heads(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean ``(B, m)`` and log-std ``(B, m)`` from actor outputs ``(B, 2m)``."""
        m = self.action.size
        raw = torch.tanh(out[:, m:])  # squashed into [LOG_STD_MIN, LOG_STD_MAX]
        return out[:, :m], LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (raw + 1.0)

    def sample(
        self, out: torch.Tensor, generator: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action ``(B, m)`` and its log-probability ``(B,)``."""
        mean, log_std = self.heads(out)
        std = log_std.exp()
        xi = torch.randn(mean.shape, generator=generator)
        u = mean + std * xi  # (B, m)
        half = torch.as_tensor(np.subtract(self.action.high, self.action.low) / 2, dtype=u.dtype)
        log_n = (-0.5 * xi.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(dim=1)
        log_det = torch.log(half * (1.0 - torch.tanh(u).pow(2)) + 1e-6).sum(dim=1)
        return self.action.to_actions(u), log_n - log_det

    def q_min(self, critics, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return torch.min(critic_value(critics[0], x, a), critic_value(critics[1], x, a))


def critic_loss(
    nets: Networks, batch: Batch, config: SACConfig, generator: torch.Generator
) -> torch.Tensor:
    """The twin critics' soft TD loss."""
    with torch.no_grad():
        next_a, next_logp = nets.sample(nets.actor(batch.next_x), generator)
        next_q = nets.q_min((nets.critic1_target, nets.critic2_target), batch.next_x, next_a)
        soft = next_q - nets.log_alpha.exp() * next_logp  # (B,)
        y = batch.rewards + config.gamma * (1.0 - batch.dones) * soft
    q1 = critic_value(nets.critic1, batch.x, batch.actions)
    q2 = critic_value(nets.critic2, batch.x, batch.actions)
    return F.mse_loss(q1, y) + F.mse_loss(q2, y)


def actor_loss(
    nets: Networks,
    batch: Batch,
    config: SACConfig,
    generator: torch.Generator,
    pair_x: torch.Tensor | None = None,
    pair_rows: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """Eq. 5 on the actor: ``k * mean(alpha log pi - min Q) + (1 - k) * surrogate``.

    The pairs' cells ride along in the actor's forward pass; the surrogate compares their mean
    actions with the (detached) mean action of their state's cell.

    Returns (loss, nominal, surrogate, log-probabilities ``(B,)`` detached).
    """
    b = len(batch.rewards)
    use_pairs = pair_x is not None and config.robust.enabled
    out = nets.actor(torch.cat([batch.x, pair_x]) if use_pairs else batch.x)  # (B [+ M], 2m)
    a, logp = nets.sample(out[:b], generator)  # (B, m), (B,)
    q = nets.q_min((nets.critic1, nets.critic2), batch.x, a)  # (B,)
    nominal = (nets.log_alpha.exp().detach() * logp - q).mean()
    surrogate = None
    if use_pairs:
        mean = nets.heads(out)[0]  # (B + M, m) the deterministic head
        target = nets.action.to_actions(mean[:b]).detach()[pair_rows]  # (M, m)
        surrogate = robust_loss(
            mean[b:], target, nets.action, margin=0.0, n_states=config.robust.searched(b)
        )
    return combine(nominal, surrogate, config.robust.k), nominal, surrogate, logp.detach()


def _polyak(target: torch.nn.Module, online: torch.nn.Module, share: float) -> None:
    with torch.no_grad():
        for t, o in zip(target.parameters(), online.parameters()):
            t.lerp_(o, share)


def make_networks(config: SACConfig, seed: int) -> tuple[AbstractPolicy, Networks]:
    """A fresh actor policy, twin critics and temperature (weights drawn from ``seed``).

    The returned policy wraps the two-headed training actor; :func:`export_policy` cuts it down
    to the mean head.
    """
    grid = config.grid
    action = continuous_actions(config.env_id, "SAC", config.action_tau)
    low, high = np.asarray(action.low), np.asarray(action.high)
    m = action.size
    actor = normalized_mlp(grid, [2 * grid.n, *config.hidden, 2 * m], config.activation, seed)
    extra = ((low + high) / 2, (high - low) / 2)
    sizes = [2 * grid.n + m, *config.hidden, 1]
    critic1 = normalized_mlp(grid, sizes, config.activation, seed + 1, extra=extra)
    critic2 = normalized_mlp(grid, sizes, config.activation, seed + 2, extra=extra)
    log_alpha = torch.tensor(
        math.log(config.alpha), dtype=torch.float32, requires_grad=config.autotune
    )
    nets = Networks(
        actor, critic1, critic2, copy.deepcopy(critic1), copy.deepcopy(critic2), log_alpha, action
    )
    policy = AbstractPolicy(grid, MeanHead(actor, m), action, env_id=config.env_id)
    return policy, nets


class MeanHead(torch.nn.Module):
    """The actor's first ``m`` outputs (the mean ``z``), sharing the actor's weights.

    The certificate guide and validation read the policy through this view while training.
    """

    def __init__(self, actor: torch.nn.Module, m: int) -> None:
        super().__init__()
        self.actor, self.m = actor, m

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.actor(x)[:, : self.m]  # (B, m)


def export_policy(nets: Networks, policy: AbstractPolicy, config: SACConfig) -> AbstractPolicy:
    """The mean head as a plain-MLP policy carrying the first critic as ``extras["critic"]``."""
    n, m = policy.grid.n, policy.action.size
    actor_arch = mlp_arch([2 * n, *config.hidden, m], config.activation)
    critic_arch = mlp_arch([2 * n + m, *config.hidden, 1], config.activation)
    mean_only = copy.deepcopy(nets.actor)
    last = nets.actor[-1]
    mean_only[-1] = torch.nn.Linear(last.in_features, m, dtype=torch.float32)
    with torch.no_grad():
        mean_only[-1].weight.copy_(last.weight[:m])
        mean_only[-1].bias.copy_(last.bias[:m])
    info = {
        "role": "SAC critic Q(s, a) (the first of the twin critics)",
        "inputs": f"the state's cell features ({2 * n}: the {n} lower bounds, then the {n} "
        f"upper bounds), then the action ({m}), concatenated",
        "output": "Q value (1), a soft value: it includes SAC's entropy bonus",
    }
    extra = Extra(critic_arch, fold_normalizer(nets.critic1, critic_arch), info)
    return AbstractPolicy(
        policy.grid,
        fold_normalizer(mean_only, actor_arch),
        policy.action,
        arch=actor_arch,
        env_id=policy.env_id,
        extras={"critic": extra},
    ).eval()


def train(config: SACConfig, *, seed: int, progress: Progress | None = None) -> TrainResult:
    """Train a SAC policy; the same ``(config, seed)`` gives the same weights.

    Args:
        config: the run's settings (see :class:`SACConfig`).
        seed: seeds the networks, the action sampling, the replay sampling and the environment.
        progress: optional progress reporter (one bar over the environment steps).
    """
    return run_training("sac", _train, config, seed, progress)


def _train(config: SACConfig, seed: int, bar) -> TrainResult:
    t0 = time.perf_counter()
    rc = config.robust
    # --- setup: networks, optimisers, buffer, the robust guide, seeded randomness -------------
    policy, nets = make_networks(config, seed)
    grid, spec = policy.grid, policy.action
    low, high = np.asarray(spec.low), np.asarray(spec.high)
    target_entropy = -float(spec.size) if config.target_entropy is None else config.target_entropy
    actor_opt = torch.optim.Adam(nets.actor.parameters(), lr=config.learning_rate)
    critic_params = [*nets.critic1.parameters(), *nets.critic2.parameters()]
    critic_opt = torch.optim.Adam(critic_params, lr=config.critic_learning_rate)
    alpha_opt = torch.optim.Adam([nets.log_alpha], lr=config.learning_rate)
    opts, entropy = (critic_opt, actor_opt, alpha_opt), target_entropy
    buffer = ReplayBuffer(config.buffer_size, grid.n, spec.size)
    guide = CertificateGuide(policy, rc)
    rng = np.random.default_rng(seed)
    sampler = torch.Generator().manual_seed(seed)
    world = Collector(
        config.env_id, grid, buffer, seed, rng, exploring_starts=config.exploring_starts
    )
    history: list[TrainLog] = []
    last = {"nominal": float("nan"), "surrogate": 0.0, "pairs": 0, "updates": 0}
    selection = BestWeights(policy, config, actor=nets.actor, critic=nets.critic1)
    batch_states = None

    for step in range(config.steps):
        # --- act: uniform at first, then a sample from the squashed Gaussian ----------------
        if step < config.learning_starts:
            action = rng.uniform(low, high)
        else:
            with torch.no_grad():
                action = nets.sample(nets.actor(torch.from_numpy(world.feats)[None]), sampler)[0]
            action = action[0].numpy()
        world.step(action.astype(np.float32))

        # --- learn: critics, then actor (+ robust surrogate), then the temperature ----------
        if step >= config.learning_starts and step % config.train_frequency == 0:
            rnd = ReplayRound.draw(buffer, guide, config, step, rng)
            batch_states = rnd.states
            for j in range(config.gradient_steps):
                batch = rnd.batch(buffer, j, config.batch_size)
                pairs = rnd.pair_block(j, last)
                nominal, surrogate = _update(nets, opts, batch, pairs, config, sampler, entropy)
                last["updates"] += 1
            last["nominal"] = float(nominal.detach())
            last["surrogate"] = float(surrogate.detach()) if surrogate is not None else 0.0

        # --- log: exact certificates (and Eq. 6) on the last batch --------------------------
        if (step + 1) % config.log_every == 0 or step + 1 == config.steps:
            recent = None if batch_states is None else batch_states[-config.batch_size :]
            alpha = float(nets.log_alpha.detach().exp())
            history.append(log_row(step + 1, world.returns, last, recent, guide, rc, alpha))
            note(bar, history[-1].news())

        # --- select: keep the actor that does best on held-out validation episodes ----------
        if config.eval_every and (step + 1) % config.eval_every == 0:
            selection.check(step + 1)
        bar.advance(1)

    world.close()
    selected = selection.finish()
    return TrainResult(
        policy=export_policy(nets, policy, config),
        algo="sac",
        seed=seed,
        steps=config.steps,
        history=tuple(history),
        seconds=time.perf_counter() - t0,
        selected_step=selected,
        validation=tuple(selection.scores),
        state_std=buffer.stats.std(),
        state_count=buffer.stats.count,
    )


def _update(nets, opts, batch, pairs, config, sampler, target_entropy):
    """One gradient step of the critics, then the actor (+ the surrogate on ``pairs``), then
    the temperature, then the target critics; returns the actor's nominal loss and surrogate."""
    critic_opt, actor_opt, alpha_opt = opts
    loss_c = critic_loss(nets, batch, config, sampler)
    critic_opt.zero_grad()
    loss_c.backward()
    critic_opt.step()
    pair_x, pair_rows = (None, None) if pairs is None else (pairs.x, pairs.rows)  # (M, 2n), (M,)
    with frozen(nets.critic1, nets.critic2):
        loss_a, nominal, surrogate, logp = actor_loss(
            nets, batch, config, sampler, pair_x, pair_rows
        )
        actor_opt.zero_grad()
        loss_a.backward()
    actor_opt.step()
    if config.autotune:
        loss_alpha = -(nets.log_alpha * (logp + target_entropy)).mean()
        alpha_opt.zero_grad()
        loss_alpha.backward()
        alpha_opt.step()
    _polyak(nets.critic1_target, nets.critic1, config.polyak)
    _polyak(nets.critic2_target, nets.critic2, config.polyak)
    return nominal, surrogate
