"""Reproduce the SaRob paper's Table II: Atari DQN policies under PGD at 1/255, 3/255 and 5/255.

For each game, the checkpoints ``<prefix>-dqn-nominal`` (DQN on the image abstraction layer, the
paper's "DQN" column) and ``<prefix>-dqn-robust`` (certificate-guided, "SARob-DQN") in the models
folder (by default the bundled ones) play the same seeded whole games (episode ``i`` reset with
``seed + i``; no life-loss terminal, rewards unclipped): clean, then under PGD with
straight-through BPDA through the layer (10 steps by default, the SA-DQN setting) at each budget
in pixel units, every frame of the game attacked. Beside the returns the script certifies the
frames of the first clean game (evenly thinned to ``--frames``) and gives, per budget, the ACR
(certified action rate: the share of frames whose lower bound exceeds the budget) and the
mean radius truncated at the budget (``mean(min(lower, eps))``, pixel units); those frames are also
attacked by PGD, Gaussian and uniform noise, and an attack that changes an action inside a
frame's certified radius stops the run (the consistency check)::

    python scripts/table2.py --episodes 10 --seed 0 --out docs/table2.md

Each row's games run in lockstep blocks of 10 (one batched PGD call per time step; every game
draws from its own stream), and every block is a unit of work for ``--backend`` (``ray`` runs them on a Ray cluster or a local
instance of ``--num-cpus`` CPUs; the numbers do not depend on it). ``--runs DIR`` keeps each
model's measured run as JSON and reuses it when the checkpoint and settings match, so that models
can be measured in separate processes and rendered together. A model that is not there is listed
as not trained yet, with the command that trains it; nothing is invented.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sarob_audit.audit.images import ImageAuditConfig, collect_frames, episode_rows, run_image_audit
from sarob_audit.backends import Backend, executor_for
from sarob_audit.core.checkpoint import load, policy_sha256
from sarob_audit.errors import SarobError, UsageError
from sarob_audit.models import bundled_dir
from sarob_audit.progress import cli_progress

REPO = Path(__file__).resolve().parent.parent
SCRIPT = "scripts/table2.py"

sys.path.insert(0, str(REPO / "scripts"))
from tables import command_line, save_run, saved_run, train_command, write_page  # noqa: E402

#: Table II's games: (gymnasium id, file prefix, display name), in the paper's order, and the
#: tiny catch game of the tests (``--game pixels`` only; it has no paper row).
GAMES = (
    ("ALE/BankHeist-v5", "bankheist", "BankHeist"),
    ("ALE/Freeway-v5", "freeway", "Freeway"),
    ("ALE/Pong-v5", "pong", "Pong"),
    ("ALE/RoadRunner-v5", "roadrunner", "RoadRunner"),
    ("sarob_audit/Pixels-v0", "pixels", "Pixels (the tiny test game)"),
)
DEFAULT_GAMES = ("bankheist", "freeway", "pong", "roadrunner")

#: Our two columns: (model suffix, column name).
OURS = (("dqn-nominal", "DQN (ours)"), ("dqn-robust", "SARob-DQN (ours)"))
#: Models trained with Freeway's recipe but not bundled, and the page that says what they reached.
TRIED = {"pong-dqn-nominal": "docs/images.md#pong"}

#: The paper's Table II (mean, std; std None where the paper gives none): w/o attack, then PGD at
#: 1/255, 3/255, 5/255, for its DQN and SARob-DQN columns (its other columns are other methods).
# fmt: off
PAPER = {
    "ALE/BankHeist-v5": {
        "DQN": ((1325.5, 5.7), (29.5, 2.4), (0.0, 0.0), (0.0, 0.0)),
        "SARob-DQN": ((1350.0, 10.0), (1350.0, 10.0), (1350.0, 10.0), (1173.3, 118.7)),
    },
    "ALE/Freeway-v5": {
        "DQN": ((33.9, 0.1), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
        "SARob-DQN": ((34.0, 0.0), (34.0, 0.0), (34.0, 0.0), (29.7, 0.7)),
    },
    "ALE/Pong-v5": {
        "DQN": ((21.0, 0.0), (-21.0, 0.0), (-21.0, 0.0), (-20.9, 0.1)),
        "SARob-DQN": ((21.0, 0.0), (21.0, 0.0), (21.0, 0.0), (21.0, 0.0)),
    },
    "ALE/RoadRunner-v5": {
        "DQN": ((43390.0, 973.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
        "SARob-DQN": ((42350.0, 1843.0), (42066.0, 1182.0), (40266.0, 1766.0), (35350.0, 1134.0)),
    },
}
# fmt: on


@dataclass(frozen=True)
class ModelRun:
    """One checkpoint's games, clean and under PGD, and its certified frames."""

    name: str
    sha256: str
    info: dict
    returns: list[tuple[float, float]]
    """(mean, std) of the returns: clean, then PGD at each budget."""
    change_rate: list[float]
    """Share of steps whose action PGD changed, per budget."""
    steps_per_second: list[float]
    """Env steps per second of each row (clean first), summed over its episodes' own times."""
    frames: int
    certified: list[float]
    mean_radius: list[float]
    changeable: list[float]
    median_lower: float
    exact: int
    violations: int
    seconds: float


