"""Memory of a 100k-transition replay buffer of Atari observations (4 stacked 84x84 frames).

Fills :class:`~sarob_audit.train.dqn_image.FrameReplay` with synthetic frame stacks that behave
like ``FrameStackObservation`` output (each step shifts in one new random frame; episodes of
``--episode`` steps start from a reset stack), then prints the buffer's own bytes, the process's
peak resident memory, and beside them what storing ``obs`` and ``next_obs`` whole would take.

Run: ``python benchmarks/bench_replay_memory.py [--transitions 100000] [--episode 1000]``
"""

from __future__ import annotations

import argparse
import resource

import numpy as np

from sarob_audit.train.dqn_image import FrameReplay

GB = 1e9


def rss_gb() -> float:
    """Peak resident set size of this process (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / GB


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--transitions", type=int, default=100_000)
    ap.add_argument("--episode", type=int, default=1_000)
    args = ap.parse_args()
    shape = (4, 84, 84)
    before = rss_gb()
    buf = FrameReplay(args.transitions, shape)
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 256, shape, dtype=np.uint8)
    buf.start(obs)
    for t in range(args.transitions):
        if (t + 1) % args.episode == 0:
            obs = np.repeat(rng.integers(0, 256, (1, 84, 84), dtype=np.uint8), 4, axis=0)
            buf.add(0, 0.0, obs, True)
            buf.start(obs)
            continue
        nxt = np.concatenate([obs[1:], rng.integers(0, 256, (1, 84, 84), dtype=np.uint8)])
        buf.add(int(t % 3), 1.0, nxt, False)
        obs = nxt
    o, *_ = buf.sample(32, rng)
    whole = 2 * args.transitions * int(np.prod(shape))  # obs + next_obs as uint8
    print(f"transitions           {args.transitions:,} of {shape} uint8 observations")
    print(f"buffer arrays         {buf.nbytes / GB:.3f} GB ({buf.n_frames:,} frames kept once)")
    print(f"peak RSS              {rss_gb():.3f} GB (before the buffer: {before:.3f} GB)")
    print(f"obs + next_obs whole  {whole / GB:.3f} GB")
    print(
        f"saving                {whole / buf.nbytes:.1f}x; limit 8 GB: {'ok' if rss_gb() < 8 else 'OVER'}"
    )


if __name__ == "__main__":
    main()
