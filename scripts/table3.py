"""Reproduce the SaRob paper's Table III: the MuJoCo systems under SA-DDPG's attacks.

For InvertedPendulum, Reacher, Hopper and Ant, the checkpoints ``<prefix>-ddpg-plain`` (a plain
DDPG policy with no abstraction layer, the paper's "DDPG" row), ``<prefix>-ddpg-nominal`` (DDPG
on the abstraction layer, nominal) and ``<prefix>-ddpg-robust`` (certificate-guided, the paper's
"SARob-DDPG" row) in the models folder (by default the bundled ones) run through the system's
shipped suite ``attacks/table3-<prefix>.toml``: clean episodes, then Critic, Random, MAD, RS and
RS+MAD at SA-DDPG's budget in units of each state dimension's std (``weights = "std"``: the std
each checkpoint records). Every model runs the same seeded episodes (episode ``i`` reset with
``seed + i``). Beside the returns the script records, over the states the clean episodes visit,
the median certificate in the same std units and ACR@eps (the share of those states whose
certified radius exceeds the budget), and the share of certificates that are exact::

    nice python scripts/table3.py --episodes 10 --seed 0 --out docs/table3.md

Options: ``--models DIR``, ``--env PREFIX`` (repeatable: invertedpendulum, reacher, hopper,
ant), ``--rs-training train_steps=5000,...`` (cheaper Robust Sarsa critics). A model that is not
there is listed as not trained yet, with the command that trains it; nothing is invented.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sarob_audit.attacks import load_suite, run_attacks
from sarob_audit.attacks.settings import SettingError
from sarob_audit.certify.certificate import AUTO_GLOBAL_LIMIT, certify
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.core.checkpoint import load, policy_sha256
from sarob_audit.core.policy import is_plain
from sarob_audit.core.threat import Norm, ThreatModel
from sarob_audit.envs.rollout import collect_states
from sarob_audit.errors import ConsistencyError, SarobError, UsageError
from sarob_audit.models import bundled_dir
from sarob_audit.progress import cli_progress
from sarob_audit.train.algorithms import PRESETS, Algorithm

REPO = Path(__file__).resolve().parent.parent
SCRIPT = "scripts/table3.py"

sys.path.insert(0, str(REPO / "scripts"))
from table1 import parse_rs_training, with_rs_training  # noqa: E402  (the same RS overrides)
from tables import command_line, save_run, saved_run, train_command, write_page  # noqa: E402

#: Table III's systems: (gymnasium id, file prefix, display name), in the paper's order.
SYSTEMS = (
    ("Ant-v5", "ant", "Ant"),
    ("Hopper-v5", "hopper", "Hopper"),
    ("Reacher-v5", "reacher", "Reacher"),
    ("InvertedPendulum-v5", "invertedpendulum", "Inv. Pend."),
)

#: The columns after the clean run, in the suites' order.
ATTACKS = ("critic", "random", "mad", "rs", "rs-mad")
HEADERS = ("w/o attack", "Critic", "Random", "MAD", "RS", "RS+MAD")

#: Our three rows: (model suffix, row name).
OURS = (
    ("ddpg-plain", "DDPG, no layer (ours)"),
    ("ddpg-nominal", "DDPG on the layer (ours)"),
    ("ddpg-robust", "SARob-DDPG (ours)"),
)

#: The paper's Table III (mean, std): w/o attack, Critic, Random, MAD, RS, RS+MAD. The text
#: extraction of the paper shifts each system's name one row down; the rows below are the four
#: rows of each block in order (DDPG, SA-DDPG SGLD, SA-DDPG convex, SARob-DDPG). The extraction
#: has one more InvertedPendulum-looking row (DDPG, 1000.0 everywhere) after the last block,
#: which fits no block and is left out.
# fmt: off
PAPER = {
    "Ant-v5": {
        "DDPG": ((1931.5, 687.5), (210.1, 273.8), (1696.4, 752.7), (195.1, 179.4), (301.8, 236.1), (188.6, 242.7)),
        "SA-DDPG (SGLD)": ((2204.1, 803.6), (1982.5, 600.1), (2143.4, 604.2), (2201.7, 429.6), (2014.3, 472.3), (2056.4, 649.6)),
        "SA-DDPG (Convex)": ((2251.4, 455.2), (1716.8, 635.7), (2208.7, 403.5), (2091.9, 562.8), (1758.7, 637.9), (2031.6, 666.9)),
        "SARob-DDPG": ((2167.1, 831.9), (2110.8, 630.7), (2164.1, 801.0), (2111.6, 660.4), (2103.2, 268.4), (2099.0, 623.3)),
    },
    "Hopper-v5": {
        "DDPG": ((3447.1, 544.1), (2267.5, 1311.7), (3342.7, 668.7), (2841.8, 1010.2), (590.4, 129.8), (481.5, 1162.8)),
        "SA-DDPG (SGLD)": ((3059.6, 286.5), (2875.6, 424.1), (3056.3, 160.6), (3008.4, 289.9), (1603.4, 638.3), (1593.9, 634.4)),
        "SA-DDPG (Convex)": ((3074.9, 558.4), (2663.2, 772.1), (3051.3, 573.9), (2895.0, 718.6), (1486.1, 713.1), (1369.6, 566.4)),
        "SARob-DDPG": ((3070.3, 283.5), (2815.5, 544.1), (3063.9, 243.5), (3010.9, 391.1), (1615.8, 637.2), (1668.7, 696.6)),
    },
    "Reacher-v5": {
        "DDPG": ((-4.6, 1.4), (-24.2, 4.9), (-9.3, 2.8), (-28.6, 4.5), (-20.5, 5.3), (-28.3, 4.2)),
        "SA-DDPG (SGLD)": ((-5.6, 1.7), (-12.4, 4.0), (-11.8, 4.4), (-12.5, 4.2), (-11.9, 4.2), (-12.5, 4.2)),
        "SA-DDPG (Convex)": ((-5.3, 1.5), (-11.6, 3.5), (-9.9, 3.2), (-12.4, 3.3), (-11.4, 3.2), (-12.4, 3.3)),
        "SARob-DDPG": ((-5.8, 2.0), (-11.2, 3.4), (-9.8, 3.2), (-11.4, 3.5), (-10.7, 3.1), (-12.4, 3.5)),
    },
    "InvertedPendulum-v5": {
        "DDPG": ((1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (283.8, 319.1), (84.3, 102.7)),
        "SA-DDPG (SGLD)": ((1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (577.2, 91.0), (498.6, 74.3)),
        "SA-DDPG (Convex)": ((1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0)),
        "SARob-DDPG": ((1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0), (1000.0, 0.0)),
    },
}
# fmt: on


@dataclass(frozen=True)
class ModelRun:
    """One checkpoint's clean and attacked episodes and its visited-state certificates."""

    name: str
    sha256: str
    info: dict
    returns: dict[str, tuple[float, float]]
    """Column header -> (mean, std) of the episodes' returns."""
    eps: float
    """The suite's budget (std units)."""
    median_certificate: float
    """Median certified radius over the clean episodes' states, l_inf in std units."""
    acr: float
    """ACR@eps: share of those states whose certified radius exceeds ``eps``."""
    exact: float
    """Share of those certificates that are exact."""
    strategy: str
    states: int
    violations: int
    seconds: float


