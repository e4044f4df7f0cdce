"""Reproduce the SaRob paper's Table I: nominal against certificate-guided models.

For Mountain Car, B1, Pendulum and ACC, every ``<prefix>-nominal`` / ``<prefix>-robust`` pair of
checkpoints in the models folder (by default the bundled ones) is run through the environment's
shipped Table I suite (``attacks/table1-*.toml``): the clean episodes, Gaussian noise at the
paper's three sigmas, and PGD (Mountain Car) or Robust Sarsa (the others) at the paper's three
budgets, then the other of the two gradient attacks at the same budgets (columns the paper does
not have, marked "-" in its rows). Both models of a pair run on the same seeded episodes. Next to the returns the script
records the median exact l_inf certificate over the states each model visits, and writes one
Markdown file that puts our two rows beside the paper's Nominal and SARob rows::

    nice python scripts/table1.py --episodes 20 --seed 0 --out docs/table1.md

Options: ``--models DIR`` (another folder of checkpoints), ``--env NAME`` (only some
environments, repeatable), ``--rs-training train_steps=5000,...`` (cheaper Robust Sarsa critics),
``--max-steps N`` (cap episode length for a quick look; such a table is not comparable with the
paper's), ``--backend ray`` with ``--ray-address`` (or ``RAY_ADDRESS``) and
``--episodes-per-task`` (run the rows' episode blocks, the sweeps and the certificate shards as
Ray tasks; the table is the same). Missing pairs are listed in the output, never invented.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sarob_audit.attacks import AttackKind, RunResult, Suite, load_suite, run_attacks
from sarob_audit.attacks.configs import RSTraining
from sarob_audit.attacks.settings import AttackSpec, SettingError
from sarob_audit.backends import Executor
from sarob_audit.backends.options import add_backend_options, open_backend
from sarob_audit.certify.certificate import action_table, certify
from sarob_audit.certify.norms import Norm
from sarob_audit.core.checkpoint import load, policy_sha256
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.core.threat import ThreatModel, WeightsKind
from sarob_audit.envs.defaults import make_env
from sarob_audit.envs.rollout import collect_states
from sarob_audit.errors import ConsistencyError, SarobError, UsageError
from sarob_audit.models import bundled_dir
from sarob_audit.progress import Progress, cli_progress
from sarob_audit.serialize import write_atomic

REPO = Path(__file__).resolve().parent.parent
SCRIPT = "scripts/table1.py"

#: Table I's environments in the paper's order: (gymnasium id, short name, display name).
ENVIRONMENTS = (
    ("MountainCar-v0", "mountaincar", "Mountain Car"),
    ("sarob_audit/B1-v0", "b1", "B1"),
    ("Pendulum-v1", "pendulum", "Pendulum"),
    ("sarob_audit/ACC-v0", "acc", "ACC"),
)

#: The paper's Table I, Nominal and SARob rows only (mean, std), copied from the paper. The
#: columns are the clean run and then the suite's budgets in file order; ``budgets`` lets the
#: script check that the shipped suite still starts with the paper's settings (it may add more).
# fmt: off
PAPER = {
    "MountainCar-v0": {
        "budgets": (("gaussian", 0.02), ("gaussian", 0.04), ("gaussian", 0.06),
                    ("pgd", 0.01), ("pgd", 0.03), ("pgd", 0.05)),
        "Nominal": ((-108.2, 4.1), (-112.6, 12.0), (-136.0, 19.4), (-166.2, 15.2),
                    (-109.2, 2.3), (-118.9, 12.9), (-147.6, 10.3)),
        "SARob": ((-106.2, 2.3), (-106.4, 1.7), (-112.4, 2.1), (-137.4, 6.8),
                  (-111.6, 6.2), (-113.8, 4.8), (-125.3, 9.1)),
    },
    "sarob_audit/B1-v0": {
        "budgets": (("gaussian", 0.04), ("gaussian", 0.08), ("gaussian", 0.12),
                    ("rs", 0.4), ("rs", 0.8), ("rs", 1.2)),
        "Nominal": ((-119.3, 1.9), (-119.5, 2.1), (-122.9, 4.5), (-137.3, 11.4),
                    (-214.7, 8.7), (-233.8, 47.3), (-319.2, 172.8)),
        "SARob": ((-117.7, 0.9), (-117.7, 0.8), (-118.0, 0.8), (-122.4, 2.4),
                  (-157.4, 31.1), (-190.0, 45.8), (-217.6, 40.1)),
    },
    "Pendulum-v1": {
        "budgets": (("gaussian", 0.02), ("gaussian", 0.03), ("gaussian", 0.04),
                    ("rs", 0.01), ("rs", 0.015), ("rs", 0.02)),
        "Nominal": ((-101.2, 3.2), (-290.3, 2.7), (-425.2, 3.2), (-481.8, 2.0),
                    (-106.3, 5.5), (-204.1, 6.1), (-247.0, 6.2)),
        "SARob": ((-96.3, 5.3), (-100.9, 7.7), (-110.0, 10.9), (-143.9, 13.8),
                  (-99.9, 7.9), (-105.4, 8.7), (-111.2, 19.8)),
    },
    "sarob_audit/ACC-v0": {
        "budgets": (("gaussian", 0.1), ("gaussian", 0.2), ("gaussian", 0.3),
                    ("rs", 0.05), ("rs", 0.1), ("rs", 0.15)),
        "Nominal": ((-123.3, 2.3), (-342.9, 48.0), (-361.5, 41.4), (-395.4, 100.7),
                    (-125.3, 2.3), (-131.4, 9.1), (-220.4, 79.1)),
        "SARob": ((-123.7, 2.8), (-125.9, 4.0), (-134.7, 17.0), (-160.2, 60.4),
                  (-123.7, 2.8), (-123.7, 2.8), (-124.6, 3.1)),
    },
}
# fmt: on

#: Attacks whose settings include the Robust Sarsa critic's training settings.
RS_KINDS = (AttackKind.RS, AttackKind.RS_MAD, AttackKind.CELL)


# ------------------------------------------------------------------ finding models and suites
@dataclass(frozen=True)
class ModelPair:
    """A nominal and a certificate-guided checkpoint of the same environment and algorithm."""

    prefix: str
    """The shared name, e.g. ``mountaincar-dqn``."""
    nominal: Path
    """``<prefix>-nominal.pt``."""
    robust: Path
    """``<prefix>-robust.pt``."""


def discover_pairs(folder: Path) -> tuple[list[ModelPair], list[str]]:
    """The complete ``-nominal``/``-robust`` pairs in ``folder`` and the names left unpaired."""
    stems = {p.stem: p for p in sorted(Path(folder).glob("*.pt"))}
    pairs, unpaired = [], []
    for stem, path in stems.items():
        if stem.endswith("-nominal"):
            prefix = stem[: -len("-nominal")]
            if f"{prefix}-robust" in stems:
                pairs.append(ModelPair(prefix, path, stems[f"{prefix}-robust"]))
            else:
                unpaired.append(stem)
        elif stem.endswith("-robust") and f"{stem[: -len('-robust')]}-nominal" not in stems:
            unpaired.append(stem)
    return pairs, unpaired


def table1_suites(folder: Path) -> dict[str, Suite]:
    """The shipped Table I suites (``table1-*.toml``) by environment id."""
    suites = {}
    for path in sorted(Path(folder).glob("table1-*.toml")):
        suite = load_suite(path)
        if suite.env_id:
            suites[suite.env_id] = suite
    return suites


def check_suite_matches_paper(suite: Suite) -> None:
    """Refuse a suite whose budgets are no longer the paper's (the columns would be mislabelled)."""
    want = PAPER[suite.env_id]["budgets"]
    have = tuple((s.kind.value, s.budget) for s in suite.specs)
    if have[: len(want)] != want:
        raise UsageError(
            f"{suite.path.name} asks for {have} but the paper's Table I has {want}: "
            "restore the suite or update the paper columns in " + SCRIPT
        )


