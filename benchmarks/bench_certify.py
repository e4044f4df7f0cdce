"""Certification benchmarks: every figure is a ratio measured side by side in one run.

1. sweep throughput vs a bare batched forward pass of the same network over the same inputs
   (4-D grid, 32^4 = 1,048,576 cells); target >= 0.85;
2. the all-cell certificate map vs the sweep; target <= 0.5;
3. per-state certificates from the swept table vs the paper's literal procedure (enumerate
   every cell for each state), 10^4 states at 10^6 cells; target >= 100x. The literal procedure
   is timed on a subset of the states and compared per state;
4. local-strategy throughput (states per second) on an 11-D grid with 16 cells per dimension;
4b. the local strategy against the bab strategy (branch and bound over boxes of cells), on the
   same states in one run, each with its default per-state budgets, l_inf: the 11-D grid (16
   cells a dimension, MLP 64x64), a 27-D grid (16 cells a dimension, Ant size, MLP 64x64) and a
   Hopper-size policy (11-D, MLP 256x256). Per row: the exact share, the median radius, the
   median ``upper / radius`` (1 where exact, ``inf`` where no witness was found), states per
   second and the ratio of states per second to local's. The target on the 11-D grid is
   >= 95% of 200 states exact within the default budget at >= 10x local's states per second.
   The default seconds budget is wall-clock time, so on a loaded machine bab gets less work
   done per state; ``--bab-seconds inf --bab-boxes N --clock cpu`` gives rows that do not depend
   on the load;
5. plain policies (no abstraction layer), a 4-64-64-2 ReLU MLP on raw states: the time per state
   of one CROWN bound of the margins over the l_inf box ``s +- eps`` (what the certified interval's
   lower bound is built from) and of the whole certified lower bound (bisection over the radius
   with input splitting), at batch 1 and batch 256, beside the field's reference figure
   (auto_LiRPA's CROWN: about 4 ms a state at batch 1, 0.26 ms at batch 256 on this kind of
   CPU; a published figure, not measured here).

Run: ``python benchmarks/bench_certify.py [--hidden 64,64] [--repeats 3]``;
``--plain-only`` runs only part 5, ``--bab-only [--bab-states 200]`` only part 4b.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from sarob_audit import AbstractPolicy, Grid
from sarob_audit.certify import certify, sweep
from sarob_audit.certify.maps import certificate_map
from sarob_audit.certify.strategy import DEFAULT_CELL_BUDGET, CertifyOptions, Strategy
from sarob_audit.certify.sweep import cell_features_range
from sarob_audit.core.threat import ThreatModel

CLOCK = time.perf_counter


def timed(fn):
    t0 = CLOCK()
    result = fn()
    return CLOCK() - t0, result


def bare_forward(policy, feats, batch: int) -> None:
    with torch.inference_mode():
        for start in range(0, len(feats), batch):
            policy.net(feats[start : start + batch]).argmax(dim=1)


NORM_OF = {
    "inf": lambda gap: gap.max(axis=1),
    "2": lambda gap: np.sqrt((gap * gap).sum(axis=1)),
    "1": lambda gap: gap.sum(axis=1),
}


def literal_certificate(grid, lo, hi, actions, state, action, w, norm) -> float:
    """The paper's procedure: distance from the state to every cell, minimum over differing ones."""
    gap = np.maximum(0.0, np.maximum(lo - state, state - hi)) / w  # (N, n)
    dist = NORM_OF[norm](gap)
    other = actions != action
    return float(dist[other].min()) if other.any() else float("inf")


def bench_sweep_and_map(hidden, repeats) -> None:
    grid = Grid([-1.0] * 4, [1.0] * 4, 2 / 32)
    policy = AbstractPolicy.mlp(grid, hidden, 3, seed=0)
    feats = cell_features_range(grid, 0, grid.n_cells)  # precomputed inputs for the bare pass
    batch = 32**3  # the sweep's block size on this grid (one fixed leading index)
    sweep_ratio, map_ratio = [], []
    for _ in range(repeats):  # interleaved so drift hits both sides alike
        t_bare, _ = timed(lambda: bare_forward(policy, feats, batch))
        t_sweep, table = timed(lambda: sweep(policy))
        t_map, _ = timed(
            lambda table=table: certificate_map(table, ThreatModel.build(table.grid, "inf"))
        )
        sweep_ratio.append(t_bare / t_sweep)
        map_ratio.append(t_map / t_sweep)
    print(f"[sweep] grid {grid.describe()}, MLP hidden {hidden}, {repeats} interleaved repeats")
    print(
        f"  sweep throughput / bare forward throughput: median {statistics.median(sweep_ratio):.3f} "
        f"(runs {', '.join(f'{r:.3f}' for r in sweep_ratio)}); target >= 0.85"
    )
    print(
        f"  certificate map time / sweep time:          median {statistics.median(map_ratio):.3f} "
        f"(runs {', '.join(f'{r:.3f}' for r in map_ratio)}); target <= 0.5"
    )
    return policy, table


