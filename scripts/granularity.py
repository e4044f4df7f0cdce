"""The paper's Table V question on Mountain Car: how does the grid's granularity trade return
against robustness?

For each of three granularities a certificate-guided DQN policy (and, as a reference, a nominal
one) is trained in-process with :mod:`sarob_audit.train`, all with the same seed and budget and
the certificate-guided ones with the same robust objective; only the grid differs. Each model
is then run through the Mountain Car Table I suite (``attacks/table1-mountaincar.toml``
without its Robust Sarsa rows: clean episodes, Gaussian noise, PGD with 50 steps) on the same
seeded episodes, and the median exact l_inf certificate over the states it visits is recorded::

    nice python scripts/granularity.py --episodes 20 --seed 0 --out docs/granularity.md

The default granularities are the environment's default grid (0.05, 0.005) and the grids with
cells twice as wide and half as wide. Certificates are distances in state units, so they compare
across grids even though each grid has its own cells.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shlex
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from table1 import attack, cert, env_arg, median_certificates, ms, row, run_script, status_log

from sarob_audit.attacks import AttackKind, AttackReport, Suite, load_suite
from sarob_audit.certify.norms import Norm
from sarob_audit.certify.sweep import sweep
from sarob_audit.core.checkpoint import load, save
from sarob_audit.core.grid import Grid
from sarob_audit.core.threat import ThreatModel
from sarob_audit.envs.defaults import default_grid
from sarob_audit.models import DEFAULT_MODEL, bundled_models
from sarob_audit.progress import Progress, cli_progress
from sarob_audit.train.algorithms import Algorithm, TrainRequest, build_config, run
from sarob_audit.train.robust import RobustConfig

REPO = Path(__file__).resolve().parent.parent
SCRIPT = "scripts/granularity.py"
ENV_ID = "MountainCar-v0"
SUITE = REPO / "attacks" / "table1-mountaincar.toml"

#: Cell widths (position, velocity): twice as coarse, the default grid, twice as fine.
GRANULARITIES = ((0.1, 0.01), (0.05, 0.005), (0.025, 0.0025))

#: The certificate-guided objective: the one the bundled default model recorded in its checkpoint
#: (Eq. 5 weight ``k``, the surrogate's target radius in l_inf state units, margin and ramp).
BUNDLED_ROBUST = RobustConfig.from_record(load(bundled_models()[DEFAULT_MODEL]).info["robust"])


@dataclass(frozen=True)
class GranularityRun:
    """One trained model and what it measured."""

    granularity: tuple[float, ...]
    """Cell widths per dimension, in state units."""
    grid: Grid
    """The grid the model was trained on."""
    k: float
    """Weight of the nominal loss it trained with (1: nominal, below 1: certificate-guided)."""
    actions_used: int
    """Distinct actions over every cell of the grid (1: the policy collapsed to one action)."""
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
    """The robust objective of every certificate-guided model."""
    nominal: bool
    """Whether a nominal (k = 1) reference was trained per granularity too."""
    suite: Suite
    """The attack suite."""
    runs: tuple[GranularityRun, ...]
    """Per granularity in the order given: the certificate-guided model, then the nominal one."""
    max_steps: int | None
    """Evaluation episode cap, if any."""
    seconds: float
    """Wall time of the whole run."""


def train_one(granularity, *, steps: int, seed: int, robust: RobustConfig, progress: Progress):
    """One DQN on the given grid with ``robust`` (the environment's tuned preset otherwise)."""
    request = TrainRequest(
        ENV_ID, Algorithm.DQN, steps=steps, granularity=tuple(granularity), robust=robust
    )
    config = build_config(request)
    return run(config, seed=seed, progress=progress)


def build_table(
    *,
    granularities=GRANULARITIES,
    steps: int | None = None,
    seed: int = 0,
    episodes: int = 20,
    robust: RobustConfig | None = None,
    nominal: bool = True,
    max_steps: int | None = None,
    save_dir: Path | None = None,
    command: str = "",
    progress: Progress | None = None,
    log=print,
) -> GranularityTable:
    """Train and evaluate one certificate-guided model (and a nominal one) per granularity."""
    t0 = time.perf_counter()
    progress = progress or cli_progress(True)
    robust = (robust or BUNDLED_ROBUST).validate()
    objectives = [robust] + ([RobustConfig(k=1.0)] if nominal else [])
    suite = load_suite(SUITE)
    suite = dataclasses.replace(
        suite, specs=tuple(s for s in suite.specs if s.kind is not AttackKind.RS)
    )
    grids = [default_grid(ENV_ID, g) for g in granularities]  # refuse a bad one before training
    runs = []
    budget = None
    for g, grid in zip(granularities, grids):
        for objective in objectives:
            name = _model_name(grid, objective.k)
            log(f"{name}: training on {grid.describe()} ...")
            result = train_one(g, steps=steps, seed=seed, robust=objective, progress=progress)
            budget = result.steps
            if save_dir is not None:
                save(result.policy, Path(save_dir) / f"{name}.pt")
            log(f"{name}: trained in {result.seconds:.0f} s, evaluating ...")
            runs.append(
                evaluate(result, g, grid, objective.k, suite, episodes, seed, max_steps, progress)
            )
    return GranularityTable(
        command=command,
        steps=int(budget or 0),
        seed=seed,
        episodes=episodes,
        robust=robust,
        nominal=nominal,
        suite=suite,
        runs=tuple(runs),
        max_steps=max_steps,
        seconds=time.perf_counter() - t0,
    )


def _model_name(grid: Grid, k: float) -> str:
    kind = "nominal" if k >= 1.0 else "robust"
    return f"mountaincar-dqn-{kind}-g{grid.shape[0]}x{grid.shape[1]}"


def evaluate(result, g, grid, k, suite, episodes, seed, max_steps, progress) -> GranularityRun:
    """The suite's attacks, the visited states' certificates and the actions the grid uses."""
    policy = result.policy
    env = env_arg(ENV_ID, max_steps)
    report = attack(policy, suite.specs, suite, episodes, seed, env, progress)
    threats = [ThreatModel.for_policy(policy), ThreatModel.for_policy(policy, Norm.INF, "range")]
    (state, ranged), n = median_certificates(
        policy, ENV_ID, threats, episodes=episodes, seed=seed, max_steps=max_steps
    )
    used = len(np.unique(sweep(policy).actions))
    return GranularityRun(
        tuple(g), grid, k, used, report, state, ranged, n, result.seconds, result.final
    )


# ------------------------------------------------------------------ Markdown
def _g(g: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{x:g}" for x in g) + ")"


def _column(spec) -> str:
    if spec.kind.value == "gaussian":
        return f"Gaussian σ={spec.budget:g}"
    steps = getattr(spec.config, "steps", None)
    return f"{spec.kind.value.upper()} ε={spec.budget:g}" + (f" ({steps} steps)" if steps else "")


def _objective(r: GranularityRun) -> str:
    return "nominal (k = 1)" if r.k >= 1.0 else f"SaRob (k = {r.k:g})"


def _intro(t: GranularityTable) -> list[str]:
    rc = t.robust
    models = (
        "a certificate-guided and a nominal DQN policy"
        if t.nominal
        else ("a certificate-guided DQN policy")
    )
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
        f"asked on the cheapest system here. For each granularity, {models} for `{ENV_ID}` were "
        "trained in-process with `sarob_audit.train`, all with the same seed "
        f"({t.seed}) and budget ({t.steps:,} environment steps, the DQN preset otherwise); the "
        f"certificate-guided ones with the same robust objective (k = {rc.k:g}, target radius "
        f"{rc.target_radius:g} in l_{Norm.parse(rc.norm).value} state units, margin "
        f"{rc.margin:g}, radius ramped from 0 over {rc.ramp_start:.0%} to {rc.ramp_end:.0%} of the "
        f"steps). Only the grid differs"
        + (", and the nominal models (k = 1) show what the grid alone does." if t.nominal else "."),
        "",
        f"Each model ran the Gaussian and PGD rows of the suite `attacks/{t.suite.path.name}` "
        "(its Robust Sarsa rows are left out: they would train a critic per model) on the same "
        f"{t.episodes} seeded "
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
    return lines


def _returns(t: GranularityTable) -> list[str]:
    header = ["granularity (position, velocity)", "grid", "objective", "w/o perturbation"]
    header += [_column(s) for s in t.suite.specs]
    lines = ["## Returns (mean ± std over episodes)", "", row(header), row(["---"] * len(header))]
    for r in t.runs:
        cells = [_g(r.granularity), f"{r.grid.shape[0]}x{r.grid.shape[1]}", _objective(r)]
        cells.append(ms(r.report.clean.mean, r.report.clean.std))
        cells += [ms(x.mean, x.std) for x in r.report.results]
        lines.append(row(cells))
    return lines


def _certificates(t: GranularityTable) -> list[str]:
    header = [
        "granularity",
        "cells",
        "objective",
        "median certificate (state units)",
        "median certificate (fraction of range)",
        "states",
        "actions used on the grid",
        "training time",
    ]
    lines = [
        "## Certificates",
        "",
        "Median exact l_inf certificate over the states each model visits in its clean episodes. "
        "A certificate is a distance in state units (the largest perturbation that cannot change "
        "the action), so it compares across grids although each grid has its own cells; the "
        "next column gives the same distance as a fraction of each dimension's range. `inf` "
        "means no cell of the grid has another action: a policy that uses one action everywhere "
        "(see the actions column) is trivially robust and useless.",
        "",
        row(header),
        row(["---"] * len(header)),
    ]
    for r in t.runs:
        lines.append(
            row(
                [
                    _g(r.granularity),
                    f"{r.grid.n_cells:,}",
                    _objective(r),
                    cert(r.median_certificate),
                    cert(r.median_certificate_range),
                    str(r.states),
                    str(r.actions_used),
                    f"{r.train_seconds:.0f} s",
                ]
            )
        )
    return lines


def _sanity(t: GranularityTable) -> list[str]:
    lines = ["## Sanity checks", ""]
    for r in t.runs:
        bad = sum(x.consistency.violations for x in r.report.rows if x.consistency)
        status = f"**{bad} CONSISTENCY VIOLATIONS (a bug)**" if bad else "no consistency violation"
        warnings = "; ".join(r.report.warnings) if r.report.warnings else "no warning"
        lines.append(f"- {_g(r.granularity)}, {_objective(r)}: {status}; {warnings}")
    return lines


def _radius_note(t: GranularityTable) -> str:
    """How many cells the target radius spans on each grid, per dimension."""
    r = t.robust.target_radius
    spans = []
    for g in dict.fromkeys(x.granularity for x in t.runs):
        spans.append(f"{_g(tuple(round(r / x, 3) for x in g))} on the {_g(g)} grid")
    return (
        f"- The robust target radius ({r:g}) is the same distance in state units for every grid, "
        "so it spans a different number of cells on each (position, velocity): "
        + ", ".join(spans)
        + ". The DQN preset was tuned on the default grid only."
    )


def render_markdown(t: GranularityTable) -> str:
    """The whole document (a pure function of the measurements)."""
    parts = [
        _intro(t),
        _returns(t),
        _certificates(t),
        _sanity(t),
        [NOTES.rstrip(), _radius_note(t)],
    ]
    return "\n\n".join("\n".join(p) for p in parts).rstrip() + "\n"


NOTES = """\
## Reading the table

- One seed per model: differences of a few points of return are within training noise.
  The paper reports a trade-off for its MuJoCo tasks (the middle granularity best, the coarsest
  losing return even unperturbed); whether something like it holds here is what the rows show.
- A state's certificate is its distance to the nearest cell with another action. On a coarse
  grid the action can only change at coarse cell edges, so same-action regions come in larger
  blocks; on a fine grid the policy can follow the task more closely but has more cells whose
  actions may disagree with their neighbours.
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
    p.add_argument(
        "--robust-k", type=float, default=BUNDLED_ROBUST.k, help="weight of the nominal loss"
    )
    p.add_argument(
        "--target-radius",
        type=float,
        default=BUNDLED_ROBUST.target_radius,
        help="robust target radius, l_inf state units",
    )
    p.add_argument(
        "--no-nominal",
        action="store_true",
        help="skip the nominal (k = 1) reference model of each granularity",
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

    def build() -> GranularityTable:
        return build_table(
            granularities=tuple(args.granularity or GRANULARITIES),
            steps=args.steps,
            seed=args.seed,
            episodes=args.episodes,
            robust=replace(BUNDLED_ROBUST, k=args.robust_k, target_radius=args.target_radius),
            nominal=not args.no_nominal,
            max_steps=args.max_steps,
            save_dir=args.save_dir,
            command=shlex.join(["python", SCRIPT, *argv]),
            progress=cli_progress(args.quiet),
            log=status_log(args.quiet),
        )

    def bugs(t: GranularityTable) -> int:
        return sum(x.consistency.violations for r in t.runs for x in r.report.rows if x.consistency)

    return run_script(args, build, render_markdown, bugs)


if __name__ == "__main__":
    sys.exit(main())