def with_rs_training(specs: tuple[AttackSpec, ...], overrides: dict) -> tuple[AttackSpec, ...]:
    """The specs with the Robust Sarsa critic's training settings replaced by ``overrides``."""
    if not overrides:
        return specs
    return tuple(
        dataclasses.replace(s, config=dataclasses.replace(s.config, **overrides))
        if s.kind in RS_KINDS
        else s
        for s in specs
    )


def parse_rs_training(text: str | None) -> dict:
    """``"train_steps=5000,data_episodes=32"`` -> validated :class:`RSTraining` settings."""
    if not text:
        return {}
    fields = {f.name: f for f in dataclasses.fields(RSTraining)}
    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in fields:
            raise UsageError(
                f"--rs-training: expected key=value with a key among {', '.join(fields)}, "
                f"got {item!r}"
            )
        try:
            out[key] = fields[key].metadata["parse"](value.strip())
        except SettingError as exc:
            raise UsageError(f"--rs-training: {key} {exc}") from None
    return out


# ------------------------------------------------------------------ measuring one model
@dataclass(frozen=True)
class ModelRun:
    """Everything measured for one checkpoint."""

    name: str
    """The checkpoint's file stem, e.g. ``mountaincar-dqn-robust``."""
    sha256: str
    """SHA-256 of its tensors."""
    info: dict
    """Its recorded provenance (``policy.info``)."""
    clean: RunResult
    """The unperturbed episodes."""
    rows: dict[str, RunResult]
    """Attacked runs by spec label (suite specs and their random baselines)."""
    not_applicable: dict[str, str]
    """Spec label -> why that attack could not run on this model."""
    median_certificate: float
    """Median exact l_inf certificate (state units) over the visited states."""
    median_certificate_threat: float | None
    """The same in the suite's threat model, when it differs from l_inf with unit weights."""
    states: int
    """Visited states the medians are over."""
    warnings: tuple[str, ...]
    """Sanity warnings of the attack runs."""
    notes: tuple[str, ...]
    """Informational notes (critic caches, etc.)."""
    violations: int
    """Action changes below a certificate (a bug if ever non-zero)."""
    seconds: float
    """Wall time of this model's evaluation."""