def bench_per_state(policy, table, n_states: int, n_literal: int, norm: str = "inf") -> None:
    grid = policy.grid
    rng = np.random.default_rng(0)
    states = rng.uniform(grid.low_array, grid.high_array, size=(n_states, grid.n))
    t_ours, certs = timed(
        lambda: certify(policy, states, ThreatModel.build(grid, norm), table=table)
    )
    idx = grid.unravel(np.arange(grid.n_cells))
    lo, hi = grid.cell_region(idx)
    flat = table.flat
    w = np.ones(grid.n)
    pick = states[:n_literal]
    t_lit, lit = timed(
        lambda: [
            literal_certificate(grid, lo, hi, flat, s, a, w, norm)
            for s, a in zip(pick, certs.actions[:n_literal])
        ]
    )
    assert np.allclose(lit, certs.radius[:n_literal], rtol=1e-9), (
        "literal and fast certificates disagree"
    )
    per_ours, per_lit = t_ours / n_states, t_lit / n_literal
    print(
        f"[per-state, {norm}] {n_states} states on {grid.n_cells:,} cells (literal on the first {n_literal})"
    )
    print(
        f"  ours {per_ours * 1e6:.1f} us/state, literal {per_lit * 1e3:.2f} ms/state: "
        f"speed-up {per_lit / per_ours:.0f}x (target >= 100x); results identical on the subset"
    )


def bench_local(n_states: int) -> None:
    grid = Grid([-1.0] * 11, [1.0] * 11, 2 / 16)  # 16^11 = 1.8e13 cells: far too many to sweep
    rng = np.random.default_rng(1)
    states = rng.uniform(-1, 1, size=(n_states, 11))
    for scale in (1.0, 10.0):  # first-layer weights x10: a finer decision boundary
        policy = AbstractPolicy.mlp(grid, (64, 64), 3, seed=0)
        with torch.no_grad():
            policy.net[0].weight.mul_(scale)
        for norm in ("inf", "2", "1"):
            t, certs = timed(
                lambda norm=norm, policy=policy: certify(
                    policy, states, ThreatModel.build(grid, norm), CertifyOptions("local")
                )
            )
            print(
                f"[local] 11-D grid {grid.n_cells:.2e} cells, MLP 64x64 (first layer x{scale:g}), {norm}: "
                f"{n_states / t:.1f} states/s, {int(certs.exact.sum())}/{n_states} exact "
                f"(others are lower bounds: cell budget {DEFAULT_CELL_BUDGET:,} per state); "
                f"cells evaluated per state: median {np.median(certs.cells_evaluated):.0f}, "
                f"max {certs.cells_evaluated.max():,}"
            )


#: The rows of part 4b: name, dimensions, hidden widths.
BAB_CASES = (
    ("11-D, MLP 64x64", 11, (64, 64)),
    ("27-D, MLP 64x64", 27, (64, 64)),
    ("11-D, MLP 256x256 (Hopper size)", 11, (256, 256)),
)


def _bab_row(name, certs, seconds, n_states, local_rate) -> str:
    exact = np.asarray(certs.exact, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        gap = np.where(exact, 1.0, certs.upper / certs.radius)
    rate = n_states / seconds
    ratio = "" if local_rate is None else f", {rate / local_rate:.2f}x local"
    return (
        f"  {name:<6} exact {int(exact.sum())}/{n_states} ({exact.mean():.0%}), median radius "
        f"{np.median(certs.radius):.4f}, median upper/radius {np.median(gap):.3g}, "
        f"{rate:.2f} states/s{ratio}"
    )


def bench_bab(n_states: int, seconds_budget: float | None, box_budget: int | None) -> None:
    for label, n, hidden in BAB_CASES:
        grid = Grid([-1.0] * n, [1.0] * n, 2 / 16)
        policy = AbstractPolicy.mlp(grid, hidden, 3, seed=0)
        states = np.random.default_rng(1).uniform(-1, 1, size=(n_states, n))
        threat = ThreatModel.build(grid, "inf")
        given = {"seconds_budget": seconds_budget, "box_budget": box_budget}
        bab = CertifyOptions(Strategy.BAB, **{k: v for k, v in given.items() if v is not None})
        print(
            f"[local vs bab] {label}, {grid.n_cells:.2e} cells, l_inf, {n_states} states "
            f"(bab budgets: {bab.cell_budget:,} cells, {bab.box_budget:,} boxes, "
            f"{bab.seconds_budget:g} s a state)"
        )
        args = (policy, states, threat)
        t_local, local = timed(lambda args=args: certify(*args, CertifyOptions("local")))
        t_bab, got = timed(lambda args=args, bab=bab: certify(*args, bab))
        local_rate = n_states / t_local
        print(_bab_row("local", local, t_local, n_states, None))
        print(_bab_row("bab", got, t_bab, n_states, local_rate))


#: auto_LiRPA CROWN on a 4-64-64-2 MLP, ms per state (a reference figure, not our measurement).
LIRPA_REFERENCE_MS = {1: 4.0, 256: 0.26}


def bench_plain(repeats: int) -> None:
    from sarob_audit import ObservationBox, PlainPolicy
    from sarob_audit.certify.plain_certifier import PlainCertifier, ball_box

    torch.set_num_threads(1)  # as certify() runs networks of this size
    policy = PlainPolicy.mlp(ObservationBox.vector(4), (64, 64), 2, seed=0)
    certifier = PlainCertifier(policy, ThreatModel.for_policy(policy, "inf"))
    rng = np.random.default_rng(0)
    for batch in (1, 256):
        states = rng.normal(size=(batch, 4))
        actions = policy.act(states)
        box = ball_box(states, np.full(batch, 0.05), certifier.threat.w)
        one = []
        for _ in range(repeats):
            t, _ = timed(lambda box=box, actions=actions: certifier.prover.proves(box, actions))
            one.append(t)
        n_lower = batch if batch == 1 else 32  # the whole lower bound on a subset at batch 256
        sub, sub_actions = states[:n_lower], actions[:n_lower]
        _, upper = certifier.upper_bounds(sub, sub_actions)  # the bracket, as certify() has it
        t_lower, (lower, boxes) = timed(
            lambda sub=sub, acts=sub_actions, upper=upper: certifier.lower_bounds(sub, acts, upper)
        )
        ref = LIRPA_REFERENCE_MS[batch]
        ms = 1e3 * statistics.median(one) / batch
        print(
            f"[plain] 4-64-64-2 ReLU, batch {batch}: one CROWN margin bound over the l_inf box "
            f"{ms:.3f} ms/state (reference, auto_LiRPA CROWN: about {ref:g} ms/state, quoted; "
            f"ratio ours/reference {ms / ref:.2f}); whole certified lower bound (bisection "
            f"in [0, upper], input splitting, {n_lower} states) "
            f"{1e3 * t_lower / n_lower:.1f} ms/state, {np.median(boxes):.0f} boxes/state median"
        )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--hidden", default="64,64", help="MLP hidden widths")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--states", type=int, default=10_000)
    parser.add_argument("--literal", type=int, default=50)
    parser.add_argument("--local-states", type=int, default=200)
    parser.add_argument("--plain-only", action="store_true", help="run only the plain rows")
    parser.add_argument("--bab-only", action="store_true", help="run only local against bab")
    parser.add_argument("--bab-states", type=int, default=200)
    parser.add_argument(
        "--bab-seconds", type=float, default=None, help="bab's seconds budget (default: its own)"
    )
    parser.add_argument(
        "--bab-boxes",
        type=int,
        default=None,
        help="bab's box budget (default: its own); with --bab-seconds inf and --clock cpu the "
        "bab rows do not depend on the machine's load",
    )
    parser.add_argument(
        "--clock",
        choices=["wall", "cpu"],
        default="wall",
        help="wall time, or process CPU time (steadier on a shared machine)",
    )
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.perf_counter if args.clock == "wall" else time.process_time
    print(f"clock: {args.clock}, torch threads: {torch.get_num_threads()}")
    if args.plain_only:
        bench_plain(args.repeats)
        return
    if args.bab_only:
        bench_bab(args.bab_states, args.bab_seconds, args.bab_boxes)
        return
    hidden = tuple(int(h) for h in args.hidden.split(","))
    policy, table = bench_sweep_and_map(hidden, args.repeats)
    for norm in ("inf", "2", "1"):
        bench_per_state(policy, table, args.states, args.literal, norm)
    bench_local(args.local_states)
    bench_bab(args.bab_states, args.bab_seconds, args.bab_boxes)
    bench_plain(args.repeats)


if __name__ == "__main__":
    main()