def run_model(path: Path, env_id: str, args, executor, progress) -> ModelRun:
    """Play the seeded games of one checkpoint and certify the frames of its first clean game."""
    t0 = time.perf_counter()
    policy = load(path)
    budgets = tuple(args.pixels)
    config = ImageAuditConfig(
        budgets=budgets, pgd_steps=args.pgd_steps, episodes=args.episodes, seed=args.seed
    )
    frames = collect_frames(policy, 1, args.seed, args.frames, env_id)
    audit = run_image_audit(policy, frames, dataclasses.replace(config, episodes=0))
    units = args.episodes * (1 + len(budgets))
    with progress.task(f"{path.stem}: games", total=units) as bar:
        rows = episode_rows(policy, config, env_id, executor=executor, bar=bar)
    return ModelRun(
        name=path.stem,
        sha256=policy_sha256(policy),
        info=dict(policy.info or {}),
        returns=[(r.mean_return, r.std_return) for r in rows],
        change_rate=[r.action_change_rate for r in rows[1:]],
        steps_per_second=[r.steps_per_second for r in rows],
        frames=len(frames),
        certified=[r.certified for r in audit.rows],
        mean_radius=[r.mean_radius for r in audit.rows],
        changeable=[r.changeable_mean for r in audit.rows],
        median_lower=float(np.median(audit.lower)),
        exact=int(audit.exact),
        violations=audit.consistency_violations,
        seconds=time.perf_counter() - t0,
    )


def _run_from(fields: dict) -> ModelRun:
    return ModelRun(**{**fields, "returns": [tuple(v) for v in fields["returns"]]})


# ------------------------------------------------------------------ the page
def _cell(value) -> str:
    mean, std = value
    return f"{mean:g}" if std is None else f"{mean:.1f} ± {std:.1f}"


def render(results: dict, args, command: str) -> str:
    budgets = [f"{b:g}/255" for b in args.pixels]
    headers = ["w/o attack", *(f"PGD {b}" for b in budgets)]
    out = [
        "# Table II: Atari DQN under PGD",
        "",
        f"Written by `{command}`. Each game's models play the same seeded whole games "
        f"({args.episodes} per row, episode i reset with seed {args.seed} + i; evaluation "
        "protocol of docs/images.md: no life-loss terminal, rewards unclipped), clean and under "
        f"PGD ({args.pgd_steps} steps, straight-through BPDA through the layer, l_inf in pixel "
        "units of the raw 0-255 frames) on every frame. Returns are mean ± std over the games. "
        "The paper's columns are copied from its Table II; its protocol (episodes, seeds, "
        "training budget) is not the same, so the two compare in setting, not in sample.",
        "",
        f"Certificates: the frames of the first clean game, evenly thinned to {args.frames}, "
        "certified with CROWN over the box of reachable cells (lower bounds, sound); "
        "the ACR (certified action rate, as in SA-DQN and RADIAL-RL) is the share of frames whose "
        "lower bound exceeds the budget, the mean radius is `mean(min(lower, eps))` in pixels, "
        "and `pixels that can change` is the mean count per frame of pixels that a perturbation "
        "within the budget moves into another cell. Those frames are also attacked (PGD, Gaussian, uniform) and checked "
        "against their certificates (`violations`).",
        "",
    ]
    for env_id, prefix, display in GAMES:
        if prefix not in args.game:
            continue
        out += [f"## {display} (`{env_id}`)", ""]
        out += ["| column | " + " | ".join(headers) + " |", "|---" * (len(headers) + 1) + "|"]
        for name, row in PAPER.get(env_id, {}).items():
            out.append(f"| paper: {name} | " + " | ".join(_cell(v) for v in row) + " |")
        runs = results.get(env_id, {})
        missing = []
        for suffix, col in OURS:
            run = runs.get(suffix)
            if run is None:
                out.append(f"| {col} | not trained yet |" + " |" * (len(headers) - 1))
                missing.append(suffix)
                continue
            out.append(f"| {col} | " + " | ".join(_cell(v) for v in run.returns) + " |")
        out.append("")
        measured = [runs[s] for s, _ in OURS if s in runs]
        if measured:
            per = " / ".join(budgets)
            out += [
                f"| model | frames | ACR at {per} | mean radius at {per} | pixels that can "
                f"change at {per} | median lower bound | PGD action changes at {per} | "
                "violations | env steps/s clean, PGD | training |",
                "|---|---|---|---|---|---|---|---|---|---|",
            ]
            for run in measured:
                seconds = run.info.get("training_seconds")
                trained = f"{float(seconds) / 60:.0f} min" if seconds is not None else "-"
                sps = run.steps_per_second
                out.append(
                    f"| `{run.name}` | {run.frames} | "
                    + " / ".join(f"{v:.2f}" for v in run.certified)
                    + " | "
                    + " / ".join(f"{v:.3f}" for v in run.mean_radius)
                    + " | "
                    + " / ".join(f"{v:.0f}" for v in run.changeable)
                    + f" | {run.median_lower:.3g} | "
                    + " / ".join(f"{v:.3f}" for v in run.change_rate)
                    + f" | {run.violations} | {sps[0]:.0f}, {min(sps[1:]):.1f} | {trained} |"
                )
            out.append("")
        for suffix in missing:
            cmd = train_command(prefix, suffix)
            if cmd is not None:
                out.append(f"- `{prefix}-{suffix}`: `{cmd}` (scripts/train_bundled.sh)")
            elif env_id.startswith("ALE/"):
                robust = "--robust-k 0.5 " if suffix == "dqn-robust" else ""
                recipe = (
                    f"`sarob-audit train --env {env_id} --algo dqn {robust}--n-step 10 --steps "
                    f"100000 --seed 0 --out sarob_audit/data/{prefix}-{suffix}.pt`"
                )
                tried = TRIED.get(f"{prefix}-{suffix}")
                out.append(
                    f"- `{prefix}-{suffix}`: not bundled; trained once with Freeway's recipe "
                    f"{recipe} ({tried} says what it reached)"
                    if tried
                    else f"- `{prefix}-{suffix}`: not trained yet; Freeway's recipe would be (not "
                    f"run here, 35-80 minutes of one core per model): {recipe}"
                )
        out.append("")
    return "\n".join(out) + "\n"


def _budgets(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--pixels takes numbers like 1,3,5, got {text!r}"
        ) from None
    if not values or not all(0 < v < 256 for v in values):
        raise argparse.ArgumentTypeError(f"--pixels takes budgets in (0, 256), got {text!r}")
    return values


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=Path, default=None, help="checkpoint folder")
    parser.add_argument("--episodes", type=int, default=10, help="seeded games per row")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--game", action="append", help="game prefix (repeatable)")
    parser.add_argument("--pixels", type=_budgets, default=[1.0, 3.0, 5.0], help="budgets")
    parser.add_argument("--pgd-steps", type=int, default=10)
    parser.add_argument("--frames", type=int, default=16, help="frames to certify per model")
    parser.add_argument("--backend", choices=[b.value for b in Backend], default="local")
    parser.add_argument("--ray-address", default=None, help="a Ray cluster (or RAY_ADDRESS)")
    parser.add_argument("--num-cpus", type=int, default=None, help="CPUs of a new local Ray")
    parser.add_argument("--runs", type=Path, default=None, help="keep and reuse measured runs")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    known = {p for _, p, _ in GAMES}
    args.game = args.game or list(DEFAULT_GAMES)
    if not set(args.game) <= known:
        parser.error(f"--game takes {', '.join(sorted(known))}")
    for name in ("episodes", "pgd_steps", "frames"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    if args.episodes < 10:
        print("note: fewer than 10 episodes; the published table uses 10 or more", file=sys.stderr)
    torch.set_num_threads(1)
    folder = args.models or bundled_dir()
    progress = cli_progress(args.quiet)
    settings = {k: getattr(args, k) for k in ("episodes", "seed", "pixels", "pgd_steps", "frames")}
    results: dict[str, dict[str, ModelRun]] = {}
    try:
        options = {"address": args.ray_address, "num_cpus": args.num_cpus}
        with executor_for(args.backend, **options) as executor:
            for env_id, prefix, _ in GAMES:
                if prefix not in args.game:
                    continue
                for suffix, _ in OURS:
                    path = folder / f"{prefix}-{suffix}.pt"
                    if not path.exists():
                        continue
                    run = saved_run(args.runs, path, settings, _run_from)
                    if run is None:
                        run = run_model(path, env_id, args, executor, progress)
                        save_run(args.runs, run, settings)
                    results.setdefault(env_id, {})[suffix] = run
                    print(f"{run.name}: {run.returns} ({run.seconds:.0f} s)", file=sys.stderr)
    except (SarobError, UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_page(render(results, args, command_line(SCRIPT, argv)), args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