def env_arg(env_id: str, max_steps: int | None):
    """The environment id, or a factory that caps its episodes at ``max_steps``."""
    if max_steps is None:
        return env_id
    return lambda: make_env(env_id, max_episode_steps=max_steps)


def attack(policy, specs, suite, episodes, seed, env, progress, executor=None):
    """``specs`` on ``policy`` in the suite's threat model (violations reported, not raised).

    The rows' blocks of episodes are the units of work that go to ``executor``.
    """
    return run_attacks(
        policy,
        specs,
        episodes=episodes,
        seed=seed,
        threat=ThreatModel.for_policy(policy, suite.norm or Norm.INF, suite.weights),
        env=env,
        progress=progress,
        strict=False,
        executor=executor,
    )


def run_model(
    path: Path,
    suite: Suite,
    specs: tuple[AttackSpec, ...],
    *,
    episodes: int,
    seed: int,
    max_steps: int | None,
    progress: Progress,
    executor: Executor | None = None,
) -> ModelRun:
    """Attack one checkpoint with ``specs`` and certify the states its clean episodes visit.

    If the whole suite cannot run on the model (an attack that does not apply to it), each
    attack runs on its own and the ones that fail are recorded with the reason.
    """
    t0 = time.perf_counter()
    policy = load(path)
    env = env_arg(suite.env_id, max_steps)
    reports, not_applicable = [], {}
    where = (env, progress, executor)
    try:
        reports.append(attack(policy, specs, suite, episodes, seed, *where))
    except ConsistencyError:
        raise
    except SarobError:
        for spec in specs:
            try:
                reports.append(attack(policy, [spec], suite, episodes, seed, *where))
            except ConsistencyError:
                raise
            except SarobError as exc:
                not_applicable[spec.label] = str(exc)
    if not reports:
        reports.append(attack(policy, [], suite, episodes, seed, *where))
    rows = {r.label: r for rep in reports for r in (*rep.results, *rep.baselines)}
    threats = [ThreatModel.for_policy(policy)]
    if suite.weights is not None or Norm.parse(suite.norm or Norm.INF) is not Norm.INF:
        threats.append(ThreatModel.for_policy(policy, suite.norm or Norm.INF, suite.weights))
    medians, n_states = median_certificates(
        policy,
        suite.env_id,
        threats,
        episodes=episodes,
        seed=seed,
        max_steps=max_steps,
        executor=executor,
    )
    median, median_threat = medians[0], (medians[1] if len(medians) > 1 else None)
    return ModelRun(
        name=path.stem,
        sha256=policy_sha256(policy),
        info=dict(policy.info or {}),
        clean=reports[0].clean,
        rows=rows,
        not_applicable=not_applicable,
        median_certificate=median,
        median_certificate_threat=median_threat,
        states=n_states,
        warnings=tuple(w for rep in reports for w in rep.warnings),
        notes=tuple(dict.fromkeys(n for rep in reports for n in rep.notes)),
        violations=sum(r.consistency.violations for r in rows.values() if r.consistency),
        seconds=time.perf_counter() - t0,
    )


