"""Image policies: certification speed per budget, attacked against clean env steps, and the
certificate-guided DQN's overhead against nominal DQN, each measured side by side in one run.

1. **Frames certified per second at each budget** (pixel units 1, 3, 5): ``certify_frames``
   with ``r_max`` just above the budget (the bisection over the breakpoints up to it, which
   decides "certified at eps", ``lower > eps``, and gives the lower bound up to it), IBP and
   CROWN, no attack; on the tiny
   CNN (2x12x12 frames), the Nature CNN's layers over 4x36x36 frames and the full Nature CNN on
   4x84x84 frames (randomly initialised, 3 actions as Freeway). Each network and relaxation runs
   in a fresh process, whose peak resident memory is printed beside an idle process's.
2. **Env steps per second**, clean against PGD-10 (BPDA) at each budget, on the tiny game with
   the tiny CNN and on ``ALE/Freeway-v5`` (the protocol's wrappers) with a random Nature CNN.
3. **Lockstep games**: a row of 10 games under PGD-10 at 3 pixels (clean and attacked steps, 15
   each), one game at a time against one block of 10, alternated, the faster of two runs each.
4. **Training overhead**: the CNN DQN nominal (k = 1) against certificate-guided (k = 0.5),
   same seed and steps, on the tiny game and on Freeway (Nature CNN), after a warm-up run,
   alternated and the faster of two runs of each.

Run: ``python benchmarks/bench_images.py [--frames 16] [--big-frames 4] [--train-steps 1500]
[--skip-atari] [--only certify|env|lockstep|train]``
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import time

import numpy as np
import torch

from sarob_audit.audit.images import ImageAuditConfig, perturb
from sarob_audit.bounds import Relaxation
from sarob_audit.certify.image import certify_frames
from sarob_audit.core.image import ImageGrid
from sarob_audit.core.policy import AbstractPolicy, cnn_arch, tiny_cnn_arch
from sarob_audit.envs.atari import PIXELS_ID, make_image_env
from sarob_audit.train.dqn_image import ImageDQNConfig, train
from sarob_audit.train.settings import RobustConfig

CLOCK = time.perf_counter
BUDGETS = (1.0, 3.0, 5.0)


def policies():
    tiny_grid = ImageGrid((2, 12, 12))
    tiny = AbstractPolicy.cnn(tiny_grid, 3, arch=tiny_cnn_arch((2, 12, 12), 3), seed=1)
    mid_arch = cnn_arch((8, 36, 36), ((32, 8, 4), (64, 4, 2), (64, 3, 1)), (512,), 3)
    mid = AbstractPolicy.cnn(ImageGrid((4, 36, 36)), 3, arch=mid_arch, seed=1)
    nature = AbstractPolicy.cnn(ImageGrid((4, 84, 84)), 3, seed=1)
    return {"tiny CNN 2x12x12": tiny, "Nature CNN 4x36x36": mid, "Nature CNN 4x84x84": nature}


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def _certify_case(name: str, relax: Relaxation, n_frames: int) -> tuple[list[str], float]:
    """One network and relaxation in this (fresh) process: the row's cells and peak RSS (MB)."""
    torch.set_num_threads(1)
    pol = policies()[name]
    frames = np.random.default_rng(0).integers(0, 256, (n_frames, *pol.grid.obs_shape))
    frames = frames.astype(np.float64)
    certify_frames(pol, frames[:1], budgets=(1.0,), r_max=1.5, relaxation=relax, attack=False)
    cells = []
    for eps in BUDGETS:
        r_max = float(np.nextafter(eps, np.inf))  # breakpoints equal to eps are examined too
        t = CLOCK()
        c = certify_frames(pol, frames, budgets=(eps,), r_max=r_max, relaxation=relax, attack=False)
        dt = CLOCK() - t
        cells.append(
            f"{eps:g}/255: {n_frames / dt:7.2f} frames/s ({c.certified[:, 0].mean():.0%} certified)"
        )
    return cells, _peak_rss_mb()


def _idle() -> float:
    torch.set_num_threads(1)
    policies()
    return _peak_rss_mb()


def bench_certify(n_frames: int, big_frames: int) -> None:
    print(
        "== frames certified per second (no attack; r_max just above the budget; random integer frames) =="
    )
    spawn = multiprocessing.get_context("spawn")
    with spawn.Pool(1, maxtasksperchild=1) as pool:
        idle = pool.apply(_idle)
    print(f"  (peak RSS of a process that only builds the three networks: {idle:.0f} MB)")
    for name in policies():
        n = big_frames if "84x84" in name else n_frames
        for relax in (Relaxation.IBP, Relaxation.CROWN):
            with spawn.Pool(1, maxtasksperchild=1) as pool:
                cells, peak = pool.apply(_certify_case, (name, relax, n))
            print(
                f"  {name:20s} {relax.value:5s} {n:2d} frames "
                + " | ".join(cells)
                + f" | peak RSS {peak:.0f} MB",
                flush=True,
            )