#: Where the grid does not sweep, the consistency check's local search per changed action stops
#: after this many cells (its radius is then a lower bound, which the check still compares).
CHECK_CELLS = 2_000


def _run_from(fields: dict) -> ModelRun:
    return ModelRun(**{**fields, "returns": {k: tuple(v) for k, v in fields["returns"].items()}})


def suite_path(prefix: str) -> Path:
    return REPO / "attacks" / f"table3-{prefix}.toml"


def run_model(
    path: Path, prefix: str, *, episodes: int, seed: int, rs_training, progress, certify_states
):
    """Attack one checkpoint with its system's suite and certify the states it visits."""
    t0 = time.perf_counter()
    suite = load_suite(suite_path(prefix))
    specs = with_rs_training(suite.specs, rs_training)
    policy = load(path)
    threat = ThreatModel.for_policy(policy, suite.norm or Norm.INF, suite.weights)

    def attack(some):
        return run_attacks(
            policy,
            some,
            episodes=episodes,
            seed=seed,
            threat=threat,
            env=suite.env_id,
            progress=progress,
            strict=False,
            options=CertifyOptions(Strategy.AUTO, cell_budget=CHECK_CELLS),
        )

    try:
        reports = [attack(specs)]
    except ConsistencyError:
        raise
    except SarobError:  # some attack does not apply (no critic): run them one by one
        reports = []
        for spec in specs:
            try:
                reports.append(attack([spec]))
            except ConsistencyError:
                raise
            except SarobError as exc:
                print(f"{path.stem}: {spec.label} not applicable: {exc}", file=sys.stderr)
        reports = reports or [attack([])]
    results = [r for rep in reports for r in rep.results]
    returns = {HEADERS[0]: (reports[0].clean.mean, reports[0].clean.std)}
    for r in results:
        header = HEADERS[1 + ATTACKS.index(r.spec.kind.value)]
        returns[header] = (r.mean, r.std)
    eps = specs[0].budget
    roll = collect_states(policy, suite.env_id, episodes=episodes, seed=seed)
    states = roll.states
    if is_plain(policy) or not policy.grid.n_cells <= AUTO_GLOBAL_LIMIT:
        # A search per state: certify an even sample of the visited states.
        states = states[
            np.linspace(0, len(states) - 1, min(certify_states, len(states))).astype(int)
        ]
    certs = certify(policy, states, threat, CertifyOptions(Strategy.AUTO))
    radius = np.asarray(certs.radius, dtype=float)
    return ModelRun(
        name=path.stem,
        sha256=policy_sha256(policy),
        info=dict(policy.info or {}),
        returns=returns,
        eps=eps,
        median_certificate=float(np.median(radius)),
        acr=float(np.mean(radius > eps)),
        exact=float(np.mean(certs.exact)),
        strategy=str(getattr(certs.strategy, "value", certs.strategy)),
        states=len(radius),
        violations=sum(r.consistency.violations for r in results if r.consistency),
        seconds=time.perf_counter() - t0,
    )


