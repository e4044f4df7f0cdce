"""Backend benchmarks: Ray with 2 workers against the local backend, side by side in one run.

1. fixed costs: starting a local Ray instance, the first task (a worker starts), one empty task
   on a warm instance, and the per-task overhead within a batch of empty tasks (also with the
   bundled policy as the shared object);
2. workload rows, each timed on both backends with interleaved repeats and printed as the
   ratio local time / Ray time (the speedup; 2.0 is the ceiling on 2 cores):
   * CPU-bound numpy units (sorting, single-threaded in numpy);
   * CPU-bound torch units (MLP forward passes; the local process keeps torch's default
     threads, as a local run does);
   * per-state certificates of the bundled model (local strategy: shards of states searched
     outwards), and per-state branch-and-bound certificates of the bundled Hopper model (11-D,
     where ``auto`` picks bab; a box budget and no seconds budget, so both backends stop at the
     same place);
   * a 20-episode PGD attack of the bundled model (with its random baseline row), each backend
     cutting the rows into blocks as it does by default (a whole row per block locally, blocks
     that fill the workers on Ray; every block size gives the same results), and locally in
     Ray's blocks for reference;
   * a small study: ``scripts/table1.py`` on the bundled Mountain Car pair with Table I's
     Gaussian and PGD settings (20 rows of short episodes, the sweeps and the certificates);
3. from what job size Ray pays off, derived from the measured fixed costs and speedup;
4. the peak memory of the calling process during a sweep on each backend, at two grid sizes,
   each in a fresh interpreter (``--memory``).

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


def row_certificates(local, ray_ex, repeats, units) -> float:
    from sarob_audit.certify.certificate import certify
    from sarob_audit.certify.strategy import CertifyOptions, Strategy

    policy = load(resolve_model(None))
    grid = policy.grid
    rng = np.random.default_rng(0)
    states = rng.uniform(grid.low_array, grid.high_array, size=(100 * units, grid.n))
    options = CertifyOptions(Strategy.LOCAL)
    ray_ex.map(empty_unit, list(range(4 * WORKERS)), shared=policy.clone())  # workers load torch

    def run(ex):
        return certify(policy, states, options=options, executor=ex).radius

    return _timed_rows(
        "per-state certificates", local, ray_ex, run, repeats,
        f"{len(states):,} states of the bundled model, local strategy",
    )  # fmt: skip


#: The bab row: states of the bundled Hopper model, boxes per state (no seconds budget).
BAB_STATES, BAB_BOXES = 64, 2_000


def row_bab_certificates(local, ray_ex, repeats, units) -> float:
    from sarob_audit.certify.certificate import certify
    from sarob_audit.certify.strategy import CertifyOptions, Strategy

    policy = load(resolve_model("hopper-ddpg-robust"))
    grid = policy.grid
    states = np.random.default_rng(0).uniform(grid.low_array, grid.high_array, (BAB_STATES, grid.n))
    options = CertifyOptions(Strategy.BAB, box_budget=BAB_BOXES, seconds_budget=float("inf"))
    ray_ex.map(empty_unit, list(range(4 * WORKERS)), shared=policy.clone())  # workers load torch

    def run(ex):
        certs = certify(policy, states, options=options, executor=ex)
        return np.stack([certs.radius, certs.upper])

    return _timed_rows(
        "per-state bab certificates", local, ray_ex, run, repeats,
        f"{BAB_STATES} uniform states of hopper-ddpg-robust (11-D), {BAB_BOXES:,} boxes each",
    )  # fmt: skip


def row_pgd_attack(local, ray_ex, repeats, units) -> float:
    """20-episode PGD: each backend cuts the rows as it would by default; the same results."""
    from sarob_audit.attacks.catalog import parse
    from sarob_audit.attacks.episodes import default_block

    policy = load(resolve_model(None))
    specs = parse("pgd", "eps=0.05")
    ray_block = default_block(20, rows=3, workers=ray_ex.workers)

    def run(ex, block=None):
        return _attack_json(policy, specs, ex, block)

    speedup = _timed_rows(
        "20-episode PGD attack", local, ray_ex, run, repeats,
        f"pgd eps=0.05 and its random baseline; local: one lockstep block of 20 per row (its "
        f"default), ray: blocks of {ray_block} (its default for {ray_ex.workers} workers)",
    )  # fmt: skip
    t_same = statistics.median(timed(lambda: run(local, ray_block))[0] for _ in range(repeats))
    print(
        f"  local in blocks of {ray_block}, as Ray cuts the rows (the same results): {t_same:.2f} s"
    )
    return speedup


#: The MuJoCo PGD row: Hopper episodes cut at this many steps (the attack and its consistency
#: check are the work; the full 1,000-step episodes only scale it).
HOPPER_STEPS = 200


def row_pgd_hopper(local, ray_ex, repeats, units) -> float:
    """20-episode PGD on the bundled Hopper model: more work per step than Mountain Car's."""
    import gymnasium

    from sarob_audit.attacks.catalog import parse
    from sarob_audit.attacks.episodes import default_block

    policy = load(resolve_model("hopper-ddpg-robust"))
    specs = parse("pgd", "eps=0.075,steps=10")
    ray_block = default_block(20, rows=3, workers=ray_ex.workers)

    def env():
        return gymnasium.make("Hopper-v5", max_episode_steps=HOPPER_STEPS)

    def run(ex):
        return _attack_json(policy, specs, ex, None, env=env, weights="std")

    return _timed_rows(
        "20-episode PGD attack, Hopper", local, ray_ex, run, repeats,
        f"pgd eps=0.075 (std units), 10 steps, and its random baseline on hopper-ddpg-robust, "
        f"episodes of {HOPPER_STEPS} steps; local: one block of 20 per row, ray: blocks of "
        f"{ray_block}",
    )  # fmt: skip


