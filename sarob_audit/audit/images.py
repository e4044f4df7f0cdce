"""The audit of an image policy: frames, certified intervals, attacks at pixel budgets, episodes.

Budgets are in pixel units (``eps * 255`` on raw frames; the paper's 1/255, 3/255, 5/255 are 1, 3
and 5). Attacks per budget on the audited frames: PGD with straight-through BPDA through the
layer (the layer's true gradient is zero almost everywhere), Gaussian noise with ``sigma`` the
budget, and uniform noise in the ``l_inf`` box. The consistency check is always on: an attack
that changes an action with a perturbation smaller than the frame's certified lower bound is a
bug and raises :class:`~sarob_audit.errors.ConsistencyError`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from sarob_audit.attacks import gradient
from sarob_audit.attacks.ball import Ball
from sarob_audit.attacks.configs import PGDConfig
from sarob_audit.attacks.pgd import action_change_objective
from sarob_audit.attacks.streams import RowStreams
from sarob_audit.audit.image_results import (
    AttackRow,
    BudgetRow,
    EpisodeRow,
    FigureFrame,
    ImageAuditResult,
)
from sarob_audit.bounds import Relaxation
from sarob_audit.certify.image import PIXEL_BUDGETS, certify_frames, frame_distances
from sarob_audit.certify.norms import Norm
from sarob_audit.core.policy import is_plain
from sarob_audit.envs.atari import make_image_env
from sarob_audit.errors import ConfigError, ConsistencyError

ATTACKS = ("pgd", "gaussian", "uniform")


@dataclass(frozen=True)
class ImageAuditConfig:
    budgets: tuple[float, ...] = PIXEL_BUDGETS
    pgd_steps: int = 10
    pgd_restarts: int = 1
    relaxation: Relaxation = Relaxation.CROWN
    episodes: int = 0
    """Seeded episodes per attack and budget (0: frames only)."""
    max_steps: int | None = None
    lockstep: int = 10
    """Episodes of a row played side by side, one batched attack call per time step."""
    figures: int = 3
    seed: int = 0


def check_image_policy(policy) -> None:
    if not getattr(policy.observation, "is_image", False):
        raise ConfigError("this needs an image model (its grid is a vector grid)")


def collect_frames(policy, episodes: int, seed: int, max_frames: int, env_id=None) -> np.ndarray:
    """Frames the policy acts on in seeded greedy episodes (episode ``i`` reset with
    ``seed + i``), evenly thinned to at most ``max_frames``."""
    check_image_policy(policy)
    with gradient.few_threads_for(policy):
        return _collect_frames(policy, episodes, seed, max_frames, env_id)


def _collect_frames(policy, episodes, seed, max_frames, env_id) -> np.ndarray:
    env_id = env_id or policy.env_id
    if not env_id:
        raise ConfigError("the model names no environment: give frames with --states")
    env = make_image_env(env_id)
    frames = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done = False
        while not done:
            frames.append(np.asarray(obs))
            obs, _, term, trunc, _ = env.step(int(policy.act(np.asarray(obs)[None])[0]))
            done = term or trunc
    env.close()
    arr = np.stack(frames).astype(np.float64)
    keep = np.unique(np.linspace(0, len(arr) - 1, min(max_frames, len(arr))).astype(int))
    return arr[keep]


def _ball(policy) -> Ball:
    return Ball(Norm.INF, np.ones(policy.observation.obs_shape))


def perturb(
    policy, frames, attack: str, eps: float, config: ImageAuditConfig, rng, clean=None
) -> np.ndarray:
    """Perturbed frames ``(B, C, H, W)`` within ``eps`` (pixel units, l_inf); ``clean`` are the
    frames' actions when the caller has them."""
    if attack == "pgd":
        clean = policy.act(frames) if clean is None else clean
        pgd = PGDConfig(eps=eps, steps=config.pgd_steps, restarts=config.pgd_restarts)
        objective = action_change_objective(policy.action, clean)
        return gradient.search(policy, _ball(policy), frames, pgd, objective, rng)
    if attack == "gaussian":
        return frames + rng.normal(0.0, eps, frames.shape)
    if attack == "uniform":
        return frames + rng.uniform(-eps, eps, frames.shape)
    raise ConfigError(f"unknown image attack {attack!r} (known: {', '.join(ATTACKS)})")


def _consistency(lower, clean, actions, sizes) -> int:
    bad = (actions != clean) & (sizes < lower)
    return int(bad.sum())


