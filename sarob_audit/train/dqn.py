"""Deep Q-learning on an abstraction-layer network, nominal or certificate-guided.

One visible loop in the style of cleanrl: epsilon-greedy acting, a replay buffer, a target
network, and the TD loss of the paper's Eq. 7/8,

    y_i = r_i + gamma * (1 - done_i) * max_a' Q_target(s'_i, a')
    L_nominal = mean_i (y_i - Q(s_i, a_i))^2            (Huber instead of the square if asked)

combined with the robust surrogate of :mod:`sarob_audit.train.robust` as
``k * L_nominal + (1 - k) * L_surrogate`` (Eq. 5). With ``k = 1`` (the default) this is plain
DQN and the robust machinery is never called. The exact Eq. 6 value on the current batch is
computed every ``log_every`` steps and logged; it is not differentiable and is never trained on.

Because the network only sees cell bounds, the replay buffer stores each state's layer features
(the ``2n`` interval bounds) next to the raw state, which the robust term needs for exact
distances.

>>> from sarob_audit.train.dqn import DQNConfig, train
>>> result = train(DQNConfig(steps=300, learning_starts=100, log_every=100), seed=0)
>>> result.policy.env_id, len(result.history)
('MountainCar-v0', 3)
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum

import gymnasium
import numpy as np
import torch
import torch.nn.functional as F

from sarob_audit.core.policy import AbstractPolicy, ActionSpec, mlp_arch
from sarob_audit.envs.defaults import action_labels, make_env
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
    fold_normalizer,
    linear_schedule,
    log_row,
    normalized_mlp,
    run_training,
)
from sarob_audit.train.config import ReplayConfig
from sarob_audit.train.robust import CertificateGuide, combine, robust_loss


class TDLoss(str, Enum):
    """Penalty on the TD error."""

    MSE = "mse"
    HUBER = "huber"


@dataclass(frozen=True)
class DQNConfig(ReplayConfig):
    """Everything a DQN run needs besides its seed."""

    buffer_size: int = 50_000
    train_frequency: int = 4
    target_update: int = 500
    """Environment steps between copies of the online network into the target network."""
    epsilon_start: float = 1.0
    """Exploration rate at step 0."""
    epsilon_end: float = 0.05
    """Exploration rate after the decay."""
    exploration_fraction: float = 0.3
    """Share of ``steps`` over which epsilon decays linearly."""
    exploration_repeat: int = 1
    """An exploratory action is held for a uniform 1..N steps (1: plain epsilon-greedy).
    Holding random actions is what lets exploration swing a Mountain Car up."""
    td_loss: TDLoss = TDLoss.MSE
    """Squared TD error (the paper's Eq. 8) or Huber."""
    max_grad_norm: float | None = 10.0
    """Clip the gradient norm to this value; None disables clipping."""
    normalize_inputs: bool = True
    """Train on features scaled to about [-1, 1] per dimension; the scaling is folded into the
    first layer afterwards, so the saved network is a plain MLP."""

    def validate(self) -> DQNConfig:
        """Return ``self``, or raise :class:`ConfigError` naming the first bad value."""
        self._check(("target_update", "exploration_repeat"))
        for name in ("epsilon_start", "epsilon_end", "exploration_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        self.robust.validate()
        return self


def dqn_loss(
    q_net: torch.nn.Module,
    target_net: torch.nn.Module,
    batch: Batch,
    config: DQNConfig,
    action: ActionSpec,
    pair_x: torch.Tensor | None = None,
    pair_actions: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Eq. 5 for DQN: ``k * TD loss + (1 - k) * surrogate``; returns (loss, nominal, surrogate).

    The pairs' cells ride along in the same forward pass as the batch (one network call).
    Without pairs (or with ``k = 1``) the loss is the TD loss itself.
    """
    b = len(batch.actions)
    with torch.no_grad():
        next_q = target_net(batch.next_x).max(dim=1).values  # (B,)
        y = batch.rewards + config.gamma * (1.0 - batch.dones) * next_q  # (B,)
    use_pairs = pair_x is not None and config.robust.enabled
    out = q_net(torch.cat([batch.x, pair_x]) if use_pairs else batch.x)  # (B [+ M], A)
    q = out[:b].gather(1, batch.actions.view(-1, 1)).squeeze(1)  # (B,)
    if config.td_loss is TDLoss.HUBER:
        nominal = F.smooth_l1_loss(q, y)
    else:
        nominal = F.mse_loss(q, y)
    surrogate = None
    if use_pairs:
        rc = config.robust
        surrogate = robust_loss(
            out[b:], pair_actions, action, margin=rc.margin, n_states=rc.searched(b)
        )
    return combine(nominal, surrogate, config.robust.k), nominal, surrogate


def make_policy(config: DQNConfig, seed: int) -> AbstractPolicy:
    """A fresh Q network on the configured grid (weights drawn from ``seed``).

    With ``normalize_inputs`` the network starts with an :class:`InputNormalizer`; call
    :func:`export_policy` after training to get the plain-MLP policy a checkpoint stores.
    """
    env = make_env(config.env_id)
    try:
        if not isinstance(env.action_space, gymnasium.spaces.Discrete):
            raise ConfigError(
                f"DQN needs discrete actions but {config.env_id!r} has {env.action_space}: "
                "use a continuous-action algorithm"
            )
        n_actions = int(env.action_space.n)
    finally:
        env.close()
    grid = config.grid
    action = ActionSpec.discrete(n_actions, action_labels(config.env_id))
    sizes = [2 * grid.n, *config.hidden, n_actions]
    arch = mlp_arch(sizes, config.activation)
    if config.normalize_inputs:
        net = normalized_mlp(grid, sizes, config.activation, seed)
        return AbstractPolicy(grid, net, action, env_id=config.env_id)
    policy = AbstractPolicy.mlp(
        grid, config.hidden, n_actions, config.activation, env_id=config.env_id, seed=seed
    )
    policy.action = action
    policy.arch = arch
    return policy


def export_policy(policy: AbstractPolicy, config: DQNConfig) -> AbstractPolicy:
    """The trained policy with a plain MLP network (normaliser folded in), ready to save."""
    if policy.arch is not None:
        return policy.eval()
    arch = mlp_arch([2 * policy.grid.n, *config.hidden, policy.action.size], config.activation)
    net = fold_normalizer(policy.net, arch)
    return AbstractPolicy(policy.grid, net, policy.action, arch=arch, env_id=policy.env_id).eval()


def train(config: DQNConfig, *, seed: int, progress: Progress | None = None) -> TrainResult:
    """Train a DQN policy; the same ``(config, seed)`` gives the same weights.

    Args:
        config: the run's settings (see :class:`DQNConfig`).
        seed: seeds the network, the exploration, the replay sampling and the environment.
        progress: optional progress reporter (one bar over the environment steps).
    """
    return run_training("dqn", _train, config, seed, progress)


def _train(config: DQNConfig, seed: int, bar) -> TrainResult:
    t0 = time.perf_counter()
    rc = config.robust
    # --- setup: networks, optimiser, buffer, the robust guide, seeded randomness -------------
    q_policy = make_policy(config, seed)
    grid, n_actions = q_policy.grid, q_policy.action.size
    q_net = q_policy.net
    target_net = q_policy.clone().net.eval()
    optimizer = torch.optim.Adam(q_net.parameters(), lr=config.learning_rate)
    buffer = ReplayBuffer(config.buffer_size, grid.n)
    guide = CertificateGuide(q_policy, rc)
    rng = np.random.default_rng(seed)
    world = Collector(config.env_id, grid, buffer, seed, rng)
    repeat_left, action = 0, 0
    history: list[TrainLog] = []
    last = {"nominal": float("nan"), "surrogate": 0.0, "pairs": 0, "updates": 0}
    selection = BestWeights(q_policy, config, q=q_net)
    batch_states = None

    for step in range(config.steps):
        # --- act: epsilon-greedy on the Q values of the current cell ------------------------
        epsilon = linear_schedule(
            config.epsilon_start,
            config.epsilon_end,
            int(config.exploration_fraction * config.steps),
            step,
        )
        if repeat_left > 0:  # an exploratory action still running
            repeat_left -= 1
        elif rng.random() < epsilon:
            # Temporally extended epsilon-greedy: hold the random action for 1..N steps.
            action = int(rng.integers(n_actions))
            repeat_left = int(rng.integers(config.exploration_repeat))
        else:
            with torch.no_grad():
                action = int(q_net(torch.from_numpy(world.feats)[None]).argmax(dim=1)[0])
        if world.step(action):
            repeat_left = 0

        # --- learn: TD loss (+ robust surrogate) on replayed batches ----------------------
        if step >= config.learning_starts and step % config.train_frequency == 0:
            rnd = ReplayRound.draw(buffer, guide, config, step, rng)
            batch_states = rnd.states  # (G * B, n)
            for j in range(config.gradient_steps):
                batch = rnd.batch(buffer, j, config.batch_size)
                pairs = rnd.pair_block(j, last)
                pair_x, pair_a = (None, None) if pairs is None else (pairs.x, pairs.state_actions)
                loss, nominal, surrogate = dqn_loss(
                    q_net, target_net, batch, config, q_policy.action, pair_x, pair_a
                )
                optimizer.zero_grad()
                loss.backward()
                if config.max_grad_norm is not None:
                    torch.nn.utils.clip_grad_norm_(q_net.parameters(), config.max_grad_norm)
                optimizer.step()
                last["updates"] += 1
            last["nominal"] = float(nominal.detach())
            last["surrogate"] = float(surrogate.detach()) if surrogate is not None else 0.0

        # --- sync the target network -------------------------------------------------------
        if step % config.target_update == 0:
            target_net.load_state_dict(q_net.state_dict())

        # --- log: exact certificates (and Eq. 6) on the last batch --------------------------
        if (step + 1) % config.log_every == 0 or step + 1 == config.steps:
            recent = None if batch_states is None else batch_states[-config.batch_size :]
            history.append(log_row(step + 1, world.returns, last, recent, guide, rc, epsilon))
            note(bar, history[-1].news())

        # --- select: keep the weights that do best on held-out validation episodes ---------
        if config.eval_every and (step + 1) % config.eval_every == 0:
            selection.check(step + 1)
        bar.advance(1)

    world.close()
    selected = selection.finish()
    return TrainResult(
        policy=export_policy(q_policy, config),
        algo="dqn",
        seed=seed,
        steps=config.steps,
        history=tuple(history),
        seconds=time.perf_counter() - t0,
        selected_step=selected,
        validation=tuple(selection.scores),
        state_std=buffer.stats.std(),
        state_count=buffer.stats.count,
    )