def median_certificates(
    policy: AbstractPolicy,
    env_id: str,
    threats,
    *,
    episodes: int,
    seed: int,
    max_steps,
    executor: Executor | None = None,
) -> tuple[list[float], int]:
    """Median exact certificate in each threat model over the states the clean episodes visit,
    and the number of those states (one sweep serves the episodes and every certificate; the
    sweep's chunks, the episodes and the certificates' shards go to ``executor``)."""
    table = action_table(policy, executor=executor)
    roll = collect_states(
        policy,
        env_id,
        episodes=episodes,
        seed=seed,
        max_steps=max_steps,
        table=table,
        executor=executor,
    )
    radii = [
        certify(policy, roll.states, t, table=table, executor=executor).radius for t in threats
    ]
    return [float(np.median(r)) for r in radii], len(roll.states)


# ------------------------------------------------------------------ the whole table
@dataclass(frozen=True)
class PairResult:
    """One environment's pair of rows."""

    env_id: str
    """The environment."""
    pair: ModelPair
    """Which checkpoints."""
    suite: Suite
    """The shipped suite it ran."""
    specs: tuple[AttackSpec, ...]
    """The specs that ran (the suite's, with any RS training overrides)."""
    nominal: ModelRun
    """The nominal model's measurements."""
    robust: ModelRun
    """The certificate-guided model's measurements."""


@dataclass(frozen=True)
class Table1:
    """What one run of the script measured, ready to render."""

    command: str
    """The command line that produced it."""
    episodes: int
    """Seeded episodes per row."""
    seed: int
    """Episode ``i`` is reset with ``seed + i``."""
    results: tuple[PairResult, ...]
    """Measured pairs in Table I order."""
    missing: tuple[str, ...]
    """Lines saying which Table I environments have no pair (and why)."""
    unpaired: tuple[str, ...]
    """Checkpoints without their partner."""
    skipped: tuple[str, ...]
    """Pairs of environments outside Table I."""
    rs_training: dict
    """Robust Sarsa training settings changed from the defaults."""
    max_steps: int | None
    """Episode cap, if any."""
    seconds: float
    """Wall time of the whole run."""


def build_table(
    *,
    models: Path,
    suites: Path,
    episodes: int,
    seed: int,
    envs: tuple[str, ...] = (),
    rs_training: dict | None = None,
    max_steps: int | None = None,
    command: str = "",
    progress: Progress | None = None,
    log=print,
    executor: Executor | None = None,
) -> Table1:
    """Run every Table I pair found in ``models`` and collect the results.

    ``executor``: where the work runs (default: this process); the results do not depend on it.
    """
    t0 = time.perf_counter()
    progress = progress or cli_progress(True)
    wanted = [e for e in ENVIRONMENTS if not envs or e[0] in envs or e[1] in envs]
    pairs, unpaired = discover_pairs(models)
    by_env: dict[str, list[ModelPair]] = {}
    for pair in pairs:
        env_id = load(pair.nominal).env_id
        partner = load(pair.robust).env_id
        if env_id != partner:
            unpaired.append(f"{pair.prefix} (nominal is for {env_id}, robust for {partner})")
            continue
        by_env.setdefault(env_id, []).append(pair)
    table1_ids = {e[0] for e in ENVIRONMENTS}
    skipped = [
        f"{p.prefix} ({env})" for env, ps in by_env.items() if env not in table1_ids for p in ps
    ]
    suite_of = table1_suites(suites)
    results, missing = [], []
    for env_id, short, title in wanted:
        if env_id not in by_env:
            missing.append(
                f"{title} ({env_id}): no `{short}-<algo>-nominal` / "
                f"`{short}-<algo>-robust` pair in the models folder"
            )
            continue
        if env_id not in suite_of:
            missing.append(f"{title} ({env_id}): no table1-*.toml suite for this environment")
            continue
        suite = suite_of[env_id]
        check_suite_matches_paper(suite)
        specs = with_rs_training(suite.specs, rs_training or {})
        for pair in by_env[env_id]:
            runs = []
            for path in (pair.nominal, pair.robust):
                log(f"{title}: {path.stem} ...")
                runs.append(
                    run_model(
                        path,
                        suite,
                        specs,
                        episodes=episodes,
                        seed=seed,
                        max_steps=max_steps,
                        progress=progress,
                        executor=executor,
                    )
                )
                log(f"{title}: {path.stem} done in {runs[-1].seconds:.0f} s")
            results.append(PairResult(env_id, pair, suite, specs, *runs))
    return Table1(
        command=command,
        episodes=episodes,
        seed=seed,
        results=tuple(results),
        missing=tuple(missing),
        unpaired=tuple(unpaired),
        skipped=tuple(skipped),
        rs_training=dict(rs_training or {}),
        max_steps=max_steps,
        seconds=time.perf_counter() - t0,
    )