@dataclass(frozen=True)
class EpisodeUnit:
    """A block of seeded episodes of a row, played in lockstep: episodes ``first`` to
    ``first + count - 1``, episode ``i`` reset with ``seed + i`` and drawing its attack noise and
    PGD starts from its own stream ``(seed, i)`` (:class:`~sarob_audit.attacks.streams.RowStreams`),
    so no episode's draws depend on another's or on the schedule."""

    attack: str
    eps: float
    first: int
    count: int = 1


def play_episodes(shared, unit: EpisodeUnit) -> tuple[list[tuple[float, int, int]], float]:
    """``([(return, steps, changed actions)] per episode, seconds)`` of one block (an executor's
    unit of work; ``shared`` is ``(policy, config, env_id)``). Each time step attacks the live
    episodes' frames in one batch."""
    policy, config, env_id = shared
    index = range(unit.first, unit.first + unit.count)
    streams = [np.random.default_rng((config.seed, i)) for i in index]
    start = time.perf_counter()
    envs = [make_image_env(env_id) for _ in index]
    try:
        with gradient.few_threads_for(policy):
            obs = [np.asarray(env.reset(seed=config.seed + i)[0]) for env, i in zip(envs, index)]
            total, steps, changed = np.zeros(unit.count), [0] * unit.count, [0] * unit.count
            live = list(range(unit.count))
            while live:
                frames = np.stack([obs[j] for j in live])  # uint8 from the environment: by table
                acted = policy.act(frames)
                if unit.attack != "clean":
                    rng = RowStreams([streams[j] for j in live])
                    x = frames.astype(np.float64)
                    x = perturb(policy, x, unit.attack, unit.eps, config, rng, clean=acted)
                    attacked = policy.act(x)
                    for j, a, b in zip(live, acted, attacked):
                        changed[j] += int(a != b)
                    acted = attacked
                ended = set()
                for j, a in zip(live, acted):
                    nxt, r, term, trunc, _ = envs[j].step(int(a))
                    obs[j], total[j], steps[j] = np.asarray(nxt), total[j] + float(r), steps[j] + 1
                    over = config.max_steps is not None and steps[j] >= config.max_steps
                    if term or trunc or over:
                        ended.add(j)
                live = [j for j in live if j not in ended]  # after the step: live and acted align
    finally:
        for env in envs:
            env.close()
    games = [(float(total[j]), steps[j], changed[j]) for j in range(unit.count)]
    return games, time.perf_counter() - start


def episode_rows(
    policy, config: ImageAuditConfig, env_id: str, *, executor=None, bar=None
) -> list[EpisodeRow]:
    """Clean episodes, then PGD at each budget: ``config.episodes`` seeded episodes per row (the
    same seeds in every row), in blocks of ``config.lockstep``, each block a unit of work for
    ``executor`` (this process if ``None``)."""
    from sarob_audit.backends import LocalExecutor

    rows = [("clean", 0.0)] + [("pgd", float(eps)) for eps in config.budgets]
    n, size = config.episodes, max(1, config.lockstep)
    blocks = [(i, min(size, n - i)) for i in range(0, n, size)]
    units = [EpisodeUnit(a, e, i, c) for a, e in rows for i, c in blocks]
    done = (executor or LocalExecutor()).map(
        play_episodes,
        units,
        shared=(policy, config, env_id),
        bar=bar,
        sizes=[u.count for u in units],
    )
    out = []
    for k, (attack, eps) in enumerate(rows):
        got = done[k * len(blocks) : (k + 1) * len(blocks)]
        games = [g for block, _ in got for g in block]
        seconds = sum(s for _, s in got)
        returns = [g[0] for g in games]
        steps, changed = (sum(g[j] for g in games) for j in (1, 2))
        out.append(
            EpisodeRow(
                attack=attack,
                eps_pixels=eps,
                mean_return=float(np.mean(returns)),
                std_return=float(np.std(returns)),
                episodes=config.episodes,
                steps=steps,
                steps_per_second=steps / seconds if seconds > 0 else float("inf"),
                action_change_rate=changed / steps if steps else 0.0,
            )
        )
    return out


def run_image_audit(
    policy,
    frames,
    config: ImageAuditConfig = ImageAuditConfig(),
    *,
    source: str = "",
    env_id=None,
    executor=None,
) -> ImageAuditResult:
    """Certify, attack and (optionally) play episodes under attack, each episode a unit of work
    for ``executor`` (this process if ``None``); see the module docstring."""
    check_image_policy(policy)
    with gradient.few_threads_for(policy):
        return _run_image_audit(policy, frames, config, source, env_id, executor)


