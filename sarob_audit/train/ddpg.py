"""DDPG on an abstraction-layer actor, nominal or certificate-guided (continuous actions).

One visible loop in the style of cleanrl: Gaussian exploration noise, a replay buffer, target
networks with Polyak averaging, and the two DDPG losses

    y_i = r_i + gamma * (1 - done_i) * Q_target(s'_i, mu_target(s'_i))
    L_critic = mean_i (y_i - Q(s_i, a_i))^2
    L_actor  = -mean_i Q(s_i, mu(s_i))                 (the nominal loss of Eq. 5)

TD3's three changes are options (``--td3`` turns all three on, TD3's own settings):
``twin_critics`` learns two critics and bootstraps from the smaller target value,
``policy_delay`` updates the actor and the target networks once every that many critic
steps, and ``target_noise`` (with ``target_noise_clip``) smooths the target policy with
clipped Gaussian noise, both as shares of each action's half-range. The actor loss uses the
first critic, which is the one the checkpoint carries.

The certificate-guided term of :mod:`sarob_audit.train.robust` joins the actor loss as
``k * L_actor + (1 - k) * L_surrogate``, where the surrogate pulls the actions of nearby
cells whose action differs by more than ``action_tau`` towards the state's own action
(``||mu(c) - mu(cell(s))||^2``). The critic is trained nominally either way.

Both networks see the abstraction layer's ``2n`` cell features of the state; the critic also
sees the action. The saved checkpoint carries the critic as ``policy.extras["critic"]``, so a
critic attack can use it: ``critic(features (2n), action (m)) -> Q``.

``plain`` trains the same DDPG with no abstraction layer (the paper's "DDPG" rows): both
networks read the ``n`` raw observations, normalised by the grid's box, and the checkpoint is
a :class:`~sarob_audit.core.policy.PlainPolicy` whose observation box is that grid box (what
``--weights range`` measures in). The certificate-guided term needs the layer's cells, so it
is refused there.

>>> from sarob_audit.train.ddpg import DDPGConfig, train
>>> result = train(DDPGConfig(env_id="Pendulum-v1", steps=300, learning_starts=100), seed=0)
>>> sorted(result.policy.extras), result.policy.action.is_discrete
(['critic'], False)
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, replace

import numpy as np
import torch
import torch.nn.functional as F

from sarob_audit.core.observation import ObservationBox
from sarob_audit.core.policy import AbstractPolicy, ActionSpec, Extra, PlainPolicy, mlp_arch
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
    observe,
    observe_raw,
    run_training,
)
from sarob_audit.train.config import ActorCriticConfig
from sarob_audit.train.robust import CertificateGuide, combine, robust_loss


@dataclass(frozen=True)
class DDPGConfig(ActorCriticConfig):
    """Everything a DDPG run needs besides its seed."""

    steps: int = 30_000
    train_frequency: int = 2
    gradient_steps: int = 2
    exploration_noise: float = 0.1
    """Std of the Gaussian action noise, as a share of each action's half-range."""
    twin_critics: bool = False
    """TD3: learn two critics and bootstrap from the smaller of their target values."""
    policy_delay: int = 1
    """TD3: update the actor and the target networks once every this many critic updates."""
    target_noise: float = 0.0
    """TD3: std of the Gaussian noise added to the target policy's action (target policy
    smoothing), as a share of each action's half-range; 0 turns it off."""
    target_noise_clip: float = 0.5
    """TD3: the target noise is clipped to this share of each action's half-range."""
    plain: bool = False
    """No abstraction layer: the networks read the raw observation (see the module doc)."""

    def validate(self) -> DDPGConfig:
        """Return ``self``, or raise :class:`ConfigError` naming the first bad value."""
        self._check(
            positive=("policy_delay",),
            non_negative=("exploration_noise", "target_noise", "target_noise_clip"),
        )
        self.robust.validate()
        if self.plain and self.robust.enabled:
            raise ConfigError(
                "the certificate-guided term (--robust-k < 1) needs the abstraction layer's "
                "cells: drop --plain or --robust-k"
            )
        return self

    def as_td3(self) -> DDPGConfig:
        """This config with TD3's three changes at TD3's settings (twin critics, actor and
        targets every 2 critic steps, target noise 0.2 clipped at 0.5)."""
        return replace(self, twin_critics=True, policy_delay=2, target_noise=0.2)


