"""The episode runner: seeded episodes in lockstep, one batched attack call per time step.

Episodes go through an executor (:mod:`sarob_audit.backends`) in blocks of consecutive seeds;
by default one block holds every episode of a run.

Episode ``i`` of a run is reset with ``seed + i``, for the clean run and every attacked run alike,
so differences between rows are the attack's doing. All episodes advance together: at each time
step the observations of the episodes still running form one ``(B, n)`` batch, the attack
perturbs the whole batch at once (one PGD call for all of them), and the policy acts on the
perturbed batch with its true forward pass.

Per step the runner records the clean action ``pi(s)`` next to the attacked one ``pi(s~)``, the
perturbation size ``||s~ - s||`` in the threat model's norm, and hands the step to the
consistency check.

An environment without a time limit could run forever, so the runner stops every episode after
:data:`MAX_EPISODE_STEPS` steps. Such an episode is **capped**: its return is partial (it never
terminated nor hit the environment's own time limit). Capped episodes are counted per row and
flagged in every output, since their returns are not comparable with complete episodes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from sarob_audit.attacks.interface import Attack, AttackContext, Perturbed
from sarob_audit.backends import Executor, LocalExecutor
from sarob_audit.envs.rollout import to_env_action
from sarob_audit.errors import ConfigError
from sarob_audit.progress import Bar, Progress

if TYPE_CHECKING:
    from sarob_audit.attacks.consistency import ConsistencyCheck

#: Hard stop for environments without a time limit (episodes cut here are flagged as capped).
MAX_EPISODE_STEPS = 100_000


@dataclass(frozen=True)
class EpisodeStats:
    """What one run of seeded episodes produced."""

    returns: np.ndarray
    """Accumulated reward of each episode ``(E,)``."""
    lengths: np.ndarray
    """Steps of each episode ``(E,)``."""
    changed: np.ndarray
    """Steps whose attacked action differs from the clean action, per episode ``(E,)``."""
    norm_sum: float
    """Sum over all steps of the perturbation size."""
    norm_max: float
    """Largest perturbation size of any step."""
    exact_steps: int
    """Steps whose perturbation came from a complete enumeration (cell attack)."""
    enumerated_steps: int
    """Steps the attack reported exactness for (0 for attacks that do not)."""
    capped: np.ndarray | None = None
    """Episodes cut by :data:`MAX_EPISODE_STEPS` before they ended ``(E,)`` bool (None: none)."""

    @staticmethod
    def join(parts: list[EpisodeStats]) -> EpisodeStats:
        """The blocks of one run, in order, as one (sums in block order)."""
        if len(parts) == 1:
            return parts[0]
        norm_sum = 0.0
        for p in parts:
            norm_sum += p.norm_sum
        return EpisodeStats(
            np.concatenate([p.returns for p in parts]),
            np.concatenate([p.lengths for p in parts]),
            np.concatenate([p.changed for p in parts]),
            norm_sum,
            max(p.norm_max for p in parts),
            sum(p.exact_steps for p in parts),
            sum(p.enumerated_steps for p in parts),
            np.concatenate([p.capped for p in parts]),
        )

    @property
    def capped_episodes(self) -> int:
        """How many episodes the step cap cut (their returns are partial)."""
        return 0 if self.capped is None else int(np.sum(self.capped))

    @property
    def steps(self) -> int:
        return int(self.lengths.sum())

    @property
    def action_change_rate(self) -> float:
        return float(self.changed.sum() / self.steps) if self.steps else 0.0

    @property
    def mean_norm(self) -> float:
        return self.norm_sum / self.steps if self.steps else 0.0


def env_factory(policy, env: str | Callable[[], Any] | None = None) -> Callable[[], Any]:
    """A zero-argument function making one environment of ``policy`` (or of ``env``)."""
    if callable(env):
        return env
    env_id = env or policy.env_id
    if not env_id:
        raise ConfigError("this model names no environment: pass an environment id to attack it in")
    try:
        from sarob_audit.envs.defaults import make_env
    except ImportError:  # environments module without the project's registrations
        import gymnasium

        def make_env(name):
            return gymnasium.make(name)

    def make():
        try:
            return make_env(env_id)
        except Exception as exc:  # gymnasium raises several types for unknown ids
            if "sarob" in type(exc).__module__:
                raise
            raise ConfigError(f"cannot make environment {env_id!r}: {exc}") from None

    return make


def run_episodes(
    ctx: AttackContext,
    envs: list,
    seeds: list[int],
    attack: Attack | None,
    rng: np.random.Generator,
    *,
    check: ConsistencyCheck | None = None,
    progress: Progress,
    description: str,
    executor: Executor | None = None,
    block: int | None = None,
) -> EpisodeStats:
    """Run ``len(seeds)`` episodes on ``envs`` (one env per episode), in blocks run in lockstep.

    ``attack=None`` is the clean run. ``check`` is the consistency check: every block calls a
    fresh copy of it on each attacked step batch, and the copies are merged into ``check`` in
    block order, so it counts the same whether the blocks ran here or elsewhere.

    The episodes go to ``executor`` in blocks of ``block`` consecutive seeds (default: one block
    of all of them, which is the lockstep run the paper's tables were measured with). A block
    draws its randomness from its own stream: the whole of ``rng`` when there is one block, else
    child ``k`` of ``rng`` (``rng.spawn``) for block ``k``, so a block's result depends only on
    its seeds and its place. Different block sizes batch the attack's random draws differently,
    so they give different (equally valid) samples.
    """
    e = len(seeds)
    block = e if block is None else int(block)
    if block < 1:
        raise ConfigError(f"block must be a positive number of episodes, got {block}")
    starts = list(range(0, e, block))
    rngs = [rng] if len(starts) == 1 else rng.spawn(len(starts))
    units = [
        EpisodeBlock(tuple(range(a, min(a + block, e))), tuple(seeds[a : a + block]), r)
        for a, r in zip(starts, rngs)
    ]
    executor = executor or LocalExecutor()
    with progress.task(description, total=e) as bar:
        here = isinstance(executor, LocalExecutor)  # episodes advance the bar as they end
        job = EpisodeJob(ctx, envs, attack, check, bar if here else None)
        parts = executor.map(
            episode_block,
            units,
            shared=job,
            bar=None if here else bar,
            sizes=[len(u.seeds) for u in units],
        )
    if check is not None:  # each block checked its own steps, wherever it ran
        for _, block_check in parts:
            check.merge(block_check)
    return EpisodeStats.join([stats for stats, _ in parts])


@dataclass(frozen=True)
class EpisodeJob:
    """What every block of episodes of one run shares."""

    ctx: AttackContext
    """The policy, the threat model and the action table."""
    envs: list
    """One environment per episode of the run (block positions index it)."""
    attack: Attack | None
    """The attack (``None`` for the clean run)."""
    check: ConsistencyCheck | None
    """The run's consistency check; each block counts in a fresh copy (see :func:`episode_block`)."""
    bar: Bar | None = None
    """Advanced as episodes end, where the blocks run in this process."""


@dataclass(frozen=True)
class EpisodeBlock:
    """One unit of work: consecutive episodes of a run and the randomness they draw from."""

    positions: tuple[int, ...]
    """Episode numbers in the run (which of ``envs`` they use)."""
    seeds: tuple[int, ...]
    """Reset seed of each."""
    rng: np.random.Generator
    """The block's random stream (the attack's noise, restarts)."""


def episode_block(
    job: EpisodeJob, unit: EpisodeBlock
) -> tuple[EpisodeStats, ConsistencyCheck | None]:
    """The episodes of one block, in lockstep: one batched attack call per time step.

    Returns the block's statistics and its own consistency check (``None`` without one), which
    the caller merges into the run's: a block that ran in another process cannot add to it.
    """
    ctx, attack = job.ctx, job.attack
    check = None if job.check is None else job.check.fresh()
    policy, ball, spec = ctx.policy, ctx.ball, ctx.policy.action.with_tau(ctx.threat.tau)
    envs = [job.envs[p] for p in unit.positions]
    e = len(envs)
    obs = np.stack(
        [
            np.asarray(env.reset(seed=int(sd))[0], dtype=np.float64)
            for env, sd in zip(envs, unit.seeds)
        ]
    )
    returns, lengths, changed = (
        np.zeros(e),
        np.zeros(e, dtype=np.int64),
        np.zeros(e, dtype=np.int64),
    )
    active = np.ones(e, dtype=bool)
    norm_sum, norm_max, exact_steps, enumerated = 0.0, 0.0, 0, 0
    for _ in range(MAX_EPISODE_STEPS):  # read at call time, so a test can lower the cap
        live = np.flatnonzero(active)
        if not len(live):
            break
        s = obs[live]  # (B, n)
        clean = ctx.actions(s)
        pert = Perturbed(s) if attack is None else attack.perturb(s, clean, unit.rng)
        s_adv = np.asarray(pert.states, dtype=np.float64)
        acted = clean if attack is None else ctx.actions(s_adv)
        size = ball.size(s_adv - s)
        if check is not None and attack is not None:
            check(s, s_adv, clean, acted)
        changed[live] += spec.differs(acted, clean)
        norm_sum += float(size.sum())
        norm_max = max(norm_max, float(size.max(initial=0.0)))
        if pert.exact is not None:
            exact_steps += int(np.sum(pert.exact))
            enumerated += len(live)
        for j, i in enumerate(live):
            nxt, reward, terminated, truncated, _ = envs[i].step(to_env_action(policy, acted[j]))
            returns[i] += float(reward)
            lengths[i] += 1
            obs[i] = np.asarray(nxt, dtype=np.float64)
            if terminated or truncated:
                active[i] = False
                if job.bar is not None:
                    job.bar.advance(1)
    capped = active.copy()  # still running when the cap stopped the loop
    if capped.any() and job.bar is not None:
        job.bar.advance(int(capped.sum()))
    stats = EpisodeStats(
        returns, lengths, changed, norm_sum, norm_max, exact_steps, enumerated, capped
    )
    return stats, check