#: Training commands of the systems with no bundled models yet (not run: each needs hours of
#: CPU here). Robust and nominal share seed, steps and network, as the bundled pairs do.
_ROBUST = (
    "--robust-k 0.5 --target-radius 0.05 --cells-per-state 1 --pair-states 64 --ramp 0.25,0.5 "
)
_OPTIONS = {"ddpg-nominal": "", "ddpg-robust": _ROBUST, "ddpg-plain": ""}
PLANNED = {
    prefix: {
        suffix: (
            f"sarob-audit train --env {env_id} --algo ddpg {robust}--hidden 256,256 --td3 "
            + ("--plain " if suffix == "ddpg-plain" else "")
            + f"--steps {steps} --seed 0 --out sarob_audit/data/{prefix}-{suffix}.pt"
        )
        for suffix, robust in _OPTIONS.items()
    }
    for env_id, prefix, steps in (
        ("Ant-v5", "ant", 1_000_000),
        ("Hopper-v5", "hopper", 200_000),
        ("Reacher-v5", "reacher", 100_000),
    )
}


# ------------------------------------------------------------------ the page
def _cell(value: tuple[float, float] | None) -> str:
    if value is None:
        return "-"
    mean, std = value
    return f"{mean:.1f} ± {std:.1f}"


def render(results: dict, args, command: str) -> str:
    out = [
        "# Table III: MuJoCo systems under SA-DDPG's attacks",
        "",
        f"Written by `{command}`. Each system's models run the same seeded episodes "
        f"({args.episodes} episodes, episode i reset with seed {args.seed} + i) through "
        "`attacks/table3-<system>.toml`: Critic, Random, MAD (10 steps), RS (10 steps) and "
        "RS+MAD (10 steps, SA-DDPG's ratio), every budget l_inf in units of each state "
        "dimension's std as the checkpoint records it (`--weights std`, SA-DDPG's convention). "
        "Returns are mean ± std over the episodes. The paper's rows (copied from its Table III) "
        "are medians over 11 agents and 50 episodes each, and its attack columns report the "
        "strongest attack of each kind, so the two are comparable in setting, not in sample.",
        "",
        "Certificates: over every visited state where the grid sweeps (exact); elsewhere, and "
        f"for the policies without a layer, over {args.certify_states} evenly spaced visited "
        "states, with the `auto` strategy, the column `exact` giving the share that are exact "
        "(the rest are sound lower bounds). Every attacked step that changed the action is "
        "checked against the state's certificate (`violations`: attacks that beat one); "
        f"without a table that check's local search stops after {CHECK_CELLS:,} cells.",
        "",
    ]
    for env_id, prefix, display in SYSTEMS:
        if args.env and prefix not in args.env:
            continue
        suite = load_suite(suite_path(prefix))
        eps = suite.specs[0].budget
        ratio = next(s.config.ratio for s in suite.specs if s.kind.value == "rs-mad")
        out += [f"## {display} (`{env_id}`, eps {eps:g} std, RS+MAD ratio {ratio:g})", ""]
        out += ["| row | " + " | ".join(HEADERS) + " |", "|---" * (len(HEADERS) + 1) + "|"]
        for name, row in PAPER[env_id].items():
            out.append(f"| paper: {name} | " + " | ".join(_cell(v) for v in row) + " |")
        runs = results.get(env_id, {})
        missing = []
        for suffix, row_name in OURS:
            run = runs.get(suffix)
            if run is None:
                out.append(f"| {row_name} | not trained yet |" + " |" * (len(HEADERS) - 1))
                missing.append(suffix)
                continue
            cells = [_cell(run.returns.get(h)) for h in HEADERS]
            out.append(f"| {row_name} | " + " | ".join(cells) + " |")
        out.append("")
        measured = [(s, runs[s]) for s, _ in OURS if s in runs]
        if measured:
            out += [
                "| model | states | median certificate (std units) | ACR@eps | exact | "
                "certify strategy | violations | training time |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for _, run in measured:
                seconds = run.info.get("training_seconds")
                trained = f"{float(seconds) / 60:.1f} min" if seconds is not None else "-"
                out.append(
                    f"| `{run.name}` | {run.states} | {run.median_certificate:.4g} | "
                    f"{run.acr:.3f} | {run.exact:.3f} | {run.strategy} | {run.violations} | "
                    f"{trained} |"
                )
            out.append("")
        for suffix in missing:
            cmd = train_command(prefix, suffix)
            if cmd is not None:
                out.append(f"- `{prefix}-{suffix}`: `{cmd}` (scripts/train_bundled.sh)")
            elif suffix in PLANNED.get(prefix, {}):
                out.append(
                    f"- `{prefix}-{suffix}`: not trained yet; the command (not run here, hours "
                    f"of CPU): `{PLANNED[prefix][suffix]}`"
                )
        out.append("")
    out += differences(results)
    return "\n".join(out) + "\n"


#: Our rows beside the paper's rows they stand for.
COUNTERPARTS = {"ddpg-plain": "DDPG", "ddpg-robust": "SARob-DDPG"}


def _worst(returns: dict) -> tuple[str, float]:
    """The attack column with the lowest mean return, and that mean (of those measured)."""
    present = [h for h in HEADERS[1:] if returns.get(h) is not None]
    if not present:
        return "-", float("nan")
    name = min(present, key=lambda h: returns[h][0])
    return name, returns[name][0]


def _trained_steps(runs: dict) -> list[int]:
    """The distinct step budgets the measured models of one system trained for, in order."""
    return sorted({int(run.info["steps"]) for run in runs.values() if "steps" in run.info})


def _budgets(results: dict) -> str:
    """The training-budget reason, naming the systems trained for fewer steps than the preset."""
    short = []
    for env_id, _, display in SYSTEMS:
        preset = PRESETS[Algorithm.DDPG].get(env_id, {}).get("steps")
        steps = _trained_steps(results.get(env_id, {}))
        if preset and steps and max(steps) < preset:
            short.append(f"{display} {max(steps):,} of {preset:,}")
    below = (
        f"; fewer than the presets' (TD3's published settings): {', '.join(short)}" if short else ""
    )
    return (
        f"- **Training budgets.** Ours are the steps above, on a CPU{below} (see "
        "[training.md](training.md#mujoco-models-what-was-trained-and-what-was-not)). Where our "
        "clean return is lower, the attacked returns start lower too."
    )


def differences(results: dict) -> list[str]:
    """Where our rows differ from the paper's, per measured system, and the known reasons."""
    out = ["## Where our numbers differ from the paper's, and why", ""]
    for env_id, _, display in SYSTEMS:
        runs = results.get(env_id, {})
        if not runs:
            continue
        parts = []
        for suffix, paper_row in COUNTERPARTS.items():
            run = runs.get(suffix)
            if run is None:
                continue
            paper = dict(zip(HEADERS, PAPER[env_id][paper_row]))
            ours_at, ours_worst = _worst(run.returns)
            paper_at, paper_worst = _worst(paper)
            parts.append(
                f"`{run.name}` against the paper's {paper_row}: clean "
                f"{run.returns[HEADERS[0]][0]:.1f} against {paper[HEADERS[0]][0]:.1f}, worst "
                f"attack {ours_worst:.1f} ({ours_at}) against {paper_worst:.1f} ({paper_at})"
            )
        certs = ", ".join(
            f"`{run.name}` {run.median_certificate:.3g} ({run.median_certificate / run.eps:.1%} "
            f"of eps, ACR {run.acr:.2f})"
            for run in runs.values()
        )
        trained = " and ".join(f"{s:,}" for s in _trained_steps(runs))
        out.append(
            f"- **{display}**: " + "; ".join(parts) + f". Median certificates: {certs}. "
            f"Our models trained for {trained} steps."
        )
    out += [
        "",
        "Known reasons, none of them measured apart:",
        "",
        "- **Sample.** Each of our rows is one agent (seed 0) over the episodes above; the "
        "paper's rows are the median of 11 agents over 50 episodes, and its attack columns "
        "report the strongest attack of each kind. Our attacks run one setting each "
        "(10 steps for MAD and RS).",
        _budgets(results),
        "- **The budget's units.** eps is in units of each state dimension's std, and each "
        "checkpoint's std is that of the states its own training visited (exploration "
        "included): the same eps is a different perturbation for each model, and need not be "
        "SA-DDPG's.",
    ]
    measured = [run for runs in results.values() for run in runs.values()]
    if measured:
        share = max(run.median_certificate / run.eps for run in measured)
        acr = max(run.acr for run in measured)
        out.append(
            f"- **Certificates and budgets.** Every median certificate above is below eps (at "
            f"most {share:.0%} of it), and ACR@eps is at most {acr:.2f}: at SA-DDPG's budgets "
            "almost no visited state is certified, and the certificate-guided term (target "
            "radius 0.05, l_inf in state units) aims below them. These attacks measure what the "
            "certificates do not cover."
        )
    return [*out, ""]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=Path, default=None, help="checkpoint folder")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--env", action="append", help="system prefix (repeatable)")
    parser.add_argument("--rs-training", default=None, help="key=value,... for RS critics")
    parser.add_argument(
        "--certify-states",
        type=int,
        default=100,
        help="where the grid does not sweep (or there is no layer): certify this many evenly "
        "spaced visited states (default 100); every visited state otherwise",
    )
    parser.add_argument(
        "--runs",
        type=Path,
        default=None,
        help="keep each model's measured run here as JSON and reuse it when the checkpoint and "
        "settings match (so that systems can be measured in separate processes, then rendered "
        "together)",
    )
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    known = {p for _, p, _ in SYSTEMS}
    if args.env and not set(args.env) <= known:
        parser.error(f"--env takes {', '.join(sorted(known))}")
    if args.episodes < 10:
        print("note: fewer than 10 episodes; the published table uses 10 or more", file=sys.stderr)
    folder = args.models or bundled_dir()
    try:
        rs_training = parse_rs_training(args.rs_training)
    except UsageError as exc:
        parser.error(str(exc))
    progress = cli_progress(args.quiet)
    settings = {
        "episodes": args.episodes,
        "seed": args.seed,
        "rs_training": args.rs_training,
        "certify_states": args.certify_states,
    }
    results: dict[str, dict[str, ModelRun]] = {}
    try:
        for env_id, prefix, _ in SYSTEMS:
            if args.env and prefix not in args.env:
                continue
            for suffix, _ in OURS:
                path = folder / f"{prefix}-{suffix}.pt"
                if not path.exists():
                    continue
                run = saved_run(args.runs, path, settings, _run_from)
                if run is None:
                    run = run_model(
                        path,
                        prefix,
                        episodes=args.episodes,
                        seed=args.seed,
                        rs_training=rs_training,
                        progress=progress,
                        certify_states=args.certify_states,
                    )
                    save_run(args.runs, run, settings)
                results.setdefault(env_id, {})[suffix] = run
                print(f"{run.name}: {run.returns} ({run.seconds:.0f} s)", file=sys.stderr)
    except (SarobError, SettingError, UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_page(render(results, args, command_line(SCRIPT, argv)), args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