# ------------------------------------------------------------------ Markdown
def ms(mean: float, std: float) -> str:
    return f"{mean:.1f} ± {std:.1f}"


def cert(x: float | None) -> str:
    if x is None:
        return "-"
    return "inf" if math.isinf(x) else f"{x:.4g}"


def _ratio(robust: float, nominal: float) -> str:
    if math.isinf(robust) and math.isinf(nominal):
        return "-"
    if nominal == 0:
        return "inf" if robust > 0 else "-"
    return "inf" if math.isinf(robust) else f"{robust / nominal:.2f}"


def _title(env_id: str) -> str:
    return next(t for e, _, t in ENVIRONMENTS if e == env_id)


def _header(specs: tuple[AttackSpec, ...]) -> list[str]:
    names = {"gaussian": "Gaussian σ", "pgd": "PGD ε", "rs": "RS ε"}
    cols = ["w/o perturbation"]
    for s in specs:
        steps = getattr(s.config, "steps", None)
        extra = f" ({steps} steps)" if s.kind is not AttackKind.GAUSSIAN and steps else ""
        cols.append(
            f"{names.get(s.kind.value, s.kind.value + ' ' + s.kind.budget_key)}={s.budget:g}{extra}"
        )
    return cols


def _our_cells(run: ModelRun, specs) -> list[str]:
    cells = [ms(run.clean.mean, run.clean.std)]
    for s in specs:
        if s.label in run.not_applicable:
            cells.append("n/a")
        else:
            r = run.rows[s.label]
            cells.append(ms(r.mean, r.std))
    return cells


def _paper_cells(values, specs) -> list[str]:
    """The paper's row; attacks the suite adds after the paper's columns get "-" (not in it)."""
    return [ms(*v) for v in values] + ["-"] * (1 + len(specs) - len(values))


def row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def render_pair(res: PairResult, episodes: int) -> list[str]:
    """The Markdown of one environment: returns, action-change rates, certificates."""
    title, paper = _title(res.env_id), PAPER[res.env_id]
    header = ["model", *_header(res.specs)]
    lines = [
        f"### {title} (`{res.env_id}`, models `{res.pair.prefix}-nominal` / "
        f"`{res.pair.prefix}-robust`)",
        "",
        f"Suite `attacks/{res.suite.path.name}`; threat model {_threat(res.suite)}. "
        f"Ours: mean ± std over {episodes} seeded episodes, both models on the same seeds. "
        "Paper: the Nominal and SARob rows of its Table I.",
        "",
        row(header),
        row(["---"] * len(header)),
        row(["Nominal (ours)", *_our_cells(res.nominal, res.specs)]),
        row(["SaRob (ours)", *_our_cells(res.robust, res.specs)]),
        row(["Nominal (paper)", *_paper_cells(paper["Nominal"], res.specs)]),
        row(["SARob (paper)", *_paper_cells(paper["SARob"], res.specs)]),
        "",
        _comparison(res),
        "",
        "Share of steps whose action the perturbation changed (ours):",
        "",
        row(["model", *header[2:]]),
        row(["---"] * (len(header) - 1)),
    ]
    for label, run in (("Nominal (ours)", res.nominal), ("SaRob (ours)", res.robust)):
        rates = [
            "n/a"
            if s.label in run.not_applicable
            else f"{run.rows[s.label].stats.action_change_rate:.1%}"
            for s in res.specs
        ]
        lines.append(row([label, *rates]))
    lines += ["", *_certificate_lines(res), "", *_detail_lines(res)]
    return lines