@dataclass
class Networks:
    """The four networks of DDPG and how actions are read from the actor."""

    actor: torch.nn.Module
    critic: torch.nn.Module
    actor_target: torch.nn.Module
    critic_target: torch.nn.Module
    action: ActionSpec
    critic2: torch.nn.Module | None = None
    """TD3's second critic (``None`` without twin critics)."""
    critic2_target: torch.nn.Module | None = None
    noise: torch.Generator = field(default_factory=torch.Generator)
    """Draws the target policy smoothing noise."""

    def critics(self) -> list[torch.nn.Module]:
        """The online critics (one, or TD3's two)."""
        return [self.critic] if self.critic2 is None else [self.critic, self.critic2]


def critic_value(critic: torch.nn.Module, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """``Q(s, a)`` ``(B,)`` from cell features ``(B, 2n)`` and actions ``(B, m)``."""
    return critic(torch.cat([x, a], dim=1)).squeeze(1)


def critic_loss(nets: Networks, batch: Batch, config: DDPGConfig) -> torch.Tensor:
    """The TD loss of the critic (TD3: of both critics, from the smaller target value)."""
    with torch.no_grad():
        next_a = nets.action.to_actions(nets.actor_target(batch.next_x))  # (B, m)
        if config.target_noise > 0:
            low = torch.as_tensor(nets.action.low, dtype=next_a.dtype)
            high = torch.as_tensor(nets.action.high, dtype=next_a.dtype)
            eps = torch.randn(next_a.shape, generator=nets.noise) * config.target_noise
            eps = eps.clamp(-config.target_noise_clip, config.target_noise_clip) * (high - low) / 2
            next_a = torch.maximum(torch.minimum(next_a + eps, high), low)
        next_q = critic_value(nets.critic_target, batch.next_x, next_a)  # (B,)
        if nets.critic2 is not None:
            next_q = torch.min(next_q, critic_value(nets.critic2_target, batch.next_x, next_a))
        y = batch.rewards + config.gamma * (1.0 - batch.dones) * next_q
    return sum(F.mse_loss(critic_value(c, batch.x, batch.actions), y) for c in nets.critics())


def actor_loss(
    nets: Networks, batch: Batch, config: DDPGConfig, pair_x=None, pair_rows=None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Eq. 5 on the actor: ``k * (-mean Q(s, mu(s))) + (1 - k) * surrogate``.

    Returns (loss, nominal, surrogate). The pairs' cells ride along in the actor's forward
    pass; their target is the (detached) action of their state's cell.
    """
    b = len(batch.rewards)
    use_pairs = pair_x is not None and config.robust.enabled
    out = nets.actor(torch.cat([batch.x, pair_x]) if use_pairs else batch.x)  # (B [+ M], m)
    mu = nets.action.to_actions(out[:b])  # (B, m)
    nominal = -critic_value(nets.critic, batch.x, mu).mean()
    surrogate = None
    if use_pairs:
        target = mu.detach()[pair_rows]  # (M, m)
        surrogate = robust_loss(
            out[b:], target, nets.action, margin=0.0, n_states=config.robust.searched(b)
        )
    return combine(nominal, surrogate, config.robust.k), nominal, surrogate


def _polyak(target: torch.nn.Module, online: torch.nn.Module, share: float) -> None:
    with torch.no_grad():
        for t, o in zip(target.parameters(), online.parameters()):
            t.lerp_(o, share)


def make_networks(config: DDPGConfig, seed: int) -> tuple[AbstractPolicy, Networks]:
    """A fresh actor policy and critic on the configured grid (weights drawn from ``seed``)."""
    grid = config.grid
    action = continuous_actions(config.env_id, "DDPG", config.action_tau)
    low, high = np.asarray(action.low), np.asarray(action.high)
    m, width = action.size, input_width(config)

    def critic_net(net_seed: int) -> torch.nn.Module:
        action_scaling = ((low + high) / 2, (high - low) / 2)
        sizes = [width + m, *config.hidden, 1]
        return normalized_mlp(
            grid, sizes, config.activation, net_seed, extra=action_scaling, raw=config.plain
        )

    sizes = [width, *config.hidden, m]
    actor = normalized_mlp(grid, sizes, config.activation, seed, raw=config.plain)
    critic = critic_net(seed + 1)
    critic2 = critic_net(seed + 2) if config.twin_critics else None
    if config.plain:
        box = ObservationBox.vector(grid.n, grid.low, grid.high)
        policy = PlainPolicy(box, actor, action, env_id=config.env_id)
    else:
        policy = AbstractPolicy(grid, actor, action, env_id=config.env_id)
    nets = Networks(
        actor,
        critic,
        copy.deepcopy(actor),
        copy.deepcopy(critic),
        action,
        critic2,
        copy.deepcopy(critic2),
        torch.Generator().manual_seed(seed + 3),
    )
    return policy, nets


def input_width(config: DDPGConfig) -> int:
    """What the networks read of a state: the layer's ``2n`` features, or ``n`` raw values."""
    n = config.grid.n
    return n if config.plain else 2 * n


def export_policy(policy, critic: torch.nn.Module, config: DDPGConfig):
    """The trained actor as a plain-MLP policy carrying its critic as ``extras["critic"]``."""
    n, m, width = policy.observation.n, policy.action.size, input_width(config)
    actor_arch = mlp_arch([width, *config.hidden, m], config.activation)
    critic_arch = mlp_arch([width + m, *config.hidden, 1], config.activation)
    state = (
        f"the raw observation ({n})"
        if config.plain
        else f"the state's cell features ({2 * n}: the {n} lower bounds, then the {n} upper bounds)"
    )
    info = {
        "role": "DDPG critic Q(s, a)",
        "inputs": f"{state}, then the action ({m}), concatenated",
        "output": "Q value (1)",
    }
    extra = Extra(critic_arch, fold_normalizer(critic, critic_arch), info)
    kind = PlainPolicy if config.plain else AbstractPolicy
    return kind(
        policy.observation,
        fold_normalizer(policy.net, actor_arch),
        policy.action,
        arch=actor_arch,
        env_id=policy.env_id,
        extras={"critic": extra},
    ).eval()


def train(config: DDPGConfig, *, seed: int, progress: Progress | None = None) -> TrainResult:
    """Train a DDPG policy; the same ``(config, seed)`` gives the same weights.

    Args:
        config: the run's settings (see :class:`DDPGConfig`).
        seed: seeds the networks, the noise, the replay sampling and the environment.
        progress: optional progress reporter (one bar over the environment steps).
    """
    return run_training("ddpg", _train, config, seed, progress)


def _train(config: DDPGConfig, seed: int, bar) -> TrainResult:
    t0 = time.perf_counter()
    rc = config.robust
    # --- setup: networks, optimisers, buffer, the robust guide, seeded randomness -------------
    policy, nets = make_networks(config, seed)
    grid, spec = config.grid, policy.action
    low, high = np.asarray(spec.low), np.asarray(spec.high)
    noise_std = config.exploration_noise * (high - low) / 2
    actor_opt = torch.optim.Adam(nets.actor.parameters(), lr=config.learning_rate)
    critic_params = [p for c in nets.critics() for p in c.parameters()]
    critic_opt = torch.optim.Adam(critic_params, lr=config.critic_learning_rate)
    buffer = ReplayBuffer(config.buffer_size, grid.n, spec.size, width=input_width(config))
    guide = None if config.plain else CertificateGuide(policy, rc)
    rng = np.random.default_rng(seed)
    see = observe_raw if config.plain else observe  # what the networks read of a state
    world = Collector(
        config.env_id, grid, buffer, seed, rng, see=see, exploring_starts=config.exploring_starts
    )
    history: list[TrainLog] = []
    last = {"nominal": float("nan"), "surrogate": 0.0, "pairs": 0, "updates": 0}
    selection = BestWeights(policy, config, actor=nets.actor, critic=nets.critic)
    batch_states = None
    updates = 0  # critic updates so far (TD3 updates the actor every policy_delay of them)

    for step in range(config.steps):
        # --- act: uniform at first, then the actor's action plus Gaussian noise -------------
        if step < config.learning_starts:
            action = rng.uniform(low, high)
        else:
            with torch.no_grad():
                mu = spec.to_actions(nets.actor(torch.from_numpy(world.feats)[None]))[0].numpy()
            action = np.clip(mu + rng.normal(0.0, noise_std), low, high)
        world.step(action.astype(np.float32))

        # --- learn: critic TD loss, then actor loss (+ robust surrogate) ----------------------
        if step >= config.learning_starts and step % config.train_frequency == 0:
            due = [(updates + j) % config.policy_delay == 0 for j in range(config.gradient_steps)]
            rnd = ReplayRound.draw(buffer, guide, config, step, rng, due)
            batch_states = rnd.states
            for j in range(config.gradient_steps):
                batch = rnd.batch(buffer, j, config.batch_size)
                actor_due = updates % config.policy_delay == 0
                pairs = rnd.pair_block(j, last) if actor_due else None
                out = _update(nets, (critic_opt, actor_opt), batch, pairs, config, actor_due)
                updates += 1
                if out is not None:
                    nominal, surrogate = out
                    last["updates"] += 1
                    last["nominal"] = float(nominal.detach())
                    last["surrogate"] = float(surrogate.detach()) if surrogate is not None else 0.0

        # --- log: exact certificates (and Eq. 6) on the last batch --------------------------
        if (step + 1) % config.log_every == 0 or step + 1 == config.steps:
            recent = (
                None
                if batch_states is None or guide is None
                else batch_states[-config.batch_size :]
            )
            row = log_row(
                step + 1, world.returns, last, recent, guide, rc, config.exploration_noise
            )
            history.append(row)
            note(bar, history[-1].news())

        # --- select: keep the actor that does best on held-out validation episodes ----------
        if config.eval_every and (step + 1) % config.eval_every == 0:
            selection.check(step + 1)
        bar.advance(1)

    world.close()
    selected = selection.finish()
    return TrainResult(
        policy=export_policy(policy, nets.critic, config),
        algo="ddpg",
        seed=seed,
        steps=config.steps,
        history=tuple(history),
        seconds=time.perf_counter() - t0,
        selected_step=selected,
        validation=tuple(selection.scores),
        state_std=buffer.stats.std(),
        state_count=buffer.stats.count,
    )


def _update(nets, opts, batch, pairs, config, actor_due: bool = True):
    """One gradient step of the critic(s); when ``actor_due``, then the actor (+ the surrogate
    on ``pairs``) and the target networks. Returns the actor's nominal loss and surrogate, or
    ``None`` when the actor was not due (TD3's delayed updates)."""
    critic_opt, actor_opt = opts
    loss_c = critic_loss(nets, batch, config)
    critic_opt.zero_grad()
    loss_c.backward()
    critic_opt.step()
    if not actor_due:
        return None
    pair_x, pair_rows = (None, None) if pairs is None else (pairs.x, pairs.rows)  # (M, 2n), (M,)
    with frozen(nets.critic):
        loss_a, nominal, surrogate = actor_loss(nets, batch, config, pair_x, pair_rows)
        actor_opt.zero_grad()
        loss_a.backward()
    actor_opt.step()
    _polyak(nets.actor_target, nets.actor, config.polyak)
    _polyak(nets.critic_target, nets.critic, config.polyak)
    if nets.critic2 is not None:
        _polyak(nets.critic2_target, nets.critic2, config.polyak)
    return nominal, surrogate
