"""Bound propagation benchmark: time per box of IBP and CROWN margin bounds, side by side.

A 4-64-64-2 ReLU MLP (and the same shape with tanh), boxes of radius 0.05 around random states,
at batch 1 and batch 256. The figure timed is what certification needs: a sound lower bound of
the margin ``out_a - out_j`` over each box (:meth:`NetworkBounds.margin_bounds`), with the float32
execution allowance and outward rounding included. Also printed, in one run: CROWN over IBP,
batch 256 over batch 1, and the median margin bound of each relaxation (tightness).

A reference figure for auto_LiRPA's CROWN on this kind of CPU and network shape is
about 4 ms per box at batch 1 and 0.26 ms at batch 256; it is quoted, not measured here (the
library cannot be installed beside this torch).

Then the branch and bound (:func:`~sarob_audit.certify.box_search.box_search`) beside today's local
strategy on the same states of the 11-D grid of ``bench_certify.py`` (16 cells a dimension,
MLP 64x64, first layer x1 and x10), l_inf: the share of exact certificates, states per second,
and for the branch and bound the median width of the certified interval where it is not exact.

And the tightness of one-shot bounds on the bundled models (2-D and 3-D grids): for each of 200
uniform states the largest l_inf radius ``r`` (a distance to a cell interval) such that the
relaxation proves, in one bound, the box of every cell within ``r``; as a ratio to the exact
certificate (global strategy), median over states with a finite certificate.

Run: ``python benchmarks/bench_bounds.py [--repeats 5] [--threads 1] [--search-states 20]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from torch import nn

from sarob_audit import AbstractPolicy, Grid
from sarob_audit.bounds import Box, NetworkBounds, PolicyBounds, Relaxation
from sarob_audit.certify import certify
from sarob_audit.certify.box_search import box_search
from sarob_audit.certify.search import axis_distances
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.core.checkpoint import load
from sarob_audit.core.threat import ThreatModel
from sarob_audit.models import bundled_models

CLOCK = time.perf_counter
REFERENCE_MS = {1: 4.0, 256: 0.26}  # auto_LiRPA CROWN, a published figure


def network(activation: type[nn.Module], seed: int) -> nn.Sequential:
    torch.manual_seed(seed)
    return nn.Sequential(
        nn.Linear(4, 64), activation(), nn.Linear(64, 64), activation(), nn.Linear(64, 2)
    )


def per_box_ms(bounds: NetworkBounds, box: Box, actions, relaxation, repeats: int) -> float:
    bounds.margin_bounds(box, actions, relaxation)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = CLOCK()
        bounds.margin_bounds(box, actions, relaxation)
        times.append(CLOCK() - t0)
    return statistics.median(times) / len(actions) * 1e3


def bench_search(n_states: int) -> None:
    grid = Grid([-1.0] * 11, [1.0] * 11, 2 / 16)
    states = np.random.default_rng(1).uniform(-1, 1, size=(n_states, 11))
    print(f"\n11-D grid, {grid.n_cells:.2e} cells, MLP 64x64, l_inf, {n_states} states")
    print(
        f"{'first layer':<12}{'strategy':<18}{'exact':>10}{'states/s':>10}{'ratio':>8}"
        f"{'median lower':>14}"
    )
    for scale in (1.0, 10.0):
        policy = AbstractPolicy.mlp(grid, (64, 64), 3, seed=0)
        with torch.no_grad():
            policy.net[0].weight.mul_(scale)
        t0 = CLOCK()
        local = certify(
            policy, states, ThreatModel.build(grid, "inf"), CertifyOptions(Strategy.LOCAL)
        )
        t_local = CLOCK() - t0
        t0 = CLOCK()
        bnb = box_search(policy, states, ThreatModel.build(grid, "inf"))
        t_bnb = CLOCK() - t0
        rows = [
            ("local", local.exact, t_local, local.radius),
            ("branch and bound", bnb.exact, t_bnb, bnb.radius),
        ]
        for name, exact, t, radius in rows:
            print(
                f"x{scale:<11g}{name:<18}{f'{int(exact.sum())}/{n_states}':>10}"
                f"{n_states / t:>10.2f}{t_local / t:>8.2f}{np.median(radius):>14.4f}"
            )
        gap = (bnb.upper - bnb.radius)[~bnb.exact]
        if gap.size:
            print(
                f"{'':<12}branch and bound, not exact: {int(np.isinf(gap).sum())} without a "
                f"witness; finite interval widths median "
                f"{np.median(gap[np.isfinite(gap)]) if np.isfinite(gap).any() else float('nan'):.4f}"
            )


def one_shot_radius(policy, states, relaxation) -> np.ndarray:
    """Per state the largest r with the box of cells ``D_i < r`` proved in one bound."""
    grid, bounds = policy.grid, PolicyBounds(policy)
    w = np.ones(grid.n)
    actions = policy.act(states)
    out = np.zeros(len(states))
    for b, s in enumerate(states):
        dists = axis_distances(grid, s, w)
        levels = np.unique(np.concatenate(dists))[1:]  # candidate radii (0 is the own cell)
        lo_j, hi_j = -1, len(levels)  # proved up to index lo_j, fails at hi_j
        while hi_j - lo_j > 1:
            mid = (lo_j + hi_j) // 2
            inside = [np.flatnonzero(d < levels[mid]) for d in dists]
            lo_idx = np.array([[i[0] for i in inside]])
            hi_idx = np.array([[i[-1] for i in inside]])
            if bounds.proves(lo_idx, hi_idx, actions[b : b + 1], relaxation)[0]:
                lo_j = mid
            else:
                hi_j = mid
        out[b] = levels[lo_j] if lo_j >= 0 else 0.0
    return out


def bench_tightness(n_states: int) -> None:
    print(f"\ntightness on the bundled models, l_inf, unit weights, {n_states} uniform states")
    print(f"{'model':<28}{'grid':<28}{'IBP/exact':>10}{'CROWN/exact':>12}")
    rng = np.random.default_rng(2)
    for name, path in bundled_models().items():
        policy = load(path)
        grid = policy.grid
        states = rng.uniform(grid.low_array, grid.high_array, (n_states, grid.n))
        exact = certify(
            policy, states, ThreatModel.for_policy(policy), CertifyOptions(Strategy.GLOBAL)
        ).radius
        finite = np.isfinite(exact) & (exact > 0)
        ratios = {
            r: np.median(one_shot_radius(policy, states[finite], r) / exact[finite])
            for r in Relaxation
        }
        print(
            f"{name:<28}{grid.describe()[:27]:<28}{ratios[Relaxation.IBP]:>10.2f}"
            f"{ratios[Relaxation.CROWN]:>12.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--search-states", type=int, default=20)
    parser.add_argument("--tightness-states", type=int, default=200)
    parser.add_argument(
        "--clock",
        choices=["wall", "cpu"],
        default="wall",
        help="wall time, or process CPU time (steadier on a shared machine)",
    )
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.perf_counter if args.clock == "wall" else time.process_time
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), float64 bounds, "
        f"clock: {args.clock}"
    )
    print(
        f"{'network':<16}{'batch':>6}{'IBP ms/box':>12}{'CROWN ms/box':>14}"
        f"{'CROWN/IBP':>11}{'ref CROWN':>11}{'IBP margin':>12}{'CROWN margin':>14}"
    )
    for name, act in [("4-64-64-2 relu", nn.ReLU), ("4-64-64-2 tanh", nn.Tanh)]:
        net = network(act, seed=0)
        bounds = NetworkBounds(net)
        for batch in (1, 256):
            centre = rng.normal(0, 1, (batch, 4))
            box = Box(centre - 0.05, centre + 0.05).float32_hull()
            with torch.no_grad():
                actions = net(torch.as_tensor(centre, dtype=torch.float32)).argmax(1).numpy()
            ms = {
                r: per_box_ms(bounds, box, actions, r, max(args.repeats, 50 // batch))
                for r in Relaxation
            }
            med = {
                r: float(np.median(bounds.margin_bounds(box, actions, r).min(axis=1)))
                for r in Relaxation
            }
            ibp, crown = ms[Relaxation.IBP], ms[Relaxation.CROWN]
            print(
                f"{name:<16}{batch:>6}{ibp:>12.3f}{crown:>14.3f}{crown / ibp:>11.2f}"
                f"{REFERENCE_MS[batch]:>11.2f}{med[Relaxation.IBP]:>12.4f}"
                f"{med[Relaxation.CROWN]:>14.4f}"
            )
    print("ref CROWN: auto_LiRPA's published figure (ms per box), not measured here.")
    if args.tightness_states:
        bench_tightness(args.tightness_states)
    if args.search_states:
        bench_search(args.search_states)


if __name__ == "__main__":
    main()