def _means(run: ModelRun, specs) -> list[float | None]:
    out = [run.clean.mean]
    for s in specs:
        out.append(None if s.label in run.not_applicable else run.rows[s.label].mean)
    return out


def _tally(robust, nominal) -> tuple[int, int, int]:
    """Columns where ``robust`` is higher, equal and lower, compared as the table shows them."""
    pairs = [
        (float(f"{r:.1f}"), float(f"{n:.1f}"))  # as _ms prints them
        for r, n in zip(robust, nominal)
        if r is not None and n is not None
    ]
    return (
        sum(r > n for r, n in pairs),
        sum(r == n for r, n in pairs),
        sum(r < n for r, n in pairs),
    )


def _comparison(res: PairResult) -> str:
    """One sentence: in how many columns the robust row beats the nominal one, ours and paper's."""
    hi, eq, lo = _tally(_means(res.robust, res.specs), _means(res.nominal, res.specs))
    paper = PAPER[res.env_id]
    p_hi, p_eq, p_lo = _tally([m for m, _ in paper["SARob"]], [m for m, _ in paper["Nominal"]])
    return (
        f"Mean return of SaRob (ours) against Nominal (ours): higher in {hi}, equal in {eq}, "
        f"lower in {lo} of our {hi + eq + lo} columns (the paper's SARob against its Nominal: "
        f"higher in {p_hi}, equal in {p_eq}, lower in {p_lo} of its {p_hi + p_eq + p_lo})."
    )


def _threat(suite: Suite, short: bool = False) -> str:
    norm = Norm.parse(suite.norm or Norm.INF).value
    kind = suite.weights.kind if suite.weights is not None else WeightsKind.UNIT
    if kind is WeightsKind.RANGE and short:
        return f"l_{norm}, fraction of each grid range (the suite's units)"
    if kind is WeightsKind.RANGE:
        return f"l_{norm}, eps and sigma as a fraction of each grid dimension's range"
    if suite.weights is None:
        return f"l_{norm}, eps and sigma in state units"
    return f"l_{norm}, weights {list(suite.weights.values or ())}"


def _certificate_lines(res: PairResult) -> list[str]:
    n, r = res.nominal, res.robust
    lines = [
        "Median exact certificate over the states each model visits in its clean episodes:",
        "",
        "| certificate | Nominal (ours) | SaRob (ours) | ratio SaRob / Nominal |",
        "| --- | --- | --- | --- |",
        f"| l_inf, state units | {cert(n.median_certificate)} ({n.states} states) | "
        f"{cert(r.median_certificate)} ({r.states} states) | "
        f"{_ratio(r.median_certificate, n.median_certificate)} |",
    ]
    if n.median_certificate_threat is not None:
        lines.append(
            f"| {_threat(res.suite, short=True)} | {cert(n.median_certificate_threat)} | "
            f"{cert(r.median_certificate_threat)} | "
            f"{_ratio(r.median_certificate_threat, n.median_certificate_threat)} |"
        )
    return lines