def _run_image_audit(policy, frames, config, source, env_id, executor) -> ImageAuditResult:
    frames = policy.observation.check_states(frames)
    certs = certify_frames(policy, frames, budgets=config.budgets, relaxation=config.relaxation)
    rows = [
        BudgetRow(
            b,
            certs.acr(b),
            certs.mean_radius(b),
            float(certs.changeable[:, i].mean()),
        )
        for i, b in enumerate(config.budgets)
    ]
    attacks, pgd_top = _attack_frames(policy, frames, certs, config)
    env_id = env_id or policy.env_id
    episodes = []
    if config.episodes > 0 and env_id:
        episodes = episode_rows(policy, config, env_id, executor=executor)
    source_info = getattr(policy, "source", None)
    model = {
        "path": str(source_info.path) if source_info else None,
        "sha256": source_info.sha256 if source_info else None,
        "env_id": env_id,
        "grid": policy.observation.describe(),
    }
    return ImageAuditResult(
        model=model,
        frames_source=source,
        budgets=tuple(config.budgets),
        lower=certs.lower,
        upper=certs.upper,
        actions=certs.actions,
        relaxation=config.relaxation.value,
        r_max=certs.r_max,
        certify_seconds=certs.seconds,
        rows=rows,
        attacks=attacks,
        episodes=episodes,
        figures=_figures(policy, frames, certs, pgd_top, config),
        consistency_violations=0,  # _attack_frames raises on any violation
        notes=_notes(policy),
    )


def _attack_frames(policy, frames, certs, config) -> tuple[list[AttackRow], np.ndarray]:
    """Every attack at every budget on the frames, and the PGD frames at the largest budget;
    an action changed inside its certified radius raises :class:`ConsistencyError`."""
    rng = np.random.default_rng(config.seed)
    attacks, violations, pgd_top = [], 0, None
    for attack in ATTACKS:
        for eps in config.budgets:
            x = perturb(policy, frames, attack, eps, config, rng)
            acts = policy.act(x)
            sizes = np.abs(x - frames).reshape(len(frames), -1).max(axis=1)
            violations += _consistency(certs.lower, certs.actions, acts, sizes)
            attacks.append(
                AttackRow(attack, eps, float((acts != certs.actions).mean()), float(sizes.mean()))
            )
            if attack == "pgd" and eps == max(config.budgets):
                pgd_top = x
    if violations:
        raise ConsistencyError(
            f"{violations} attacked frames changed action inside their certified radius: "
            "a bug in the certificates or the attacks"
        )
    return attacks, pgd_top


def _figures(policy, frames, certs, pgd_top, config) -> list[FigureFrame]:
    """The frames with the smallest lower bounds, in frame order, with their PGD frames."""
    figures = []
    for i in sorted(np.argsort(certs.lower, kind="stable")[: config.figures]):
        if is_plain(policy):  # no cells: every pixel can move
            changeable = np.ones((len(config.budgets), *frames[i].shape), dtype=bool)
        else:  # the certificates' own rule (FrameDistances.reachable)
            dists = frame_distances(policy.grid, frames[i], max(config.budgets) + 1)
            changeable = np.stack([dists.reachable(b) for b in config.budgets])
        figures.append(
            FigureFrame(
                index=int(i),
                frame=frames[i],
                changeable=changeable,
                pgd=pgd_top[i],
                action=int(certs.actions[i]),
                pgd_action=int(policy.act(pgd_top[i][None])[0]),
                q_clean=[float(v) for v in policy.q_values(frames[i][None])[0]],
                q_pgd=[float(v) for v in policy.q_values(pgd_top[i][None])[0]],
            )
        )
    return figures


def _notes(policy) -> list[str]:
    if is_plain(policy):
        return [
            "A plain CNN on raw frames (no abstraction layer): PGD differentiates the network.",
            "Lower bounds are sound (bounds over the l_inf box of each frame); upper bounds are "
            "distances of verified adversarial frames; a plain interval is never called exact.",
        ]
    return [
        "PGD differentiates through the abstraction layer with straight-through BPDA.",
        "Lower bounds are sound (bounds over the box of reachable cells); upper bounds are "
        "distances of verified adversarial frames; an interval is exact only where both meet.",
    ]
