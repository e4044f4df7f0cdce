"""Attack throughput on a model, and our PGD step against a bare torch PGD loop, in one run.

Prints environment steps per second (consistency check included, as a user runs them) for the
clean run, Gaussian noise, PGD-10, PGD-50 and the exact cell attack, with all episodes batched
in lockstep; then the time of one PGD-50 call of ours (random start, BPDA, best-iterate
tracking, projection, budget containment) against a minimal hand-written torch loop doing the
same sign steps through the same network on the same batch. ``ratio = bare / ours``: 1.0 means
no overhead; the target is >= 0.9.

    python benchmarks/bench_attacks.py                    # the bundled default model
    python benchmarks/bench_attacks.py --model my.pt --episodes 20 --eps 0.03
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
import torch.nn.functional as F

from sarob_audit.attacks import parse, run_attacks
from sarob_audit.attacks.gradient import few_threads_for, frozen_parameters
from sarob_audit.attacks.interface import AttackContext, ThreatModel
from sarob_audit.attacks.pgd import PGDAttack
from sarob_audit.certify import sweep
from sarob_audit.certify.norms import Norm
from sarob_audit.cli.common import load_model


def throughput(policy, episodes: int, eps: float) -> None:
    rows = [
        ("clean", "gaussian", "sigma=0"),
        ("gaussian", "gaussian", f"sigma={eps}"),
        ("PGD-10", "pgd", f"eps={eps},steps=10"),
        ("PGD-50", "pgd", f"eps={eps},steps=50"),
        ("cell", "cell", f"eps={eps}"),
    ]
    print(f"env steps/s, {episodes} episodes in lockstep, eps={eps} (l_inf, unit weights)")
    for name, kind, text in rows:
        spec = parse(kind, text)
        t0 = time.perf_counter()
        report = run_attacks(policy, spec, episodes=episodes, seed=0)
        total = time.perf_counter() - t0
        if name == "clean":
            row, seconds = report.clean, report.timing["clean"]
        else:
            row, seconds = report.results[0], report.timing[spec[0].label]
        print(
            f"  {name:9s} {row.stats.steps / seconds:10.0f} steps/s   "
            f"({row.stats.steps} steps, {seconds:.2f} s; whole call {total:.2f} s)"
        )


def bare_pgd(policy, s0, target, eps, alpha, steps, gen):
    """The minimal loop: random start, sign steps through the straight-through layer, clamp."""
    x = s0 + (torch.rand(s0.shape, generator=gen, dtype=s0.dtype) * 2 - 1) * eps
    for _ in range(steps):
        x.requires_grad_(True)
        loss = F.cross_entropy(policy(x, straight_through=True), target)
        (g,) = torch.autograd.grad(loss, x)
        x = torch.minimum(torch.maximum(x.detach() + alpha * g.sign(), s0 - eps), s0 + eps)
    return x.detach()


def step_ratio(policy, batch: int, eps: float, steps: int, repeats: int) -> None:
    rng = np.random.default_rng(0)
    g = policy.grid
    states = rng.uniform(g.low_array, g.high_array, size=(batch, g.n))
    ctx = AttackContext(policy, ThreatModel(Norm.INF, np.ones(g.n)), sweep(policy))
    clean = ctx.actions(states)
    ours = PGDAttack(parse("pgd", f"eps={eps},steps={steps}")[0].config, ctx)
    s0 = torch.as_tensor(states, dtype=torch.float64)
    target = torch.as_tensor(clean, dtype=torch.int64)
    gen = torch.Generator().manual_seed(0)
    alpha = ours.config.alpha
    t_ours, t_bare = [], []
    with few_threads_for(policy), frozen_parameters(policy):  # both: input gradients only
        for _ in range(repeats):  # interleaved, so load changes hit both alike
            t0 = time.perf_counter()
            ours.perturb(states, clean, rng)
            t_ours.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            bare_pgd(policy, s0, target, eps, alpha, steps, gen)
            t_bare.append(time.perf_counter() - t0)
    a, b = statistics.median(t_ours), statistics.median(t_bare)
    print(
        f"  batch {batch:5d}: ours {a * 1e3:8.2f} ms  bare {b * 1e3:8.2f} ms  "
        f"ratio bare/ours {b / a:.3f}  (median of {repeats})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--model", default=None, help="checkpoint path or bundled name (default: bundled default)"
    )
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--eps", type=float, default=0.01)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    policy = load_model(args.model)
    print(f"model {args.model or 'bundled default'}: {policy.grid.describe()}, {policy.arch}")
    throughput(policy, args.episodes, args.eps)
    print("PGD-50 call: ours vs a bare torch loop on the same batch and network (1 thread)")
    for batch in (20, 1024):
        step_ratio(policy, batch, args.eps, 50, args.repeats)


if __name__ == "__main__":
    main()
