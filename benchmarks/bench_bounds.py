"""Bound propagation benchmark: time per box of IBP and CROWN margin bounds, side by side.

A 4-64-64-2 ReLU MLP (and the same shape with tanh), boxes of radius 0.05 around random states,
at batch 1 and batch 256. The figure timed is what certification needs: a sound lower bound of
the margin ``out_a - out_j`` over each box (:meth:`NetworkBounds.margin_bounds`), with the float32
execution allowance and outward rounding included. Also printed, in one run: CROWN over IBP,
batch 256 over batch 1, and the median margin bound of each relaxation (tightness).

The issue's reference figure for auto_LiRPA's CROWN on this kind of CPU and network shape is
about 4 ms per box at batch 1 and 0.26 ms at batch 256; it is quoted, not measured here (the
library cannot be installed beside this torch).

Run: ``python benchmarks/bench_bounds.py [--repeats 5] [--threads 1]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from torch import nn

from sarob_audit.bounds import Box, NetworkBounds, Relaxation

CLOCK = time.perf_counter
REFERENCE_MS = {1: 4.0, 256: 0.26}  # auto_LiRPA CROWN, quoted in issue 12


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), float64 bounds")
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
    print("ref CROWN: auto_LiRPA's figure quoted in issue 12 (ms per box), not measured here.")


if __name__ == "__main__":
    main()