def _attack_json(policy, specs, executor, block, env=None, weights=None) -> str:
    from sarob_audit.attacks.report import attack_document
    from sarob_audit.attacks.run import run_attacks
    from sarob_audit.core.threat import ThreatModel
    from sarob_audit.serialize import dumps

    threat = ThreatModel.for_policy(policy, "inf", weights) if weights else None
    report = run_attacks(
        policy, specs, episodes=20, seed=0, executor=executor, block=block, env=env, threat=threat
    )
    doc = attack_document(report)
    doc.pop("timing")
    return dumps(doc)


#: The small study: the bundled Mountain Car pair through the paper's Table I settings (Gaussian
#: sigma 0.02/0.04/0.06, 50-step PGD eps 0.01/0.03/0.05, the random baselines: 10 rows per
#: model), short episodes, plus each model's sweep and certificates; as scripts/table1.py runs it.
STUDY_EPISODES, STUDY_MAX_STEPS = 4, 40


def row_small_study(local, ray_ex, repeats, units) -> float:
    import re
    import shutil
    import sys
    import tempfile
    from pathlib import Path

    from sarob_audit.models import bundled_dir

    repo = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(repo / "scripts"))
    import table1

    tmp = Path(tempfile.mkdtemp())
    suite = (repo / "attacks" / "table1-mountaincar.toml").read_text(encoding="utf-8")
    (tmp / "table1-mountaincar.toml").write_text(suite[: suite.index("# Not in the paper")])
    (tmp / "models").mkdir()
    for kind in ("nominal", "robust"):
        shutil.copy(bundled_dir() / f"mountaincar-dqn-{kind}.pt", tmp / "models")
    timing = re.compile(r"Wall time of this run|evaluated in \d+ s")

    def run(ex):
        table = table1.build_table(
            models=tmp / "models", suites=tmp, episodes=STUDY_EPISODES, seed=0,
            envs=("mountaincar",), max_steps=STUDY_MAX_STEPS, log=lambda *_: None, executor=ex,
        )  # fmt: skip
        md = table1.render_markdown(table)
        return "\n".join(line for line in md.splitlines() if not timing.search(line))

    try:
        return _timed_rows(
            "small study", local, ray_ex, run, min(repeats, 2),
            f"scripts/table1.py on the bundled Mountain Car pair, Table I's Gaussian and PGD "
            f"settings (20 rows), {STUDY_EPISODES} episodes of at most {STUDY_MAX_STEPS} steps",
        )  # fmt: skip
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _timed_rows(name, local, ray_ex, run, repeats, note) -> float:
    """Like :func:`side_by_side`, for a whole library call ``run(executor)``."""
    t_local, t_ray = [], []
    for _ in range(repeats):
        tl, want = timed(lambda: run(local))
        tr, got = timed(lambda: run(ray_ex))
        if not np.array_equal(np.asarray(want), np.asarray(got)):
            raise AssertionError(f"{name}: Ray results differ from local")
        t_local.append(tl)
        t_ray.append(tr)
    ratios = [a / b for a, b in zip(t_local, t_ray)]
    print(f"[{name}] {note}; results identical on both backends")
    print(
        f"  local {statistics.median(t_local):.2f} s, ray ({WORKERS} workers) "
        f"{statistics.median(t_ray):.2f} s; local/ray median {statistics.median(ratios):.2f}x "
        f"(runs {', '.join(f'{r:.2f}' for r in ratios)})"
    )
    return statistics.median(ratios)


