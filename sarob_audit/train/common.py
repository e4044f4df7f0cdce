"""What the trainers share: the result type, log rows, seeding and thread control.

Each algorithm lives in its own module (``dqn.py``, ...) and reads top to bottom; only the
small pieces that would otherwise be repeated verbatim live here.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass

import gymnasium
import numpy as np
import torch

from sarob_audit.core.policy import AbstractPolicy, ActionSpec
from sarob_audit.envs.defaults import make_env
from sarob_audit.errors import ConfigError


@dataclass(frozen=True)
class TrainLog:
    """One row of a training log, written every ``log_every`` environment steps."""

    step: int
    """Environment steps taken so far."""
    episodes: int
    """Episodes finished so far."""
    recent_return: float
    """Mean return of the last (up to) 10 finished episodes; NaN before the first one."""
    loss_nominal: float
    """The algorithm's own loss on the last update (for DQN the TD loss)."""
    loss_surrogate: float
    """The differentiable robust surrogate on the last update (0 when ``k = 1``)."""
    eq6: float
    """The paper's Eq. 6, ``m / sum eps_bar(s_i)``, on the last batch (logged, not trained)."""
    median_certificate: float
    """Median exact certificate ``eps_bar`` over the last batch (where the grid does not
    sweep: the median lower bound over a few of its states, see
    :meth:`~sarob_audit.train.robust.CertificateGuide.certificates`)."""
    below_target: float
    """Share of the last batch whose certificate was below the target radius."""
    robust_pairs: float
    """Mean number of (state, differing cell) pairs per update since the previous row."""
    exploration: float
    """Exploration level at this step (epsilon for DQN, noise scale for others)."""

    def news(self) -> str:
        """The row in a few words, for the progress bar: recent return, certificate."""
        words = (
            [f"recent return {self.recent_return:.4g}"]
            if self.recent_return == self.recent_return
            else []
        )
        if self.median_certificate == self.median_certificate:
            words.append(f"median certificate {self.median_certificate:.3g}")
        return ", ".join(words) or "no episode finished yet"

    def to_dict(self) -> dict:
        return {k: _json_float(v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class TrainResult:
    """A trained policy and how its training went."""

    policy: AbstractPolicy
    """The trained abstract policy (for DQN its network outputs Q values)."""
    algo: str
    """Algorithm name, for example ``"dqn"``."""
    seed: int
    """The seed the run was started with."""
    steps: int
    """Environment steps taken."""
    history: tuple[TrainLog, ...]
    """Log rows in step order."""
    seconds: float
    """Wall time of the run."""
    selected_step: int = 0
    """The step whose weights were returned (the last step unless validation picked another)."""
    validation: tuple[tuple[int, float], ...] = ()
    """(step, mean validation return) of each validation check, if any."""
    state_std: tuple[float, ...] | None = None
    """Per-dimension std of every state the training episodes visited (exploration included);
    recorded in the checkpoint, it is what ``--weights std`` measures in."""
    state_count: int = 0
    """How many states ``state_std`` summarises."""

    @property
    def final(self) -> dict:
        """The last log row as a JSON-safe dict (empty when nothing was logged)."""
        return self.history[-1].to_dict() if self.history else {}


class StateStats:
    """Running per-dimension mean and std of states (float64 sums; Chan et al.'s merge)."""

    def __init__(self, n: int) -> None:
        self.count = 0
        self.mean = np.zeros(n)
        self.m2 = np.zeros(n)

    def add(self, states) -> None:
        """Add one state ``(n,)`` or a block ``(B, n)``."""
        x = np.atleast_2d(np.asarray(states, dtype=np.float64))
        k = len(x)
        if k == 0:
            return
        mean = x.mean(axis=0)
        m2 = ((x - mean) ** 2).sum(axis=0)
        total = self.count + k
        delta = mean - self.mean
        self.m2 = self.m2 + m2 + delta**2 * self.count * k / total
        self.mean = self.mean + delta * k / total
        self.count = total

    def std(self) -> tuple[float, ...] | None:
        """Population std per dimension (``None`` before any state)."""
        if self.count == 0:
            return None
        return tuple(float(v) for v in np.sqrt(self.m2 / self.count))


def _json_float(v):
    if isinstance(v, float) and not math.isfinite(v):
        return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
    return v


def run_training(name: str, loop, config, seed: int, progress) -> TrainResult:
    """Validate ``config`` (and its exploring starts, before any step), then run
    ``loop(config, seed, bar)`` on the run's torch threads under one progress bar over its
    environment steps: the frame every trainer's ``train`` shares."""
    from sarob_audit.progress import null_progress

    config = config.validate()
    if getattr(config, "exploring_starts", 0):
        check_exploring_starts(config.env_id)
    progress = progress or null_progress()
    with (
        torch_threads(config.threads),
        progress.task(f"training {name}", total=config.steps) as bar,
    ):
        return loop(config, seed, bar)


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run with ``n`` torch threads, then restore the previous setting.

    Small MLPs train fastest on one thread; more threads mostly add contention.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(max(1, int(n)))
    try:
        yield
    finally:
        torch.set_num_threads(before)


@contextlib.contextmanager
def frozen(*modules: torch.nn.Module | None) -> Iterator[None]:
    """Backward passes inside skip the parameter gradients of ``modules``; gradients still flow
    through them to their inputs.

    The actor's loss runs through the critics, whose own gradients from it were computed and
    then dropped (the critic's optimizer clears them before its next step): freezing them skips
    that work and changes no update.
    """
    params = [p for m in modules if m is not None for p in m.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def observe(grid, obs) -> tuple[np.ndarray, np.ndarray]:
    """The cell ``(n,)`` of one observation and the layer features ``(2n,)`` the network sees."""
    cell = grid.cell_index(obs)[0]
    return cell, grid.features(cell[None])[0]


def observe_raw(grid, obs) -> tuple[np.ndarray, np.ndarray]:
    """The cell ``(n,)`` of one observation and the raw observation ``(n,)`` that a network
    without an abstraction layer sees."""
    return grid.cell_index(obs)[0], np.asarray(obs, dtype=np.float32)


def linear_schedule(start: float, end: float, duration: int, t: int) -> float:
    """``start`` moving linearly to ``end`` over ``duration`` steps, then ``end``."""
    if duration <= 0:
        return end
    return start + (end - start) * min(1.0, t / duration)


def recent_mean(returns: list[float], last: int = 10) -> float:
    return float(np.mean(returns[-last:])) if returns else float("nan")


class InputNormalizer(torch.nn.Module):
    """``(x - shift) / scale`` per layer feature: maps each grid dimension to about [-1, 1].

    The abstraction layer emits raw interval bounds, whose scales differ wildly between
    dimensions (Mountain Car: position ~1, velocity ~0.07). Training sees normalised inputs;
    :func:`fold_normalizer` then folds the map into the first linear layer, so checkpoints hold
    a plain MLP computing the same function.
    """

    def __init__(self, shift: torch.Tensor, scale: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("shift", shift)
        self.register_buffer("scale", scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.shift) / self.scale


def feature_scaling(grid) -> tuple[np.ndarray, np.ndarray]:
    """Shift and scale ``(2n,)`` that map each layer feature of ``grid`` to about [-1, 1]."""
    centre = (grid.low_array + grid.high_array) / 2
    half = (grid.high_array - grid.low_array) / 2
    return np.concatenate([centre, centre]), np.concatenate([half, half])


def normalized_mlp(
    grid, sizes, activation: str, seed: int, extra=None, *, raw: bool = False
) -> torch.nn.Sequential:
    """An MLP over the layer's ``2n`` features, preceded by an :class:`InputNormalizer`.

    ``extra`` optionally appends ``(shift, scale)`` for further inputs after the features (a
    critic's action inputs, for example). ``raw`` reads the ``n`` raw observations instead of
    the layer's features, normalised by the same grid box.
    """
    from sarob_audit.core.policy import build_network, mlp_arch

    shift, scale = feature_scaling(grid)
    if raw:
        shift, scale = shift[: grid.n], scale[: grid.n]
    if extra is not None:
        shift = np.concatenate([shift, np.asarray(extra[0], dtype=np.float64)])
        scale = np.concatenate([scale, np.asarray(extra[1], dtype=np.float64)])
    norm = InputNormalizer(
        torch.as_tensor(shift, dtype=torch.float32), torch.as_tensor(scale, dtype=torch.float32)
    )
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = build_network(mlp_arch(sizes, activation))
    return torch.nn.Sequential(norm, *net)


def fold_normalizer(net: torch.nn.Sequential, arch: dict) -> torch.nn.Sequential:
    """The plain MLP of ``arch`` equal to ``net`` (normaliser folded into the first layer).

    ``W ((x - shift) / scale) + b = (W / scale) x + (b - (W / scale) shift)``.
    """
    from sarob_audit.core.policy import build_network

    norm, first = net[0], net[1]
    plain = build_network(arch)
    with torch.no_grad():
        w = first.weight.double() / norm.scale.double()  # (h, 2n)
        b = first.bias.double() - w @ norm.shift.double()
        state = {k: v.clone() for k, v in torch.nn.Sequential(*list(net)[1:]).state_dict().items()}
        state["0.weight"], state["0.bias"] = w.float(), b.float()
    plain.load_state_dict(state)
    return plain.eval()


def validation_return(policy, config) -> float:
    """Mean greedy return over a config's validation episodes (``eval_episodes`` episodes from
    ``eval_seed``, seeds disjoint from the usual evaluation seeds); whole games for an image
    policy."""
    from sarob_audit.core.policy import is_image
    from sarob_audit.envs.rollout import collect_states

    if is_image(policy):
        from sarob_audit.train.dqn_image import greedy_games

        returns, _ = greedy_games(policy, config.env_id, config.eval_episodes, config.eval_seed)
        return float(np.mean(returns))

    roll = collect_states(
        policy, config.env_id, episodes=config.eval_episodes, seed=config.eval_seed
    )
    return roll.mean_return


class BestWeights:
    """Validation-based weight selection, as every trainer does it.

    Each :meth:`check` runs the config's validation episodes (:func:`validation_return`) and
    keeps a copy of the ``parts`` (modules, or parameter tensors) when they score best so far;
    :meth:`finish` puts that copy back if it still beats the final weights.

    Args:
        policy: the policy being trained, which the validation episodes run.
        config: a trainer config (``env_id``, ``eval_episodes``, ``eval_seed``, ``steps``).
        parts: what to copy and restore, by name; ``None`` entries are skipped.
    """

    def __init__(self, policy, config, **parts) -> None:
        self.policy, self.config = policy, config
        self.parts = {name: part for name, part in parts.items() if part is not None}
        self.scores: list[tuple[int, float]] = []
        self._best: tuple[int, float, dict] | None = None  # (step, score, copies)

    def check(self, step: int) -> None:
        """Validate the current weights after ``step`` environment steps."""
        score = validation_return(self.policy, self.config)
        self.scores.append((step, score))
        if self._best is None or score > self._best[1]:
            copies = {name: _copy_state(part) for name, part in self.parts.items()}
            self._best = (step, score, copies)

    def finish(self) -> int:
        """Restore the best checked weights if they beat the final ones; returns the step whose
        weights the run keeps (``config.steps`` when the final weights stay)."""
        if self._best is None or not self._best[1] > validation_return(self.policy, self.config):
            return self.config.steps
        step, _, copies = self._best
        for name, state in copies.items():
            _load_state(self.parts[name], state)
        return step


def _copy_state(part):
    if isinstance(part, torch.nn.Module):
        return copy.deepcopy(part.state_dict())
    return part.detach().clone()


def _load_state(part, state) -> None:
    if isinstance(part, torch.nn.Module):
        part.load_state_dict(state)
    else:
        with torch.no_grad():
            part.copy_(state)


def log_row(step, returns, last, batch_states, guide, rc, exploration: float) -> TrainLog:
    """One training log row; resets the per-row counters in ``last``.

    Exact certificates of ``batch_states`` (the last batch; ``None`` before learning starts)
    give Eq. 6 and the median certificate, so the log shows Eq. 6 beside the surrogate that is
    trained (``last["surrogate"]``). ``exploration`` is the algorithm's exploration figure.
    """
    from sarob_audit.train.robust import eq6_loss

    eq6 = median = below = float("nan")
    if batch_states is not None:
        radii = guide.certificates(batch_states)
        eq6, median = eq6_loss(radii), float(np.median(radii))
        below = float(np.mean(radii < rc.target_radius))
    pairs = last["pairs"] / max(1, last["updates"])
    last["pairs"] = last["updates"] = 0
    return TrainLog(
        step=step,
        episodes=len(returns),
        recent_return=recent_mean(returns),
        loss_nominal=last["nominal"],
        loss_surrogate=last["surrogate"],
        eq6=eq6,
        median_certificate=median,
        below_target=below,
        robust_pairs=pairs,
        exploration=exploration,
    )


@dataclass(frozen=True)
class ReplayRound:
    """One round of an off-policy trainer: ``gradient_steps`` replayed batches of
    ``batch_size`` rows and, while the robust term is on, each batch's neighbour pairs."""

    idx: np.ndarray
    """Buffer rows of the round ``(G * B,)``, batch ``j`` holding ``idx[j B : (j + 1) B]``."""
    states: np.ndarray
    """Their raw states ``(G * B, n)`` (the last batch's are logged with certificates)."""
    pairs: list | None
    """Per batch its :class:`~sarob_audit.train.robust.PairBlock` (``None`` for a batch that
    updates no actor), or ``None`` while the term is off."""

    @classmethod
    def draw(
        cls, buffer, guide, config, step: int, rng: np.random.Generator, due=None
    ) -> ReplayRound:
        """Sample the round with ``rng``; one neighbour search for all of it, on one table.

        ``due`` (one flag per batch; default all) marks the batches whose update reaches the
        actor: only they get pairs (TD3's delayed actor updates skip the others).
        """
        b, rounds = config.batch_size, config.gradient_steps
        idx = buffer.sample(b * rounds, rng)  # (G * B,)
        states = buffer.states[idx]
        radius = config.robust.radius_at(step / config.steps)  # 0 until the term switches on
        pairs = None
        due = [True] * rounds if due is None else [bool(d) for d in due]
        if radius > 0 and any(due):
            searched = config.robust.searched(b)  # the first rows of each due batch
            keep = (np.repeat(due, b) & (np.arange(b * rounds) % b < searched))[: len(idx)]
            found = guide.round_blocks(states[keep], buffer.cells[idx][keep], radius, searched)
            found = iter(found)
            pairs = [next(found) if d else None for d in due]
        return cls(idx, states, pairs)

    def batch(self, buffer, j: int, size: int):
        """Batch ``j`` of the round (``size`` rows)."""
        return buffer.batch(self.idx[j * size : (j + 1) * size])

    def pair_block(self, j: int, last: dict):
        """Batch ``j``'s pairs (``None`` while the robust term is off), counted into ``last``."""
        if self.pairs is None or self.pairs[j] is None:
            return None
        block = self.pairs[j]
        last["pairs"] += len(block)
        return block


class ReplayBuffer:
    """A circular buffer of transitions; states are kept raw and as layer features.

    ``action_size=None`` stores one integer action per transition (discrete actions), a number
    ``m`` stores ``(m,)`` float32 actions (continuous).
    """

    def __init__(
        self, capacity: int, n: int, action_size: int | None = None, width: int | None = None
    ) -> None:
        width = 2 * n if width is None else width  # what the networks read (raw: n)
        self.capacity, self.size, self.pos = capacity, 0, 0
        self.stats = StateStats(n)  # of every state ever added, not only those kept
        self.states = np.zeros((capacity, n), dtype=np.float64)
        self.cells = np.zeros((capacity, n), dtype=np.int64)
        self.feats = np.zeros((capacity, width), dtype=np.float32)
        self.next_feats = np.zeros((capacity, width), dtype=np.float32)
        if action_size is None:
            self.actions = np.zeros(capacity, dtype=np.int64)
        else:
            self.actions = np.zeros((capacity, action_size), dtype=np.float32)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.dones = np.zeros(capacity, dtype=np.float32)

    def add(self, state, cell, feats, action, reward, next_feats, terminated) -> None:
        i = self.pos
        self.stats.add(state)
        self.states[i], self.cells[i] = state, cell
        self.feats[i], self.next_feats[i] = feats, next_feats
        self.actions[i], self.rewards[i], self.dones[i] = action, reward, float(terminated)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator) -> np.ndarray:
        return rng.integers(0, self.size, size=batch)

    def batch(self, idx: np.ndarray) -> Batch:
        return Batch(
            x=torch.from_numpy(self.feats[idx]),
            actions=torch.from_numpy(self.actions[idx]),
            rewards=torch.from_numpy(self.rewards[idx]),
            dones=torch.from_numpy(self.dones[idx]),
            next_x=torch.from_numpy(self.next_feats[idx]),
        )


@dataclass(frozen=True)
class Batch:
    """Replayed transitions as tensors."""

    x: torch.Tensor
    """``(B, 2n)`` layer features of the states."""
    actions: torch.Tensor
    """``(B,)`` int64 discrete actions or ``(B, m)`` float32 continuous actions taken."""
    rewards: torch.Tensor
    """``(B,)`` rewards received."""
    dones: torch.Tensor
    """``(B,)`` 1.0 where the episode terminated (not merely truncated)."""
    next_x: torch.Tensor
    """``(B, 2n)`` layer features of the next states."""


def continuous_actions(env_id: str, algo: str, tau: float) -> ActionSpec:
    """The continuous action spec of ``env_id`` (its Box bounds, ``tau``); an environment with
    other actions is a :class:`ConfigError` that names ``algo`` and what to use instead."""
    env = make_env(env_id)
    try:
        space = env.action_space
        if not isinstance(space, gymnasium.spaces.Box):
            raise ConfigError(
                f"{algo} needs continuous (Box) actions but {env_id!r} has {space}: "
                "use --algo dqn or ppo"
            )
        low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    finally:
        env.close()
    return ActionSpec.continuous(low, high, tau)


class Collector:
    """The environment side of an off-policy trainer: the current state, the replay buffer its
    transitions go into and the returns of finished episodes.

    ``see`` gives what the networks read of an observation (:func:`observe`, or
    :func:`observe_raw` for a policy without a layer); ``exploring_starts`` is the share of
    later episodes that start anywhere in the observation box (:func:`reset_episode`).
    """

    def __init__(
        self, env_id: str, grid, buffer, seed: int, rng, *, see=observe, exploring_starts=0.0
    ):
        self.env, self.grid, self.buffer, self.see = make_env(env_id), grid, buffer, see
        self.rng, self.exploring_starts = rng, exploring_starts
        self.env.action_space.seed(seed)
        self.obs = self.env.reset(seed=seed)[0]
        self.cell, self.feats = see(grid, self.obs)  # (n,), (2n,) (or (n,) raw)
        self.returns: list[float] = []
        self.episode_return = 0.0

    def step(self, action) -> bool:
        """Take ``action``, store the transition and move on (to a new episode when this one
        ends); True when an episode ended."""
        next_obs, reward, terminated, truncated, _ = self.env.step(action)
        next_cell, next_feats = self.see(self.grid, next_obs)
        # Only a true termination stops bootstrapping; a time-limit truncation does not.
        self.buffer.add(self.obs, self.cell, self.feats, action, reward, next_feats, terminated)
        self.episode_return += float(reward)
        ended = terminated or truncated
        if ended:
            self.returns.append(self.episode_return)
            self.episode_return = 0.0
            next_obs = reset_episode(self.env, self.exploring_starts, self.rng)
            next_cell, next_feats = self.see(self.grid, next_obs)
        self.obs, self.cell, self.feats = next_obs, next_cell, next_feats
        return ended

    def close(self) -> None:
        self.env.close()


# --- exploring starts (DDPG, SAC) -------------------------------------------------------------
def reset_episode(env, exploring_starts: float, rng: np.random.Generator) -> np.ndarray:
    """The next training episode's first observation: with probability ``exploring_starts``
    an exploring start, else the environment's own reset (``rng`` is untouched at 0)."""
    if exploring_starts and rng.random() < exploring_starts:
        return exploring_start(env, rng)
    return env.reset()[0]


def check_exploring_starts(env_id: str) -> None:
    """Raise the :class:`ConfigError` of :func:`exploring_start` before training, not during."""
    env = make_env(env_id)
    try:
        exploring_start(env, np.random.default_rng(0))
    finally:
        env.close()


def exploring_start(env, rng: np.random.Generator) -> np.ndarray:
    """Reset ``env`` to a state drawn uniformly in its observation box.

    Raises:
        ConfigError: If the box is unbounded or the environment ignores the requested state.
    """
    low, high = env.observation_space.low, env.observation_space.high
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise ConfigError(
            f"exploring starts need a bounded observation space, got {env.observation_space}"
        )
    state = rng.uniform(low, high)
    obs, _ = env.reset(options={"state": state})
    if not np.allclose(obs, state):
        raise ConfigError(
            f"exploring starts need an environment whose reset(options={{'state': ...}}) starts "
            f"from that state; {env.spec.id if env.spec else env} does not"
        )
    return obs