def env_rate(pol, env_id: str, attack: str, eps: float, steps: int) -> float:
    env = make_image_env(env_id)
    rng = np.random.default_rng(0)
    config = ImageAuditConfig(pgd_steps=10)
    obs, _ = env.reset(seed=0)
    t = CLOCK()
    for _ in range(steps):
        x = np.asarray(obs, dtype=np.float64)[None]
        if attack != "clean":
            x = perturb(pol, x, attack, eps, config, rng)
        obs, _, term, trunc, _ = env.step(int(pol.act(x)[0]))
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return steps / (CLOCK() - t)


def bench_env(skip_atari: bool) -> None:
    print("== env steps per second: clean against PGD-10 with BPDA ==")
    tiny = AbstractPolicy.cnn(ImageGrid((2, 12, 12)), 3, arch=tiny_cnn_arch((2, 12, 12), 3), seed=1)
    cases = [("tiny game, tiny CNN", PIXELS_ID, tiny, 200)]
    if not skip_atari:
        nature = AbstractPolicy.cnn(ImageGrid((4, 84, 84)), 3, seed=0)
        cases.append(("ALE/Freeway-v5, Nature CNN", "ALE/Freeway-v5", nature, 40))
    for name, env_id, pol, steps in cases:
        clean = env_rate(pol, env_id, "clean", 0.0, steps)
        row = [f"clean {clean:7.1f}"]
        for eps in BUDGETS:
            r = env_rate(pol, env_id, "pgd", eps, steps)
            row.append(f"pgd@{eps:g}/255 {r:6.1f} ({clean / r:.1f}x slower)")
        print(f"  {name:28s} " + " | ".join(row))


def _run(env_id: str, arch: str, steps: int, k: float) -> float:
    cfg = ImageDQNConfig(
        env_id=env_id,
        arch=arch,
        steps=steps,
        learning_starts=steps // 3,
        buffer_size=steps,
        train_frequency=4,
        log_every=steps,
        robust=RobustConfig(k=k),
    )
    t = CLOCK()
    train(cfg, seed=0)
    return CLOCK() - t


def bench_train(steps: int, skip_atari: bool) -> None:
    print("== DQN training: certificate-guided (k = 0.5) against nominal (k = 1), same seed ==")
    envs = [(PIXELS_ID, "tiny")] + ([] if skip_atari else [("ALE/Freeway-v5", "nature")])
    for env_id, arch in envs:
        _run(env_id, arch, 200, 0.5)  # warm-up: first-call costs fall on neither side
        times = {1.0: [], 0.5: []}
        for _ in range(2):  # alternated, the faster of two runs each
            for k in (1.0, 0.5):
                times[k].append(_run(env_id, arch, steps, k))
        nominal, robust = min(times[1.0]), min(times[0.5])
        print(
            f"  {env_id:24s} {arch:6s} {steps} steps (2/3 of them learning): "
            f"nominal {nominal:6.1f} s ({steps / nominal:.0f} steps/s), "
            f"robust {robust:6.1f} s ({steps / robust:.0f} steps/s), "
            f"overhead {robust / nominal:.2f}x"
        )


def bench_lockstep(skip_atari: bool, steps: int = 15) -> None:
    """A row of 10 games under PGD-10 at 3 pixels, played one game at a time against in one
    lockstep block, alternated, the faster of two runs each (env steps/s)."""
    from sarob_audit.audit.images import ImageAuditConfig, episode_rows

    print("== lockstep: 10 games under PGD-10 at 3/255, one at a time against one block ==")
    tiny = AbstractPolicy.cnn(ImageGrid((2, 12, 12)), 3, arch=tiny_cnn_arch((2, 12, 12), 3), seed=1)
    cases = [("tiny game, tiny CNN", PIXELS_ID, tiny)]
    if not skip_atari:
        cases.append(
            (
                "ALE/Freeway-v5, Nature CNN",
                "ALE/Freeway-v5",
                AbstractPolicy.cnn(ImageGrid((4, 84, 84)), 3, seed=0),
            )
        )
    for name, env_id, pol in cases:
        best = {}
        for lock in (1, 10, 1, 10):
            cfg = ImageAuditConfig(budgets=(3.0,), episodes=10, max_steps=steps, lockstep=lock)
            t = CLOCK()
            episode_rows(pol, cfg, env_id)
            best[lock] = max(best.get(lock, 0.0), 2 * 10 * steps / (CLOCK() - t))
        print(
            f"  {name:28s} one at a time {best[1]:6.1f} steps/s | block of 10 {best[10]:6.1f} "
            f"steps/s | {best[10] / best[1]:.2f}x"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--big-frames", type=int, default=4, help="frames of the 84x84 network")
    ap.add_argument("--train-steps", type=int, default=1500)
    ap.add_argument("--skip-atari", action="store_true")
    ap.add_argument("--only", choices=("certify", "env", "lockstep", "train"), default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.only in (None, "certify"):
        bench_certify(args.frames, args.big_frames)
    if args.only in (None, "env"):
        bench_env(args.skip_atari)
    if args.only in (None, "lockstep"):
        bench_lockstep(args.skip_atari)
    if args.only in (None, "train"):
        bench_train(args.train_steps, args.skip_atari)


if __name__ == "__main__":
    main()
