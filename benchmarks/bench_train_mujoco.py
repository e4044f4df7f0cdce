"""MuJoCo-size training, measured side by side in one run: speed against stable-baselines3, and
the certificate-guided term's overhead on a grid too large to sweep.

``--against-sb3`` (default): our SAC and stable-baselines3's SAC on the same environment, the
same 256x256 networks, batch 256, one gradient step per environment step after the same
number of random steps, one torch thread each, alternating which runs first in each
repetition. Prints environment steps per second of each and the median ratio ours / SB3
(target >= 1.0). Our run logs once (its final row, which certifies the last batch) and runs no
validation episodes; SB3 logs nothing. Both include their setup (networks, buffer).

``--overhead``: nominal DDPG (``k = 1``) against certificate-guided DDPG on the same
environment, seed and steps (default Hopper-v5, whose 16^11 grid has no action table: the
robust term's pairs come from the axis stencil and one batched forward pass per round), and
prints the median wall-time ratio robust / nominal (target <= 1.3). Logging is off except for
the final row, whose exact certificates of the last batch (a local search in 11-D) are timed
and taken out of both runs' wall time: they are logging, not training.

``--overhead --breakdown`` instead times, in CPU seconds, the two pieces a round consists of:
one nominal DDPG update on a batch of 256 (``gradient_steps`` of them make a round) against the
robust term's pair search for the round's 512 states (uniform in the grid), median of 10 each.

``--td3`` runs both with TD3's options (the actor, and so the robust term, every other update)
and ``--pair-states 64`` searches pairs for 64 states of each batch: the bundled Hopper pair's
settings.

Run: ``python benchmarks/bench_train_mujoco.py [--env InvertedPendulum-v5] [--steps 3000]
[--repeats 3] [--overhead [--radius 0.05] [--cells-per-state 1] [--td3] [--pair-states 64]
[--cells 64]]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import torch

from sarob_audit.envs.defaults import make_env
from sarob_audit.train import ddpg, sac
from sarob_audit.train.settings import RobustConfig

#: Random steps before learning starts, in both libraries.
LEARNING_STARTS = 1_000


def ours_sac(env_id: str, steps: int, seed: int) -> float:
    """Wall seconds of our SAC for ``steps`` environment steps."""
    cfg = sac.SACConfig(
        env_id=env_id,
        steps=steps,
        hidden=(256, 256),
        batch_size=256,
        learning_starts=LEARNING_STARTS,
        train_frequency=1,
        gradient_steps=1,
        learning_rate=3e-4,
        critic_learning_rate=3e-4,
        log_every=10**12,
        eval_every=0,
    )
    t0 = time.perf_counter()
    sac.train(cfg, seed=seed)
    return time.perf_counter() - t0


def sb3_sac(env_id: str, steps: int, seed: int) -> float:
    """Wall seconds of stable-baselines3's SAC for ``steps`` environment steps."""
    from stable_baselines3 import SAC

    t0 = time.perf_counter()
    model = SAC(
        "MlpPolicy",
        make_env(env_id),
        policy_kwargs={"net_arch": [256, 256]},
        batch_size=256,
        learning_starts=LEARNING_STARTS,
        train_freq=1,
        gradient_steps=1,
        learning_rate=3e-4,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=steps)
    return time.perf_counter() - t0


def against_sb3(args) -> None:
    print(
        f"{args.env}, SAC, {args.steps:,} steps ({LEARNING_STARTS:,} random first), 256x256, "
        f"batch 256, 1 gradient step per env step, 1 torch thread, seed {args.seed}"
    )
    ratios = []
    for rep in range(args.repeats):
        order = [("ours", ours_sac), ("sb3", sb3_sac)]
        if rep % 2:
            order.reverse()
        seconds = {name: fn(args.env, args.steps, args.seed) for name, fn in order}
        rate = {name: args.steps / s for name, s in seconds.items()}
        ratios.append(rate["ours"] / rate["sb3"])
        print(
            f"  repetition {rep + 1}: ours {rate['ours']:.0f} steps/s ({seconds['ours']:.1f} s), "
            f"sb3 {rate['sb3']:.0f} steps/s ({seconds['sb3']:.1f} s), ratio {ratios[-1]:.3f}"
        )
    print(f"median steps/s ratio ours / sb3: {statistics.median(ratios):.3f} (target >= 1.0)")


