"""Seeded greedy rollouts that record every state a policy acted on.

Certificates are most informative on the states a policy actually visits. :func:`collect_states`
runs a policy greedily (its own actions, no exploration noise) for a number of episodes and
returns those states in order, with each episode's return and length.

Episode ``i`` is reset with seed ``seed + i`` and then runs without further randomness from this
module, so the same ``(policy, env_id, episodes, seed)`` always gives the same
:class:`Rollout`. Blocks of seeded episodes go through an executor
(:mod:`sarob_audit.backends`); inside a block, episodes run one after another in a plain loop
rather than in a vector env:
that keeps the bookkeeping exact (a vector env's autoreset ignores the action sent right after
an episode ends, which is easy to misattribute).

>>> import numpy as np
>>> from sarob_audit.core.grid import Grid
>>> from sarob_audit.core.policy import ActionSpec
>>> class Right:  # always push right
...     grid = Grid([-1.2, -0.07], [0.6, 0.07], [0.05, 0.005])
...     action = ActionSpec.discrete(3)
...     def act(self, states):
...         return np.full(len(states), 2)
>>> r = collect_states(Right(), "MountainCar-v0", episodes=2, seed=0, max_steps=10)
>>> r.states.shape, r.lengths.tolist(), r.returns.tolist()
((20, 2), [10, 10], [-10.0, -10.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import numpy as np

from sarob_audit.backends import Executor, LocalExecutor
from sarob_audit.core.policy import Policy, observation_of
from sarob_audit.envs.defaults import make_env
from sarob_audit.errors import ConfigError


@dataclass(frozen=True, eq=False)
class Rollout:
    """The states, returns and lengths of seeded greedy episodes (arrays are read-only)."""

    states: np.ndarray
    """``(T, *obs_shape)`` float64 (``(T, n)`` for vectors): every observation the policy acted on, in order, episode by episode.
    The final observation of an episode (after its last action) is not included."""
    episode: np.ndarray
    """``(T,)`` int64: the episode number ``0 .. episodes - 1`` of each row of ``states``."""
    returns: np.ndarray
    """``(episodes,)`` float64: undiscounted sum of rewards of each episode."""
    lengths: np.ndarray
    """``(episodes,)`` int64: number of actions taken in each episode."""
    seeds: tuple[int, ...]
    """Reset seed of each episode: episode ``i`` used ``seed + i``."""

    @property
    def n_episodes(self) -> int:
        """Number of episodes."""
        return len(self.seeds)

    @property
    def mean_return(self) -> float:
        """Mean return over episodes."""
        return float(self.returns.mean())

    @property
    def std_return(self) -> float:
        """Standard deviation (``ddof=0``) of the returns over episodes."""
        return float(self.returns.std())

    def episode_states(self, i: int) -> np.ndarray:
        """``(lengths[i], n)`` states of episode ``i``."""
        return self.states[self.episode == i]


def collect_states(
    policy: Policy,
    env_id: str,
    *,
    episodes: int,
    seed: int,
    max_steps: int | None = None,
    table=None,
    strategy="auto",
    executor: Executor | None = None,
    block: int | None = None,
) -> Rollout:
    """Run ``policy`` greedily in ``make_env(env_id)`` and record what it saw.

    Args:
        policy: Anything with ``grid``, ``action`` and ``act((B, n)) -> (B,) | (B, m)``.
        env_id: A gymnasium id (see :func:`sarob_audit.envs.make_env`).
        episodes: Number of episodes, at least 1.
        seed: Episode ``i`` is reset with ``seed + i``.
        max_steps: Optional cap on actions per episode, on top of the env's own time limit.
        table: The run's action table if it already has one (see
            :func:`sarob_audit.certify.certificate.action_table`); reused, not swept again.
        strategy: Otherwise the certification strategy that decides whether to sweep one.
        executor: Where blocks of episodes run (default: this process, in order).
        block: Episodes per block (default: all of them in one block, on one environment).
            A block's episodes depend only on their seeds, so any block size gives the same
            :class:`Rollout`.

    Returns:
        The :class:`Rollout`; it is the same for the same arguments.

    Raises:
        ConfigError: On bad counts, an unknown env, or a policy whose state dimension or
            action kind does not match the environment.
    """
    _check_counts(episodes, max_steps)
    block = episodes if block is None else int(block)
    if block < 1:
        raise ConfigError(f"block must be a positive number of episodes, got {block}")
    env = make_env(env_id)
    try:
        _check_compatible(policy, env, env_id)
    finally:
        env.close()
    job = RolloutJob(policy, _table_for(policy, table, strategy), env_id, max_steps)
    seeds = [seed + i for i in range(episodes)]
    units = [tuple(seeds[a : a + block]) for a in range(0, episodes, block)]
    executor = executor or LocalExecutor()
    runs = [run for part in executor.map(rollout_block, units, shared=job) for run in part]
    obs = observation_of(policy).obs_shape
    states = [np.asarray(s, dtype=np.float64).reshape(-1, *obs) for s, _ in runs]
    lengths = np.array([len(s) for s in states], dtype=np.int64)
    return Rollout(
        states=_frozen(np.concatenate(states, axis=0)),
        episode=_frozen(np.repeat(np.arange(episodes, dtype=np.int64), lengths)),
        returns=_frozen(np.array([r for _, r in runs], dtype=np.float64)),
        lengths=_frozen(lengths),
        seeds=tuple(seeds),
    )


@dataclass(frozen=True)
class RolloutJob:
    """What every block of greedy episodes shares."""

    policy: Policy
    """The policy acting."""
    table: object
    """Its action table (the run's actions come from it), or ``None`` to act with ``act``."""
    env_id: str
    """The environment, made once per block."""
    max_steps: int | None
    """Optional cap on actions per episode."""


def rollout_block(job: RolloutJob, seeds: tuple[int, ...]) -> list[tuple[list[np.ndarray], float]]:
    """The episodes reset with ``seeds``, one after another on one fresh environment.

    Each episode's result depends only on its seed (``reset(seed=...)`` restarts the
    environment's randomness), so blocks may run anywhere in any order.
    """
    act = _acting(job.policy, job.table)
    env = make_env(job.env_id)
    try:
        return [_run_episode(act, job.policy, env, sd, job.max_steps) for sd in seeds]
    finally:
        env.close()


def _table_for(policy: Policy, table, strategy):
    """The action table episodes act with: ``table``, a sweep under ``strategy``, or ``None``.

    An abstraction-layer policy acts by a lookup in its action table whenever the run has one,
    as attack episodes do; otherwise by ``act``. (A network evaluated on one row and on a batch
    may differ in the last bits of a continuous action, and a trajectory can carry that
    difference on.)
    """
    from sarob_audit.core.policy import AbstractPolicy

    if not isinstance(policy, AbstractPolicy):
        return None
    from sarob_audit.certify.certificate import action_table

    return action_table(policy, strategy, table)


def _acting(policy: Policy, table):
    """``states -> actions`` as attack episodes compute them, so both see the same trajectories."""
    if table is None:
        return policy.act
    grid = policy.grid
    return lambda states: table.lookup(grid.cell_index(grid.check_states(states)))


def _run_episode(
    act, policy: Policy, env: gymnasium.Env, seed: int, max_steps: int | None
) -> tuple[list[np.ndarray], float]:
    """One greedy episode: the observations acted on and the return."""
    obs, _ = env.reset(seed=seed)
    seen: list[np.ndarray] = []
    total = 0.0
    done = False
    while not done and (max_steps is None or len(seen) < max_steps):
        state = np.asarray(obs, dtype=np.float64)  # (*obs_shape,)
        seen.append(state)
        action = act(state[None])[0]  # scalar or (m,)
        obs, reward, terminated, truncated, _ = env.step(to_env_action(policy, action))
        total += float(reward)
        done = terminated or truncated
    return seen, total


def to_env_action(policy: Policy, action: np.ndarray):
    """A policy action in the form ``env.step`` expects: an int, or float32 like every
    continuous action space here (so episodes run by any command see the same rewards)."""
    if policy.action.is_discrete:
        return int(action)
    return np.asarray(action, dtype=np.float32)


def _check_counts(episodes: int, max_steps: int | None) -> None:
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"episodes must be a positive integer, got {episodes!r}")
    if max_steps is not None and (
        isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1
    ):
        raise ConfigError(f"max_steps must be a positive integer or None, got {max_steps!r}")


def _check_compatible(policy: Policy, env: gymnasium.Env, env_id: str) -> None:
    obs_shape = env.observation_space.shape
    want = observation_of(policy).obs_shape
    if obs_shape is None or tuple(obs_shape) != want:
        expects = f"{want[0]}-D states" if len(want) == 1 else f"observations shaped {want}"
        raise ConfigError(
            f"the policy expects {expects} but {env_id!r} observes shape "
            f"{obs_shape}: use a policy trained on {env_id!r}"
        )
    discrete_env = isinstance(env.action_space, gymnasium.spaces.Discrete)
    if discrete_env != policy.action.is_discrete:
        kind = "discrete" if policy.action.is_discrete else "continuous"
        raise ConfigError(
            f"the policy has {kind} actions but {env_id!r} has action space "
            f"{env.action_space}: use a policy trained on {env_id!r}"
        )


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr
