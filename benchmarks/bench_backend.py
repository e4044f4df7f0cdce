"""Backend benchmarks: Ray with 2 workers against the local backend, side by side in one run.

1. fixed costs: starting a local Ray instance, the first task (a worker starts), one empty task
   on a warm instance, and the per-task overhead within a batch of empty tasks (also with the
   bundled policy as the shared object);
2. workload rows, each timed on both backends with interleaved repeats and printed as the
   ratio local time / Ray time (the speedup; 2.0 is the ceiling on 2 cores):
   * CPU-bound numpy units (sorting, single-threaded in numpy);
   * CPU-bound torch units (MLP forward passes; the local process keeps torch's default
     threads, as a local run does);
3. from what job size Ray pays off, derived from the measured fixed costs and speedup.

Speedups need the cores to themselves: the load average is printed before and after.

Every workload row is a function ``row(local, ray_ex, repeats) -> None`` listed in ``ROWS``.

Run from the repository root: ``python benchmarks/bench_backend.py [--repeats 3] [--units 16]`` (needs the ``ray`` extra).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch
from torch import nn

from sarob_audit.backends import LocalExecutor
from sarob_audit.backends.ray import RayExecutor
from sarob_audit.core.checkpoint import load
from sarob_audit.models import resolve_model

CLOCK = time.perf_counter
WORKERS = 2


def timed(fn):
    t0 = CLOCK()
    result = fn()
    return CLOCK() - t0, result


def empty_unit(shared, unit):
    return unit


def sort_unit(n: int, seed: int) -> float:
    """Sort ``n`` seeded normals; returns a checksum so both backends can be compared."""
    values = np.sort(np.random.default_rng(seed).normal(size=n))
    return float(values[:: n // 100].sum())


def mlp_unit(net: nn.Module, seed: int) -> np.ndarray:
    """Actions of 65,536 seeded inputs through ``net`` (argmax), counted per action."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(1 << 16, 8, generator=gen)  # (B, 8)
    with torch.inference_mode():
        actions = net(x).argmax(dim=1)  # (B,)
    return np.bincount(actions.numpy(), minlength=4)


def side_by_side(name, local, ray_ex, fn, units, shared, repeats, work_note) -> float:
    """Interleaved timings of one workload on both backends; prints and returns the speedup."""
    ray_ex.map(fn, units[:WORKERS] * 2, shared=shared)  # warm every worker (imports, caches)
    t_local, t_ray = [], []
    for _ in range(repeats):
        tl, want = timed(lambda: local.map(fn, units, shared=shared))
        tr, got = timed(lambda: ray_ex.map(fn, units, shared=shared))
        if not all(np.array_equal(a, b) for a, b in zip(want, got)):
            raise AssertionError(f"{name}: Ray results differ from local")
        t_local.append(tl)
        t_ray.append(tr)
    ratios = [a / b for a, b in zip(t_local, t_ray)]
    print(f"[{name}] {len(units)} units, {work_note}; results identical on both backends")
    print(
        f"  local {statistics.median(t_local):.2f} s, ray ({WORKERS} workers) "
        f"{statistics.median(t_ray):.2f} s; local/ray median {statistics.median(ratios):.2f}x "
        f"(runs {', '.join(f'{r:.2f}' for r in ratios)})"
    )
    return statistics.median(ratios)


def row_numpy_sort(local, ray_ex, repeats, units) -> float:
    n = 2_000_000
    return side_by_side(
        "numpy units", local, ray_ex, sort_unit, list(range(units)), n, repeats,
        f"each sorts {n:,} seeded normals",
    )  # fmt: skip


def row_torch_mlp(local, ray_ex, repeats, units) -> float:
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(8, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
                        nn.Linear(256, 4))  # fmt: skip
    return side_by_side(
        "torch units", local, ray_ex, mlp_unit, list(range(units)), net, repeats,
        f"each an MLP 8-256-256-4 on 65,536 inputs (local torch threads: "
        f"{torch.get_num_threads()})",
    )  # fmt: skip


#: Workload rows, in the order they print.
ROWS = [row_numpy_sort, row_torch_mlp]


def fixed_costs() -> tuple[RayExecutor, dict[str, float]]:
    """Start a local instance and time it, its first task and empty tasks when warm."""
    t_start, ray_ex = timed(lambda: RayExecutor(num_cpus=WORKERS))
    t_first, _ = timed(lambda: ray_ex.map(empty_unit, [0]))
    ray_ex.map(empty_unit, list(range(4 * WORKERS)))  # every worker started
    singles = [timed(lambda: ray_ex.map(empty_unit, [0]))[0] for _ in range(50)]
    batch = 1000
    t_batch, _ = timed(lambda: ray_ex.map(empty_unit, list(range(batch))))
    policy = load(resolve_model(None))
    ray_ex.map(empty_unit, list(range(4 * WORKERS)), shared=policy.clone())  # workers load torch
    t_policy, _ = timed(lambda: ray_ex.map(empty_unit, list(range(batch)), shared=policy))
    costs = {
        "start": t_start,
        "first": t_first,
        "single": statistics.median(singles),
        "per_task": t_batch / batch,
        "per_task_policy": t_policy / batch,
    }
    print(f"[fixed costs] local Ray instance with {WORKERS} CPUs")
    print(f"  start (ray.init of a new local instance):  {costs['start']:.2f} s")
    print(f"  first task (a worker process starts):      {costs['first']:.2f} s")
    print(f"  one empty task on a warm instance (median of 50): {1e3 * costs['single']:.2f} ms")
    print(f"  per task within {batch} empty tasks:        {1e3 * costs['per_task']:.3f} ms")
    print(
        f"  the same with the bundled policy shared:   {1e3 * costs['per_task_policy']:.3f} ms "
        "(put once, read once per worker)"
    )
    return ray_ex, costs


def pays_off(costs: dict[str, float], speedup: float) -> None:
    """Work ``W`` (local seconds) pays off on Ray when ``W > W / speedup + overhead``."""
    if speedup <= 1:
        print(f"[pays off] never at the measured speedup {speedup:.2f}x")
        return
    gain = 1 - 1 / speedup
    cold = (costs["start"] + costs["first"]) / gain
    print(f"[pays off] at the measured speedup {speedup:.2f}x:")
    print(f"  starting Ray for the job: from about {cold:.1f} s of local work")
    print(
        f"  Ray already running: from about {1e3 * costs['single'] / gain:.0f} ms of local work, "
        f"split into tasks of more than {1e3 * costs['per_task'] / gain:.1f} ms each"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--units", type=int, default=16)
    args = parser.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    ray_ex, costs = fixed_costs()
    local = LocalExecutor()
    with ray_ex:
        speedups = [row(local, ray_ex, args.repeats, args.units) for row in ROWS]
        pays_off(costs, min(speedups))
        t_close, _ = timed(ray_ex.close)
    print(f"[fixed costs] shutdown of the local instance: {t_close:.2f} s")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