def _detail_lines(res: PairResult) -> list[str]:
    lines = []
    for run in (res.nominal, res.robust):
        info = run.info
        trained = info.get("command", "no training command recorded")
        budget = (
            f"{info['steps']:,} steps" if isinstance(info.get("steps"), int) else "unknown budget"
        )
        lines.append(
            f"- `{run.name}` (sha256 {run.sha256[:12]}): trained with `{trained}` "
            f"({budget}); evaluated in {run.seconds:.0f} s."
        )
        if run.violations:
            lines.append(
                f"  - **CONSISTENCY VIOLATIONS: {run.violations}** (an attack changed "
                "an action below the certificate: a bug)"
            )
        for label, why in run.not_applicable.items():
            lines.append(f"  - {label}: does not apply ({why})")
        baselines = [r for k, r in run.rows.items() if k.endswith("(baseline)")]
        if baselines:
            shown = ", ".join(f"eps={b.spec.budget:g}: {ms(b.mean, b.std)}" for b in baselines)
            lines.append(
                f"  - uniform random noise at the attack budgets (sanity baseline): {shown}"
            )
        for w in run.warnings:
            lines.append(f"  - warning: {w}")
    return lines


WHY_DIFFERENT = """\
## Why our numbers differ from the paper's

- **Units of sigma and eps.** The paper does not say in which units its budgets are measured.
  The Mountain Car suite reads them as a fraction of each grid dimension's range (so the
  velocity noise stays in proportion to its ±0.07 range); the other suites use state units.
  Another reading gives other numbers, and the paper's nominal models may have seen inputs in
  other scales.
- **Environment variants.** B1 and ACC are not gymnasium environments; this project implements
  one published variant of each (B1: one Euler step of 0.2 s, `|u| <= 1`, -2 per step and -600
  when unsafe; ACC: our own tracking reward, see `docs/environments.md`). The paper does not
  give its reward for ACC, so the ACC returns are not on the paper's scale at all. Pendulum and
  Mountain Car are gymnasium 1.x versions.
- **Training budget and algorithms.** Our checkpoints are trained on a small CPU budget (see each
  model's training command above), with our DQN/continuous-control trainers and one seed each;
  the paper trains longer, with its own implementations, and the compared methods are tuned.
- **The grid.** Each model's abstraction grid is this project's default for the environment
  (`docs/environments.md`), not necessarily the paper's granularity.
- **The robust objective.** The paper's Eq. 6 loss has a zero gradient almost everywhere; our
  certificate-guided models train on a differentiable surrogate that pushes the same
  certificates up (`sarob_audit/train/robust.py`). The certificate table above measures whether
  it did.
- **Continuous actions are "the same" within `tau`.** A continuous-action certificate counts two
  actions as the same when they differ by at most the model's `tau` (Pendulum 1.0, a quarter of
  the torque range; B1 and ACC 0.1), and the action-change shares above count only larger
  changes. A certificate promises no more than that: an attack that moves the action by less
  than `tau` at every step changes no action in this sense and can still lose the episode.
  Where a row's action-change share is near zero while its return still falls (compare a
  system's two tables), that is what happened. The paper does not say how it treats continuous
  actions, and we do not know why its SARob rows improve where ours do not.
- **The attacks.** Gradient attacks differentiate through the abstraction layer's floor with a
  straight-through (BPDA) backward pass; without it they would find nothing and the models would
  look more robust than they are. Our Robust Sarsa critics are our own, trained on each victim's
  rollouts (settings at the top); the paper's critics and their training are not published.
- **Statistics.** Ours: population std over the stated episodes, seeds `seed + i`. The paper
  does not state its seeds.
"""


def render_markdown(t: Table1) -> str:
    """The whole document (a pure function of the measurements)."""
    lines = [
        "# SaRob Table I, reproduced",
        "",
        "Generated by:",
        "",
        "```console",
        f"$ {t.command}",
        "```",
        "",
        "Nominal against certificate-guided (SaRob, ours) models on the paper's Table I systems "
        "and settings, run through the shipped suites in `attacks/`. The paper's numbers are its "
        "Nominal and SARob rows, quoted from its Table I for comparison; they were not measured "
        "here. Returns are accumulated rewards, higher is better.",
        "",
        f"Episodes: {t.episodes} per row; episode i is reset with seed {t.seed} + i for every "
        f"row of both models. Wall time of this run: {t.seconds / 60:.1f} min "
        "(Robust Sarsa critics are cached, so a rerun is faster).",
    ]
    if t.max_steps is not None:
        lines += [
            "",
            f"**Episodes were cut after {t.max_steps} steps: this table is a quick look "
            "and not comparable with the paper's.**",
        ]
    rs = ", ".join(f"{k}={v}" for k, v in t.rs_training.items())
    defaults = RSTraining()
    lines += [
        "",
        "Robust Sarsa critics: "
        + (
            f"training settings changed to {rs} (to keep the run "
            "short); the rest as in `docs/attacks.md`."
            if rs
            else f"default training ({defaults.train_steps:,} TD steps on "
            f"{defaults.data_episodes} victim episodes, see `docs/attacks.md`)."
        ),
    ]
    if t.missing or t.unpaired or t.skipped:
        lines += ["", "## Missing", ""]
        lines += [f"- {m}" for m in t.missing]
        lines += [f"- checkpoint without its partner: `{u}`" for u in t.unpaired]
        lines += [f"- pair outside Table I, not run: `{s}`" for s in t.skipped]
    lines += ["", "## Results", ""]
    if not t.results:
        lines.append("No Table I pair was found: nothing was measured.")
    for res in t.results:
        lines += [*render_pair(res, t.episodes), ""]
    lines += ["", WHY_DIFFERENT.rstrip()]
    return "\n".join(lines).rstrip() + "\n"


