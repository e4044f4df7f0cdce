"""The paper's Table V question on Mountain Car: how does the grid's granularity trade return
against robustness?

Three certificate-guided DQN policies are trained in-process with :mod:`sarob_audit.train`, one
per granularity, with the same seed, budget and robust objective; only the grid differs. Each
is then run through the Mountain Car Table I suite (``attacks/table1-mountaincar.toml``: clean
episodes, Gaussian noise, PGD with 50 steps) on the same seeded episodes, and the median exact
l_inf certificate over the states it visits is recorded::

    nice python scripts/granularity.py --episodes 20 --seed 0 --out docs/granularity.md

The default granularities are the environment's default grid (0.05, 0.005) and the grids with
cells twice as wide and half as wide. Certificates are distances in state units, so they compare
across grids even though each grid has its own cells.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sarob_audit.attacks import AttackReport, Suite, load_suite, run_attacks
from sarob_audit.certify.certificate import certify
from sarob_audit.certify.norms import Norm
from sarob_audit.core.checkpoint import save
from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.envs.defaults import default_grid, make_env
from sarob_audit.envs.rollout import collect_states
from sarob_audit.errors import SarobError, UsageError
from sarob_audit.progress import Progress, cli_progress
from sarob_audit.serialize import write_atomic
from sarob_audit.train.algorithms import Algorithm, TrainRequest, build_config, run
from sarob_audit.train.robust import RobustConfig

REPO = Path(__file__).resolve().parent.parent
SCRIPT = "scripts/granularity.py"
ENV_ID = "MountainCar-v0"
SUITE = REPO / "attacks" / "table1-mountaincar.toml"

#: Cell widths (position, velocity): twice as coarse, the default grid, twice as fine.
GRANULARITIES = ((0.1, 0.01), (0.05, 0.005), (0.025, 0.0025))

#: The certificate-guided objective every model trains with (Eq. 5 weight ``k`` and the
#: surrogate's target radius in l_inf state units).
ROBUST_K = 0.5
TARGET_RADIUS = RobustConfig().target_radius


@dataclass(frozen=True)
class GranularityRun:
    """One trained model and what it measured."""

    granularity: tuple[float, ...]
    """Cell widths per dimension, in state units."""
    grid: Grid
    """The grid the model was trained on."""
    report: AttackReport
    """Clean and attacked episodes (the suite's rows)."""
    median_certificate: float
    """Median exact l_inf certificate over the visited states, state units."""
    median_certificate_range: float
    """The same as a fraction of each dimension's range (the suite's units)."""
    states: int
    """Visited states the medians are over."""
    train_seconds: float
    """Wall time of training."""
    final_log: dict
    """The last training log row."""


@dataclass(frozen=True)
class GranularityTable:
    """Everything one run of the script measured."""

    command: str
    """The command line that produced it."""
    steps: int
    """Training budget of every model, environment steps."""
    seed: int
    """Training seed of every model; evaluation episode ``i`` is reset with ``seed + i``."""
    episodes: int
    """Evaluation episodes per row."""
    robust: RobustConfig
    """The robust objective of every model."""
    suite: Suite
    """The attack suite."""
    runs: tuple[GranularityRun, ...]
    """One per granularity, in the order given."""
    max_steps: int | None
    """Evaluation episode cap, if any."""
    seconds: float
    """Wall time of the whole run."""


def _env_arg(max_steps: int | None):
    if max_steps is None:
        return ENV_ID
    return lambda: make_env(ENV_ID, max_episode_steps=max_steps)


def train_one(granularity, *, steps: int, seed: int, robust: RobustConfig, progress: Progress):
    """One certificate-guided DQN on the given grid (the environment's tuned preset otherwise)."""
    request = TrainRequest(
        ENV_ID, Algorithm.DQN, steps=steps, granularity=tuple(granularity), robust=robust
    )
    config = build_config(request)
    return run(config, seed=seed, progress=progress)


def visited_certificates(
    policy: AbstractPolicy, episodes: int, seed: int, max_steps: int | None
) -> tuple[float, float, int]:
    """Median exact l_inf certificate over the clean episodes' states: state units and range."""
    roll = collect_states(policy, ENV_ID, episodes=episodes, seed=seed, max_steps=max_steps)
    state = float(np.median(certify(policy, roll.states, Norm.INF).radius))
    ranged = float(np.median(certify(policy, roll.states, Norm.INF, "range").radius))
    return state, ranged, len(roll.states)


def build_table(
    *,
    granularities=GRANULARITIES,
    steps: int | None = None,
    seed: int = 0,
    episodes: int = 20,
    robust: RobustConfig | None = None,
    max_steps: int | None = None,
    save_dir: Path | None = None,
    command: str = "",
    progress: Progress | None = None,
    log=print,
) -> GranularityTable:
    """Train and evaluate one model per granularity."""
    t0 = time.perf_counter()
    progress = progress or cli_progress(True)
    robust = (robust or RobustConfig(k=ROBUST_K, target_radius=TARGET_RADIUS)).validate()
    suite = load_suite(SUITE)
    grids = [default_grid(ENV_ID, g) for g in granularities]  # refuse a bad one before training
    runs = []
    budget = None
    for g, grid in zip(granularities, grids):
        log(f"granularity {g}: training ({grid.describe()}) ...")
        result = train_one(g, steps=steps, seed=seed, robust=robust, progress=progress)
        budget = result.steps
        policy = result.policy
        if save_dir is not None:
            save(
                policy,
                Path(save_dir) / f"mountaincar-dqn-robust-g{grid.shape[0]}x{grid.shape[1]}.pt",
            )
        log(f"granularity {g}: trained in {result.seconds:.0f} s, evaluating ...")
        report = run_attacks(
            policy,
            suite.specs,
            episodes=episodes,
            seed=seed,
            norm=suite.norm or Norm.INF,
            weights=suite.weights,
            env=_env_arg(max_steps),
            progress=progress,
            strict=False,
        )
        state, ranged, n = visited_certificates(policy, episodes, seed, max_steps)
        runs.append(
            GranularityRun(tuple(g), grid, report, state, ranged, n, result.seconds, result.final)
        )
    return GranularityTable(
        command=command,
        steps=int(budget or 0),
        seed=seed,
        episodes=episodes,
        robust=robust,
        suite=suite,
        runs=tuple(runs),
        max_steps=max_steps,
        seconds=time.perf_counter() - t0,
    )


# ------------------------------------------------------------------ Markdown
def _ms(mean: float, std: float) -> str:
    return f"{mean:.1f} ± {std:.1f}"


def _num(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.4g}"


def _row(cells) -> str:
    return "| " + " | ".join(cells) + " |"


def _g(g: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{x:g}" for x in g) + ")"


def _column(spec) -> str:
    if spec.kind.value == "gaussian":
        return f"Gaussian σ={spec.budget:g}"
    steps = getattr(spec.config, "steps", None)
    return f"{spec.kind.value.upper()} ε={spec.budget:g}" + (f" ({steps} steps)" if steps else "")


def render_markdown(t: GranularityTable) -> str:
    """The whole document (a pure function of the measurements)."""
    specs = t.suite.specs
    rc = t.robust
    lines = [
        "# Granularity against return and robustness (Mountain Car, DQN)",
        "",
        "Generated by:",
        "",
        "```console",
        f"$ {t.command}",
        "```",
        "",
        "The question of the paper's Table V (there: SAC on MuJoCo tasks at three granularities) "
        "asked on the cheapest system here: three certificate-guided DQN policies for "
        f"`{ENV_ID}`, trained in-process with `sarob_audit.train` with the same seed ({t.seed}), "
        f"the same budget ({t.steps:,} environment steps, the DQN preset otherwise) and the same "
        f"robust objective (k = {rc.k:g}, target radius {rc.target_radius:g} in "
        f"l_{Norm.parse(rc.norm).value} state units, margin {rc.margin:g}); only the grid differs.",
        "",
        f"Each model ran the suite `attacks/{t.suite.path.name}` on the same {t.episodes} seeded "
        f"episodes (episode i reset with seed {t.seed} + i). Budgets are a fraction of each grid "
        "dimension's range (the suite's `weights = \"range\"`); gradient attacks use straight-"
        "through (BPDA) gradients through the layer. Wall time of this run: "
        f"{t.seconds / 60:.1f} min.",
    ]
    if t.max_steps is not None:
        lines += [
            "",
            f"**Evaluation episodes were cut after {t.max_steps} steps: a quick look, "
            "not a result.**",
        ]
    header = [
        "granularity (position, velocity)",
        "grid",
        "w/o perturbation",
        *[_column(s) for s in specs],
    ]
    lines += [
        "",
        "## Returns (mean ± std over episodes)",
        "",
        _row(header),
        _row(["---"] * len(header)),
    ]
    for r in t.runs:
        cells = [_ms(r.report.clean.mean, r.report.clean.std)]
        cells += [_ms(x.mean, x.std) for x in r.report.results]
        lines.append(_row([_g(r.granularity), f"{r.grid.shape[0]}x{r.grid.shape[1]}", *cells]))
    lines += [
        "",
        "## Certificates",
        "",
        "Median exact l_inf certificate over the states each model visits in its clean episodes. "
        "A certificate is a distance in state units (the largest perturbation that cannot change "
        "the action), so it compares across grids although each grid has its own cells; the "
        "second column gives the same distance as a fraction of each dimension's range.",
        "",
        _row(
            [
                "granularity",
                "cells",
                "median certificate (state units)",
                "median certificate (fraction of range)",
                "states",
                "training time",
                "last-batch median certificate in training",
            ]
        ),
        _row(["---"] * 7),
    ]
    for r in t.runs:
        last = r.final_log.get("median_certificate", float("nan"))
        last = _num(last) if isinstance(last, float) else str(last)
        lines.append(
            _row(
                [
                    _g(r.granularity),
                    f"{r.grid.n_cells:,}",
                    _num(r.median_certificate),
                    _num(r.median_certificate_range),
                    str(r.states),
                    f"{r.train_seconds:.0f} s",
                    last,
                ]
            )
        )
    lines += ["", "## Sanity checks", ""]
    for r in t.runs:
        bad = sum(x.consistency.violations for x in r.report.rows if x.consistency)
        status = f"**{bad} CONSISTENCY VIOLATIONS (a bug)**" if bad else "no consistency violation"
        lines.append(
            f"- {_g(r.granularity)}: {status}; "
            + ("; ".join(r.report.warnings) if r.report.warnings else "no warning")
        )
    lines += ["", NOTES.rstrip()]
    return "\n".join(lines).rstrip() + "\n"


NOTES = """\
## Reading the table

- One seed per granularity: differences of a few points of return are within training noise.
  The paper reports the same trade-off for its MuJoCo tasks (a middle granularity best, the
  coarsest losing return even unperturbed); whether it holds here is what the rows show.
- A coarser grid makes each cell larger, so a policy that keeps one action over a region covers
  more of the state space per cell, but its action boundaries can only sit on coarse cell edges,
  and a state's certificate is never larger than the distance to the nearest edge where the
  action changes.
- The robust objective's target radius is the same distance in state units for every grid, so
  on the fine grid it spans more cells.
"""


# ------------------------------------------------------------------ command line
def _granularity(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected numbers such as 0.05,0.005, got {text!r}"
        ) from None
    if len(values) != 2 or not all(v > 0 and math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(
            f"expected two positive cell widths (position,velocity), got {text!r}"
        )
    return values


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20, help="evaluation episodes per row")
    p.add_argument("--seed", type=int, default=0, help="training seed; evaluation seeds seed + i")
    p.add_argument("--steps", type=int, default=None, help="training steps (default: the preset)")
    p.add_argument(
        "--granularity",
        type=_granularity,
        action="append",
        default=None,
        help="cell widths 'position,velocity'; repeat for each model "
        "(default: 0.1,0.01 0.05,0.005 0.025,0.0025)",
    )
    p.add_argument("--robust-k", type=float, default=ROBUST_K, help="weight of the nominal loss")
    p.add_argument(
        "--target-radius",
        type=float,
        default=TARGET_RADIUS,
        help="robust target radius, l_inf state units",
    )
    p.add_argument("--out", type=Path, default=Path("docs/granularity.md"), help="Markdown file")
    p.add_argument("--save-dir", type=Path, default=None, help="also save the trained models here")
    p.add_argument(
        "--max-steps", type=int, default=None, help="cap evaluation episodes (quick look)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars or status lines")
    return p


def main(argv: list[str] | None = None) -> int:
    """Train, evaluate and write the Markdown atomically; 0 on success, 1 on a consistency bug."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    torch.set_num_threads(1)
    try:
        if args.episodes < 1:
            raise UsageError(f"--episodes must be at least 1, got {args.episodes}")
        if args.max_steps is not None and args.max_steps < 1:
            raise UsageError(f"--max-steps must be at least 1, got {args.max_steps}")
        table = build_table(
            granularities=tuple(args.granularity or GRANULARITIES),
            steps=args.steps,
            seed=args.seed,
            episodes=args.episodes,
            robust=RobustConfig(k=args.robust_k, target_radius=args.target_radius),
            max_steps=args.max_steps,
            save_dir=args.save_dir,
            command=shlex.join(["python", SCRIPT, *argv]),
            progress=cli_progress(args.quiet),
            log=(lambda *_: None) if args.quiet else (lambda m: print(m, file=sys.stderr)),
        )
    except SarobError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    write_atomic(args.out, render_markdown(table))
    if not args.quiet:
        print(f"wrote {args.out}", file=sys.stderr)
    bugs = sum(x.consistency.violations for r in table.runs for x in r.report.rows if x.consistency)
    return 1 if bugs else 0


if __name__ == "__main__":
    sys.exit(main())
