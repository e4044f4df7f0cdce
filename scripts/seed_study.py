"""Retrain every bundled nominal / certificate-guided pair with other seeds and measure each.

The bundled pairs are one training draw each (seed 0). This script reruns each bundled model's
recorded training command (its provenance) with only ``--seed`` and ``--out`` changed, then
measures every model exactly as ``scripts/bundled_results.py`` does (greedy episodes with the
same seeds for both models of a pair, exact l_inf certificates with unit weights over the
visited states), and writes one row per pair and seed. The seed-0 rows are the bundled
checkpoints themselves, not retrained::

    python scripts/seed_study.py --seeds 1,2,3,4 --jobs 2 --out docs/seeds.md

Checkpoints go to a temporary folder (``--workdir`` keeps them). Each training run is one
unit of work: a separate ``python -m sarob_audit.cli train`` process that returns its
checkpoint's bytes and its log, and each model's measurement is another. With the default
``--backend local`` the runs go ``--jobs`` at a time on this machine and the measurements one
after the other; with ``--backend ray`` (``--ray-address``, or ``RAY_ADDRESS``) every run and
every measurement is a Ray task, gathered in order, so the page is the same::

    python scripts/seed_study.py --seeds 1,2,3,4 --backend ray --out docs/seeds.md
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import bundled_results
import numpy as np
from bundled_results import (
    Measured,
    emit,
    fmt,
    generated_by,
    measure,
    median_ratio,
    pairs_of,
    return_kept,
)

from sarob_audit.backends import Backend, LocalExecutor
from sarob_audit.backends.options import add_backend_options, open_backend
from sarob_audit.core.checkpoint import load
from sarob_audit.errors import SarobError, UsageError
from sarob_audit.models import bundled_models

SCRIPT = "scripts/seed_study.py"

#: Modules whose functions are units of work; Ray workers get them by value (they cannot import
#: the scripts folder by name).
SENT = (bundled_results, sys.modules[__name__])


def reseeded(command: str, seed: int, out: Path) -> list[str]:
    """A recorded ``sarob-audit train`` command with its seed and output replaced."""
    argv = shlex.split(command)
    if argv[:2] != ["sarob-audit", "train"] or "--seed" not in argv or "--out" not in argv:
        raise UsageError(f"not a recorded training command with --seed and --out: {command!r}")
    argv[argv.index("--seed") + 1] = str(seed)
    argv[argv.index("--out") + 1] = str(out)
    return [sys.executable, "-m", "sarob_audit.cli", *argv[1:]]


@dataclass(frozen=True)
class TrainingRun:
    """One seeded training run (a unit of work)."""

    command: str
    """The model's recorded ``sarob-audit train`` command."""
    seed: int
    """The training seed that replaces the recorded one."""


@dataclass(frozen=True)
class Trained:
    """What a training run gave back."""

    checkpoint: bytes
    """The checkpoint file's bytes (empty when the run failed)."""
    log: str
    """Its standard output and error."""
    returncode: int
    """The process's exit status."""
    argv: tuple[str, ...]
    """The command it ran (its ``--out`` a temporary file where it ran)."""


def train_unit(_shared, run: TrainingRun) -> Trained:
    """Train one model in a separate process wherever this runs; its checkpoint comes back."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "model.pt"
        argv = reseeded(run.command, run.seed, out)
        done = subprocess.run(argv, capture_output=True, text=True, check=False)
        data = out.read_bytes() if done.returncode == 0 and out.exists() else b""
    return Trained(data, done.stdout + done.stderr, done.returncode, tuple(argv))


def measure_unit(settings: tuple[int, int], model: tuple[str, bytes]) -> Measured:
    """``measure`` of one checkpoint given by its bytes (episodes, first episode seed)."""
    name, data = model
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{name}.pt"
        path.write_bytes(data)
        return measure(name, path, *settings)


def train_all(executor, runs: list[TrainingRun], jobs: int) -> list[Trained]:
    """Every run, in order: ``jobs`` processes at a time here, or one task each on Ray."""
    if isinstance(executor, LocalExecutor) and jobs > 1:
        with ThreadPoolExecutor(jobs) as pool:
            return list(pool.map(lambda run: train_unit(None, run), runs))
    return executor.map(train_unit, runs)


def keep(trained: Trained, out: Path) -> None:
    """Write a run's checkpoint and log beside each other; a failed run is one error line."""
    log = out.with_suffix(".log")
    log.write_text(trained.log, encoding="utf-8")
    if trained.returncode != 0 or not trained.checkpoint:
        raise SarobError(
            f"training failed (exit {trained.returncode}), see {log}: {shlex.join(trained.argv)}"
        )
    out.write_bytes(trained.checkpoint)