# ------------------------------------------------------------------ command line
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--episodes", type=int, default=20, help="seeded episodes per row (>= 20 for the table)"
    )
    p.add_argument("--seed", type=int, default=0, help="episode i is reset with seed + i")
    p.add_argument(
        "--out", type=Path, default=Path("docs/table1.md"), help="Markdown file to write"
    )
    p.add_argument(
        "--models", type=Path, default=None, help="folder of checkpoints (default: bundled)"
    )
    p.add_argument("--suites", type=Path, default=REPO / "attacks", help="folder of table1-*.toml")
    p.add_argument(
        "--env",
        action="append",
        default=[],
        help="only this environment (id or short name: mountaincar, b1, pendulum, acc); repeatable",
    )
    p.add_argument("--rs-training", default=None, help="RS critic settings, e.g. train_steps=5000")
    p.add_argument("--max-steps", type=int, default=None, help="cap episodes (quick look only)")
    p.add_argument("--quiet", action="store_true", help="no progress bars or status lines")
    add_backend_options(p)
    return p


def run_script(args, build, render, bugs) -> int:
    """Check the shared options, ``build()`` the table and write ``render(table)`` atomically to
    ``args.out``; 0 on success, 1 when ``bugs(table)`` counts consistency violations."""
    torch.set_num_threads(1)
    try:
        if args.episodes < 1:
            raise UsageError(f"--episodes must be at least 1, got {args.episodes}")
        if args.max_steps is not None and args.max_steps < 1:
            raise UsageError(f"--max-steps must be at least 1, got {args.max_steps}")
        table = build()
    except SarobError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    write_atomic(args.out, render(table))
    if not args.quiet:
        print(f"wrote {args.out}", file=sys.stderr)
    return 1 if bugs(table) else 0


def status_log(quiet: bool):
    """Where status lines go: stderr, or nowhere with ``--quiet``."""
    return (lambda *_: None) if quiet else (lambda m: print(m, file=sys.stderr))


def main(argv: list[str] | None = None) -> int:
    """Run the table and write the Markdown atomically; 0 on success, 1 on a consistency bug."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)

    def build() -> Table1:
        known = {x for e in ENVIRONMENTS for x in e[:2]}
        bad = [e for e in args.env if e not in known]
        if bad:
            raise UsageError(
                f"--env {bad[0]!r} is not a Table I environment; use one of "
                + ", ".join(e[1] for e in ENVIRONMENTS)
            )
        rs_training = parse_rs_training(args.rs_training)
        with open_backend(args) as executor:
            return build_table(
                models=args.models or bundled_dir(),
                suites=args.suites,
                episodes=args.episodes,
                seed=args.seed,
                envs=tuple(args.env),
                rs_training=rs_training,
                max_steps=args.max_steps,
                command=shlex.join(["python", SCRIPT, *argv]),
                progress=cli_progress(args.quiet),
                log=status_log(args.quiet),
                executor=executor,
            )

    def bugs(t: Table1) -> int:
        return sum(r.violations for res in t.results for r in (res.nominal, res.robust))

    return run_script(args, build, render_markdown, bugs)


if __name__ == "__main__":
    sys.exit(main())
