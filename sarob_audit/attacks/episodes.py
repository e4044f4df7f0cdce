"""The episode runner: seeded episodes in lockstep, one batched attack call per time step.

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
from typing import Any

import numpy as np

from sarob_audit.attacks.interface import Attack, AttackContext, Perturbed
from sarob_audit.envs.rollout import to_env_action
from sarob_audit.errors import ConfigError
from sarob_audit.progress import Progress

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
    check: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
    progress: Progress,
    description: str,
) -> EpisodeStats:
    """Run ``len(seeds)`` episodes in lockstep on ``envs`` (one env per episode).

    ``attack=None`` is the clean run. ``check(states, perturbed, clean, attacked)`` is called on
    every step batch (the consistency check).
    """
    policy, ball, spec = ctx.policy, ctx.ball, ctx.policy.action.with_tau(ctx.threat.tau)
    e = len(seeds)
    obs = np.stack(
        [np.asarray(env.reset(seed=int(sd))[0], dtype=np.float64) for env, sd in zip(envs, seeds)]
    )
    returns, lengths, changed = (
        np.zeros(e),
        np.zeros(e, dtype=np.int64),
        np.zeros(e, dtype=np.int64),
    )
    active = np.ones(e, dtype=bool)
    norm_sum, norm_max, exact_steps, enumerated = 0.0, 0.0, 0, 0
    with progress.task(description, total=e) as bar:
        for _ in range(MAX_EPISODE_STEPS):  # read at call time, so a test can lower the cap
            live = np.flatnonzero(active)
            if not len(live):
                break
            s = obs[live]  # (B, n)
            clean = ctx.actions(s)
            if attack is None:
                pert = Perturbed(s)
            else:
                pert = attack.perturb(s, clean, rng)
            s_adv = np.asarray(pert.states, dtype=np.float64)
            acted = clean if attack is None else ctx.actions(s_adv)
            diff = spec.differs(acted, clean)
            size = ball.size(s_adv - s)
            if check is not None and attack is not None:
                check(s, s_adv, clean, acted)
            changed[live] += diff
            norm_sum += float(size.sum())
            norm_max = max(norm_max, float(size.max(initial=0.0)))
            if pert.exact is not None:
                exact_steps += int(np.sum(pert.exact))
                enumerated += len(live)
            for j, i in enumerate(live):
                nxt, reward, terminated, truncated, _ = envs[i].step(
                    to_env_action(policy, acted[j])
                )
                returns[i] += float(reward)
                lengths[i] += 1
                obs[i] = np.asarray(nxt, dtype=np.float64)
                if terminated or truncated:
                    active[i] = False
                    bar.advance(1)
        capped = active.copy()  # still running when the cap stopped the loop
        if capped.any():
            bar.advance(int(capped.sum()))
    return EpisodeStats(
        returns, lengths, changed, norm_sum, norm_max, exact_steps, enumerated, capped
    )
