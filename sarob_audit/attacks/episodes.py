"""The episode runner: seeded episodes in lockstep, one batched attack call per time step.

Episodes go through an executor (:mod:`sarob_audit.backends`) in blocks of consecutive seeds,
the blocks of every row of a run in one map; by default one block holds every episode of a row.
Each episode draws its randomness from its own stream, so the block size never changes a result.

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

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from sarob_audit.attacks.interface import Attack, AttackContext, Perturbed
from sarob_audit.attacks.streams import RowStreams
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
    norm_sums: np.ndarray
    """Sum of the perturbation sizes over each episode's steps ``(E,)``, added in step order."""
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
        return EpisodeStats(
            np.concatenate([p.returns for p in parts]),
            np.concatenate([p.lengths for p in parts]),
            np.concatenate([p.changed for p in parts]),
            np.concatenate([p.norm_sums for p in parts]),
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
    def norm_sum(self) -> float:
        """Sum over all steps of the perturbation size (episode by episode, in their order)."""
        return float(np.sum(self.norm_sums))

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
    """Run ``len(seeds)`` episodes of one row (see :func:`run_rows`, which runs several)."""
    rows = [Row(attack, rng, check)]
    return run_rows(
        ctx, envs, seeds, rows, progress=progress, description=description,
        executor=executor, block=block,
    )[0].stats  # fmt: skip


@dataclass(frozen=True)
class Row:
    """One row of a run: the same seeded episodes under one attack."""

    attack: Attack | None
    """The attack (``None`` for the clean run)."""
    rng: np.random.Generator
    """The row's random stream; episode ``i`` draws from its child ``i`` (``rng.spawn``)."""
    check: ConsistencyCheck | None = None
    """The row's consistency check (``None``: unchecked); every block counts in a fresh copy."""


@dataclass(frozen=True)
class RowRun:
    """What one row's episodes gave."""

    stats: EpisodeStats
    """The episodes' statistics, in the order of the seeds."""
    seconds: float
    """Compute time of the row's blocks, summed (wherever they ran)."""


def run_rows(
    ctx: AttackContext,
    envs: list,
    seeds: list[int],
    rows: list[Row],
    *,
    progress: Progress,
    description: str,
    executor: Executor | None = None,
    block: int | None = None,
) -> list[RowRun]:
    """Run the seeded episodes of every row, as blocks of lockstep episodes in one executor map.

    Episode ``i`` of every row is reset with ``seeds[i]`` on ``envs[i]`` (one env per episode).
    The units of work are the blocks of every row together, so rows run side by side on a
    parallel backend. A block of ``block`` consecutive episodes (default: all of them) runs in
    lockstep, one batched attack call per time step, and each of its episodes draws from its
    own stream (child ``i`` of the row's ``rng``, through :class:`RowStreams`). So an episode's
    draws depend only on its seed and its row: **every block size gives the same results**, and
    the block size only decides how the work is cut (a larger block amortises each step's
    attack call over more episodes; more blocks keep more workers busy).

    A row's ``check`` receives each of its blocks' checks in block order, so it counts the
    same wherever the blocks ran.
    """
    e = len(seeds)
    block = e if block is None else int(block)
    if block < 1:
        raise ConfigError(f"block must be a positive number of episodes, got {block}")
    units = []
    for r, row in enumerate(rows):
        streams = row.rng.spawn(e)
        units += [
            EpisodeBlock(r, tuple(range(a, min(a + block, e))), tuple(seeds[a : a + block]),
                         tuple(streams[a : a + block]))
            for a in range(0, e, block)
        ]  # fmt: skip
    executor = executor or LocalExecutor()
    with progress.task(description, total=e * len(rows)) as bar:
        here = isinstance(executor, LocalExecutor)  # episodes advance the bar as they end
        attacks = tuple(row.attack for row in rows)
        checks = tuple(row.check for row in rows)
        job = EpisodeJob(ctx, envs, attacks, checks, bar if here else None)
        parts = executor.map(
            episode_block,
            units,
            shared=job,
            bar=None if here else bar,
            sizes=[len(u.seeds) for u in units],
        )
    out = []
    for r, row in enumerate(rows):
        mine = [part for unit, part in zip(units, parts) if unit.row == r]
        if row.check is not None:  # each block checked its own steps, wherever it ran
            for part in mine:
                row.check.merge(part.check)
        stats = EpisodeStats.join([part.stats for part in mine])
        out.append(RowRun(stats, sum(part.seconds for part in mine)))
    return out


def default_block(episodes: int, rows: int, workers: int) -> int:
    """Episodes per block when the caller names none, for ``workers`` units running at once.

    One block per row on one worker (the whole row in lockstep). On more workers, a row is cut
    into ``k = min(workers, ceil(2 workers / rows))`` blocks: enough units to keep every worker
    busy twice over, and no more, because a block's cost is mostly per time step, not per
    episode (measured with ``benchmarks/bench_backend.py``: half a row's episodes cost about
    three quarters of the whole row in lockstep), so cutting rows further only adds work.

    >>> default_block(20, rows=3, workers=1), default_block(20, rows=3, workers=2)
    (20, 10)
    >>> default_block(20, rows=10, workers=2), default_block(20, rows=1, workers=8)
    (20, 3)
    """
    if workers <= 1 or rows < 1:
        return max(1, episodes)
    per_row = min(workers, -(-2 * workers // rows))
    return max(1, -(-episodes // per_row))


@dataclass(frozen=True)
class EpisodeJob:
    """What every block of episodes of one run shares."""

    ctx: AttackContext
    """The policy, the threat model and the action table."""
    envs: list
    """One environment per episode of the run (block positions index it)."""
    attacks: tuple[Attack | None, ...]
    """Each row's attack (``None`` for the clean run)."""
    checks: tuple[ConsistencyCheck | None, ...]
    """Each row's consistency check; a block counts in a fresh copy (see :func:`episode_block`)."""
    bar: Bar | None = None
    """Advanced as episodes end, where the blocks run in this process."""


@dataclass(frozen=True)
class EpisodeBlock:
    """One unit of work: consecutive episodes of one row and their random streams."""

    row: int
    """Which row of the run (indexes the job's attacks and checks)."""
    positions: tuple[int, ...]
    """Episode numbers in the run (which of ``envs`` they use)."""
    seeds: tuple[int, ...]
    """Reset seed of each."""
    streams: tuple[np.random.Generator, ...]
    """Each episode's random stream (the attack's noise, restarts)."""


@dataclass(frozen=True)
class BlockResult:
    """What one block gave back."""

    stats: EpisodeStats
    """Its episodes' statistics."""
    check: ConsistencyCheck | None
    """Its own consistency check (``None`` without one), merged into the row's by the caller."""
    seconds: float
    """How long it ran."""


def episode_block(job: EpisodeJob, unit: EpisodeBlock) -> BlockResult:
    """The episodes of one block, in lockstep: one batched attack call per time step.

    Returns the block's statistics and its own consistency check, which the caller merges into
    the row's: a block that ran in another process cannot add to it. Row ``j`` of each batch
    draws from its episode's stream (:class:`RowStreams`).
    """
    t0 = time.perf_counter()
    ctx, attack, row_check = job.ctx, job.attacks[unit.row], job.checks[unit.row]
    check = None if row_check is None else row_check.fresh()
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
    norm_sums = np.zeros(e)
    norm_max, exact_steps, enumerated = 0.0, 0, 0
    for _ in range(MAX_EPISODE_STEPS):  # read at call time, so a test can lower the cap
        live = np.flatnonzero(active)
        if not len(live):
            break
        s = obs[live]  # (B, n)
        clean = ctx.actions(s)
        rng = RowStreams([unit.streams[i] for i in live])
        pert = Perturbed(s) if attack is None else attack.perturb(s, clean, rng)
        s_adv = np.asarray(pert.states, dtype=np.float64)
        acted = clean if attack is None else ctx.actions(s_adv)
        size = ball.size(s_adv - s)
        if check is not None and attack is not None:
            check(s, s_adv, clean, acted)
        changed[live] += spec.differs(acted, clean)
        norm_sums[live] += size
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
        returns, lengths, changed, norm_sums, norm_max, exact_steps, enumerated, capped
    )
    return BlockResult(stats, check, time.perf_counter() - t0)