def render(
    rows: list[tuple[str, int, Measured, Measured]], args, arguments: str, seconds: float
) -> str:
    command = f"python {SCRIPT} {arguments}".strip()
    lines = [
        *generated_by("Bundled pairs across training seeds", command),
        "Each bundled model's recorded training command was rerun with only `--seed` (and the "
        "output file) changed; seed 0 is the bundled checkpoint itself. Every model ran "
        f"{args.episodes} greedy episodes (episode i reset with seed {args.episode_seed} + i, the "
        "same for both models of a pair), and certificates are exact l_inf radii with unit "
        'weights over the visited states, as in [results.md](results.md). "Kept" means the '
        "robust return is within 10% of the nominal one (or 10 reward units). Wall time of this "
        f"run: {seconds / 60:.1f} min.",
        "",
        "| pair | seed | nominal return | robust return | kept | nominal median cert. | "
        "robust median cert. | ratio |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    summary: dict[str, list[tuple[float, bool]]] = {}
    for prefix, seed, nom, rob in rows:
        ratio = median_ratio(nom, rob)
        kept = return_kept(nom.returns.mean(), rob.returns.mean())
        summary.setdefault(prefix, []).append((ratio, kept))
        lines.append(
            f"| {prefix} | {seed}{' (bundled)' if seed == 0 else ''} | "
            f"{nom.returns.mean():.1f} ± {nom.returns.std():.1f} | "
            f"{rob.returns.mean():.1f} ± {rob.returns.std():.1f} | {'yes' if kept else 'no'} | "
            f"{fmt(nom.median)} | {fmt(rob.median)} | {fmt(ratio, 3)}x |"
        )
    lines += [
        "",
        "## Per pair",
        "",
        "| pair | seeds | median-certificate ratio: min / median / max | ratio >= 1.5x | "
        "return kept | both |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for prefix, results in summary.items():
        ratios = np.array([r for r, _ in results])
        kept = [k for _, k in results]
        both = sum(k and r >= 1.5 for r, k in results)
        lines.append(
            f"| {prefix} | {len(results)} | {fmt(ratios.min(), 3)}x / "
            f"{fmt(float(np.median(ratios)), 3)}x / {fmt(ratios.max(), 3)}x | "
            f"{int((ratios >= 1.5).sum())} of {len(results)} | {sum(kept)} of {len(results)} | "
            f"{both} of {len(results)} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Train, measure and write the page atomically; 0 on success, the error's code on bad input."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,2", help="training seeds besides the bundled 0")
    parser.add_argument(
        "--pairs", default=None, help="comma-separated pair prefixes (default: all)"
    )
    parser.add_argument(
        "--models", type=Path, default=None, help="folder of pairs (default: bundled)"
    )
    parser.add_argument("--jobs", type=int, default=2, help="training processes at a time")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--episode-seed", type=int, default=0)
    parser.add_argument("--workdir", type=Path, default=None, help="keep checkpoints here")
    parser.add_argument("--out", type=Path, default=None, help="Markdown file (default: stdout)")
    add_backend_options(parser)
    args = parser.parse_args(argv)
    try:
        text = study(args, " ".join(shlex.quote(a) for a in argv))
    except SarobError as err:
        print(f"error: {err}", file=sys.stderr)
        return err.exit_code
    emit(text, args.out)
    return 0


def study(args, arguments: str) -> str:
    try:
        seeds = sorted({int(s) for s in args.seeds.split(",") if s.strip()} - {0})
    except ValueError:
        raise UsageError(f"--seeds must be comma-separated integers, got {args.seeds!r}") from None
    if not seeds:
        raise UsageError("--seeds names no seed besides the bundled 0")
    if args.jobs < 1 or args.episodes < 1:
        raise UsageError(
            f"--jobs and --episodes must be at least 1, got {args.jobs}, {args.episodes}"
        )
    models = (
        bundled_models()
        if args.models is None
        else {p.stem: p for p in sorted(args.models.glob("*.pt"))}
    )
    known = pairs_of(models)
    prefixes = known if args.pairs is None else args.pairs.split(",")
    unknown = [p for p in prefixes if p not in known]
    if unknown or not prefixes:
        raise UsageError(
            f"no pair {unknown[0] if unknown else ''!r}; pairs: {', '.join(known) or 'none'}"
        )
    t0 = time.perf_counter()
    with open_backend(args, send=SENT) as executor, tempfile.TemporaryDirectory() as tmp:
        work = args.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)

        def path(prefix: str, kind: str, seed: int) -> Path:
            if seed == 0:
                return models[f"{prefix}-{kind}"]
            return work / f"{prefix}-{kind}-{seed}.pt"

        runs, outs = [], []  # every model to train, and where its checkpoint goes
        for prefix in prefixes:
            for kind in ("nominal", "robust"):
                command = str(load(models[f"{prefix}-{kind}"]).info.get("command", ""))
                for seed in seeds:
                    reseeded(command, seed, work / "check.pt")  # a bad command fails here
                    runs.append(TrainingRun(command, seed))
                    outs.append(path(prefix, kind, seed))
        where = "as Ray tasks" if args.backend is Backend.RAY else f"{args.jobs} at a time"
        print(f"training {len(runs)} models, {where} ...", file=sys.stderr)
        for trained, out in zip(train_all(executor, runs, args.jobs), outs):
            keep(trained, out)
        order = [(prefix, seed) for prefix in prefixes for seed in [0, *seeds]]
        names = [
            (f"{prefix}-{kind}", path(prefix, kind, seed).read_bytes())
            for prefix, seed in order
            for kind in ("nominal", "robust")
        ]
        print(f"measuring {len(names)} models ...", file=sys.stderr)
        measured = executor.map(measure_unit, names, shared=(args.episodes, args.episode_seed))
        rows = [
            (prefix, seed, measured[2 * i], measured[2 * i + 1])
            for i, (prefix, seed) in enumerate(order)
        ]
    return render(rows, args, arguments, time.perf_counter() - t0)


if __name__ == "__main__":
    sys.exit(main())