def overhead(args) -> None:
    base = ddpg.DDPGConfig(
        env_id=args.env,
        steps=args.steps,
        hidden=(256, 256),
        batch_size=256,
        learning_starts=LEARNING_STARTS,
        log_every=10**12,
        eval_every=0,
        cells=None if args.cells is None else (args.cells,) * _dims(args.env),
    )
    base = base.as_td3() if args.td3 else base
    # The robust term from the first step at its full radius: the worst case for its cost.
    robust = RobustConfig(
        k=0.5,
        target_radius=args.radius,
        cells_per_state=args.cells_per_state,
        pair_states=args.pair_states,
    )
    nominal, guided = base, replace(base, robust=robust)
    ratios = []
    logged: list[float] = []
    original = ddpg.log_row

    def timed_log_row(*a, **k):
        t0 = time.perf_counter()
        try:
            return original(*a, **k)
        finally:
            logged.append(time.perf_counter() - t0)

    ddpg.log_row = timed_log_row
    print(
        f"{args.env}, {'TD3' if args.td3 else 'DDPG'}, {args.steps:,} steps ({LEARNING_STARTS:,} random first), 256x256, "
        f"batch 256, seed {args.seed}, grid {base.grid.describe()}; robust {robust}"
    )
    for rep in range(args.repeats):
        order = [("nominal", nominal), ("robust", guided)]
        if rep % 2:
            order.reverse()
        seconds, pairs = {}, 0.0
        for name, cfg in order:
            logged.clear()
            result = ddpg.train(cfg, seed=args.seed)
            seconds[name] = result.seconds - sum(logged)
            if name == "robust":
                pairs = result.history[-1].robust_pairs / cfg.batch_size
        ratios.append(seconds["robust"] / seconds["nominal"])
        print(
            f"  repetition {rep + 1}: nominal {seconds['nominal']:.2f} s, robust "
            f"{seconds['robust']:.2f} s, ratio {ratios[-1]:.3f}, {pairs:.2f} pairs per batch state"
        )
    print(f"median robust/nominal wall-time ratio: {statistics.median(ratios):.3f} (target <= 1.3)")


def _dims(env_id: str) -> int:
    """How many dimensions the environment's default grid has."""
    from sarob_audit.envs.defaults import default_grid

    return default_grid(env_id).n


def breakdown(args) -> None:
    import numpy as np

    from sarob_audit.train.common import ReplayBuffer
    from sarob_audit.train.robust import CertificateGuide

    robust = RobustConfig(k=0.5, target_radius=args.radius, cells_per_state=args.cells_per_state)
    cfg = ddpg.DDPGConfig(env_id=args.env, hidden=(256, 256), batch_size=256, robust=robust)
    policy, nets = ddpg.make_networks(cfg, args.seed)
    grid, rng = policy.grid, np.random.default_rng(args.seed)
    buffer = ReplayBuffer(1_000, grid.n, policy.action.size)
    for _ in range(1_000):
        s = rng.uniform(grid.low_array, grid.high_array)
        cell = grid.cell_index(s)[0]
        feats = grid.features(cell[None])[0]
        action = rng.uniform(policy.action.low, policy.action.high)
        buffer.add(s, cell, feats, action, 1.0, feats, False)
    opts = (torch.optim.Adam(nets.critic.parameters()), torch.optim.Adam(nets.actor.parameters()))
    batch = buffer.batch(np.arange(256))
    guide = CertificateGuide(policy, robust)
    states = buffer.states[:512]

    def cpu(fn) -> float:
        times = []
        for _ in range(10):
            t0 = time.process_time()
            fn()
            times.append(time.process_time() - t0)
        return statistics.median(times)

    update = cpu(lambda: ddpg._update(nets, opts, batch, None, cfg))
    search = cpu(lambda: guide.targets(states))
    print(
        f"{args.env}: one nominal update (batch 256) {update * 1e3:.1f} ms CPU; pair search for "
        f"512 states {search * 1e3:.1f} ms CPU ({guide.stencil_size} stencil cells, axis "
        f"stencil: {guide.axis_only}); a round of {cfg.gradient_steps} updates plus its search: "
        f"{(cfg.gradient_steps * update + search) / (cfg.gradient_steps * update):.2f}x the "
        "updates alone (pairs' rows in the actor update not included)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=None)
    parser.add_argument("--steps", type=int, default=3_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--overhead", action="store_true", help="robust vs nominal DDPG")
    parser.add_argument("--radius", type=float, default=0.05, help="--overhead: target radius")
    parser.add_argument(
        "--cells-per-state", type=int, default=1, help="--overhead: pairs per state at most"
    )
    parser.add_argument(
        "--pair-states",
        type=int,
        default=0,
        help="--overhead: batch states searched for pairs (0: all; the bundled Hopper pair: 64)",
    )
    parser.add_argument("--td3", action="store_true", help="--overhead: TD3's options on both")
    parser.add_argument(
        "--cells", type=int, default=None, help="--overhead: cells a dimension (default: the env's)"
    )
    parser.add_argument("--breakdown", action="store_true", help="--overhead: time the pieces")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.overhead:
        args.env = args.env or "Hopper-v5"
        breakdown(args) if args.breakdown else overhead(args)
    else:
        args.env = args.env or "InvertedPendulum-v5"
        against_sb3(args)


if __name__ == "__main__":
    main()