#: Workload rows, in the order they print.
ROWS = [
    row_numpy_sort,
    row_torch_mlp,
    row_certificates,
    row_bab_certificates,
    row_pgd_attack,
    row_pgd_hopper,
    row_small_study,
]

#: One sweep in a fresh interpreter: prints the table's bytes and the peak RSS of the process.
SWEEP_CHILD = """
import resource, sys
from sarob_audit import AbstractPolicy, Grid
from sarob_audit.backends import executor_for
from sarob_audit.certify.sweep import sweep
k = int(sys.argv[2])
policy = AbstractPolicy.mlp(Grid([0.0] * 3, [1.0] * 3, 1.0 / k), (32,), 3, seed=0)
settings = {"num_cpus": 2} if sys.argv[1] == "ray" else {}
with executor_for(sys.argv[1], **settings) as ex:
    table = sweep(policy, executor=ex)
print(table.actions.nbytes, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""


def sweep_memory() -> None:
    import subprocess
    import sys

    print("[sweep memory] peak RSS of the calling process, 3-D grid, int8 table")
    for k in (128, 256):
        row = []
        for backend in ("local", "ray"):
            done = subprocess.run(
                [sys.executable, "-c", SWEEP_CHILD, backend, str(k)],
                capture_output=True, text=True, check=True,
            )  # fmt: skip
            table, peak = (int(v) for v in done.stdout.split()[-2:])
            row.append(f"{backend} {peak / 2**20:.0f} MB")
        print(f"  {k**3:>10,} cells (table {table / 2**20:.0f} MB): {', '.join(row)}")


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
        print(f"pays off: never at the measured speedup {speedup:.2f}x")
        return
    gain = 1 - 1 / speedup
    cold = (costs["start"] + costs["first"]) / gain
    print(f"pays off, at the measured speedup {speedup:.2f}x:")
    print(f"  starting Ray for the job: from about {cold:.1f} s of local work")
    print(
        f"  Ray already running: from about {1e3 * costs['single'] / gain:.0f} ms of local work, "
        f"split into tasks of more than {1e3 * costs['per_task'] / gain:.1f} ms each"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--units", type=int, default=16)
    parser.add_argument("--memory", action="store_true", help="Also measure a sweep's memory.")
    names = [row.__name__.removeprefix("row_") for row in ROWS]
    parser.add_argument(
        "--rows",
        default=",".join(names),
        help=f"comma-separated rows (default all: {', '.join(names)})",
    )
    args = parser.parse_args()
    chosen = args.rows.split(",")
    if not set(chosen) <= set(names):
        parser.error(f"--rows takes {', '.join(names)}")
    rows = [row for row in ROWS if row.__name__.removeprefix("row_") in chosen]
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    ray_ex, costs = fixed_costs()
    local = LocalExecutor()
    with ray_ex:
        speedups = {row.__name__: row(local, ray_ex, args.repeats, args.units) for row in rows}
        for name, speedup in speedups.items():
            print(f"[{name}]", end=" ")
            pays_off(costs, speedup)
        t_close, _ = timed(ray_ex.close)
    print(f"[fixed costs] shutdown of the local instance: {t_close:.2f} s")
    if args.memory:
        sweep_memory()
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
