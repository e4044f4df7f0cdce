"""``sarob-audit report [MODEL]``: certify, attack, and write an HTML, Markdown and JSON report."""

from __future__ import annotations

import os
import shlex
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.markup import escape

from sarob_audit.backends import Backend
from sarob_audit.certify.strategy import DEFAULT_CELL_BUDGET, CertifyOptions, Strategy
from sarob_audit.cli.common import (
    DEFAULT_EPISODES,
    DEFAULT_PIXELS,
    SUITE_DEFAULTS,
    at_least,
    backend_option,
    check_output_folder,
    handle_errors,
    load_model,
    model_argument,
    model_defaults,
    open_executor,
    out,
    parse_floats,
    parse_weights,
    ray_address_option,
    seed_option,
    settle,
    strategy_option,
    threat_model,
)
from sarob_audit.core.threat import NORM_LABELS, Norm
from sarob_audit.errors import ConfigError, UsageError
from sarob_audit.models import DEFAULT_MODEL
from sarob_audit.numbers import vector
from sarob_audit.progress import cli_progress
from sarob_audit.reports.gates import check_planned_rows, evaluate, parse_gates
from sarob_audit.reports.jsonfmt import load_results, read_document
from sarob_audit.reports.model import DEFAULT_EPS, AuditReport

if TYPE_CHECKING:
    from sarob_audit.audit.pipeline import AuditConfig

# The options above import neither torch nor matplotlib: --help and --from stay quick. The
# computing modules (certification, attacks) and the renderers (figures) load inside the command.

#: Where reports go unless --out says otherwise.
DEFAULT_FOLDER = Path("reports")
#: Options an image model refuses (parameter -> flag): maps, norms, gates and vector documents.
VECTOR_ONLY = {
    "suite": "--suite",
    "norm": "--norm",
    "weights": "--weights",
    "eps": "--eps",
    "dims": "--dims",
    "slices": "--slices",
    "strategy": "--strategy",
    "tau": "--tau",
    "cell_budget": "--cell-budget",
    "fail_under": "--fail-under",
    "certify_json": "--certify-json",
    "attack_json": "--attack-json",
    "top": "--top",
}


def parse_dims(text: str | None) -> tuple[int, int] | None:
    """``"0,2"`` -> ``(0, 2)``, or :class:`UsageError`."""
    if text is None:
        return None
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(p.lstrip("-").isdigit() for p in parts):
        raise UsageError(f"--dims expects two dimension numbers such as 0,1, got {text!r}")
    return int(parts[0]), int(parts[1])


def _from_command_line(ctx: typer.Context, name: str) -> bool:
    # Compared by name: typer may ship its own copy of click and of its ParameterSource enum.
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "COMMANDLINE"


def command_line(ctx: typer.Context) -> str:
    """The command as the user gave it (options from the command line only), shell-quoted."""
    words = ["sarob-audit", ctx.info_name or "report"]
    for param in ctx.command.params:
        if not _from_command_line(ctx, param.name):
            continue
        value = ctx.params[param.name]
        if param.param_type_name == "argument":
            words.append(str(value))
            continue
        flag = max(param.opts, key=len)
        if getattr(param, "is_flag", False):
            words.append(flag)
            continue
        for v in value if isinstance(value, (list, tuple)) else [value]:
            words += [flag, str(getattr(v, "value", v))]
    return " ".join(shlex.quote(w) for w in words)


#: Options that change what is computed, and so mean nothing with --from (parameter -> flag).
_COMPUTING = {
    "model": "MODEL",
    "suite": "--suite",
    "certify_json": "--certify-json",
    "attack_json": "--attack-json",
    "no_attacks": "--no-attacks",
    "norm": "--norm",
    "weights": "--weights",
    "eps": "--eps",
    "episodes": "--episodes",
    "seed": "--seed",
    "dims": "--dims",
    "slices": "--slices",
    "top": "--top",
    "strategy": "--strategy",
    "tau": "--tau",
    "cell_budget": "--cell-budget",
    "backend": "--backend",
    "ray_address": "--ray-address",
}


def _rerender(ctx, source: Path, out_dir: Path | None, gates) -> tuple[AuditReport, Path]:
    clash = [name for name in _COMPUTING if _from_command_line(ctx, name)]
    if clash:
        raise UsageError(
            f"--from re-renders earlier results and cannot be combined with {_COMPUTING[clash[0]]}"
            ": it would be ignored (run without --from to recompute)"
        )
    from sarob_audit.reports.assemble import with_gates

    report = load_results(source)
    if not gates:
        gates = parse_gates(g.text for g in report.verdict.gates)
    report = with_gates(report, evaluate(report, gates))
    folder = source if source.is_dir() else source.parent
    return report, out_dir or folder


def _config(ctx, policy, gates, **opts) -> AuditConfig:
    """The audit's configuration: options given on the command line, then the suite's, then
    the defaults (:func:`~sarob_audit.cli.options.settle`)."""
    from sarob_audit.audit.pipeline import AuditConfig

    suite = opts["suite"]
    loaded = None
    if suite is not None:
        from sarob_audit.attacks.suite import load_suite

        loaded = load_suite(suite)
        loaded.check_model(policy.env_id)
    given = {k: opts[k] if _from_command_line(ctx, k) else None for k in SUITE_DEFAULTS}
    defaults = {**SUITE_DEFAULTS, **{k: opts[k] for k in SUITE_DEFAULTS}}
    run = settle(given, loaded, defaults, model_defaults(policy))
    return AuditConfig(
        threat=threat_model(policy, run["norm"], run["weights"], opts["tau"]),
        options=CertifyOptions(opts["strategy"], opts["cell_budget"]),
        eps=tuple(parse_floats(opts["eps"], "--eps")),
        extra_eps=tuple(g.eps for g in gates if g.eps is not None),
        episodes=int(run["episodes"]),
        seed=int(run["seed"]),
        top=opts["top"],
        dims=opts["dims"],
        slices=opts["slices"],
        suite=suite,
        attacks=not opts["no_attacks"],
    )


def _saved(certify_json: Path | None, attack_json: Path | None):
    """Saved ``certify --json`` and ``attack --json`` results, decoded (None when not given)."""
    from sarob_audit.attacks.document import AttackRecord
    from sarob_audit.certify.document import CertifyRecord

    attacks = (
        AttackRecord.from_document(read_document(attack_json, "attack")) if attack_json else None
    )
    certs = (
        CertifyRecord.from_document(read_document(certify_json, "certify"))
        if certify_json
        else None
    )
    return certs, attacks


def _check_gate_rows(policy, config: AuditConfig, gates, attacks) -> None:
    """Attack gates must each select one row of the table-to-be, before any work starts."""
    from sarob_audit.audit.suite import planned_rows, record_rows

    if attacks is not None:
        check_planned_rows(gates, record_rows(attacks))
    elif config.attacks:
        check_planned_rows(gates, planned_rows(policy, config))


def _audit(
    ctx, model: str | None, policy, gates, opts: dict, saved, progress, where
) -> AuditReport:
    """Run the audit of the loaded model (or read saved results) and assemble the report.

    ``where``: ``(--backend, --ray-address)``, opened once every input has been checked.
    """
    from sarob_audit.audit.pipeline import check_saved, run_audit
    from sarob_audit.reports.assemble import assemble

    _check_gates_need(gates, not opts["no_attacks"] or saved[1] is not None)
    config = _config(ctx, policy, gates, **opts)
    certificates, attacks = _saved(*saved)
    check_saved(policy, certificates, attacks)
    _check_gate_rows(policy, config, gates, attacks)
    with open_executor(*where) as executor:
        result = run_audit(
            policy,
            config,
            certificates=certificates,
            attacks=attacks,
            progress=progress,
            executor=executor,
        )
    return assemble(
        result, checkpoint=model or DEFAULT_MODEL, command=command_line(ctx), gates=gates
    )


def _print_outcome(report: AuditReport, folder: Path) -> None:
    """Failing gates and checks first, then passing gates, then where the report went."""
    v = report.verdict

    def gate_line(g) -> str:
        return escape(f"{g.metric} = {g.shown}, required {g.op} {g.threshold}")

    for g in v.gates:
        if not g.passed:
            out.print(f"[bold red]FAIL[/] {gate_line(g)}", highlight=False)
    for c in v.checks:
        if not c.passed:
            out.print(f"[bold red]FAIL[/] {escape(f'{c.name} check: {c.detail}')}", highlight=False)
    for g in v.gates:
        if g.passed:
            out.print(f"[green]pass[/] {gate_line(g)}", highlight=False)
    t = report.threat_model
    label = NORM_LABELS.get(t.norm, t.norm)
    threat = escape(f"{label}, weights {t.weights_kind} {vector(t.weights)}")
    out.print(f"threat {threat}", highlight=False)
    verdict = "[bold green]PASS[/]" if report.passed else "[bold red]FAIL[/]"
    where = escape(f"{folder}/ (index.html, report.md, results.json)")
    out.print(f"{verdict} report written to {where}", highlight=False)


def _check_gates_need(gates, attacks: bool) -> None:
    """Refuse attack gates up front when no attack will run (before any work)."""
    for g in gates:
        if g.selector is not None and not attacks:
            raise UsageError(f"gate {g.text!r} needs attack results: drop --no-attacks or the gate")


@handle_errors
def report(
    ctx: typer.Context,
    model: str = model_argument(),
    out_dir: Path = typer.Option(
        None, "--out", help="Report folder (default: reports/<model name>)."
    ),
    suite: Path = typer.Option(
        None, "--suite", help="Attack suite file (TOML); default: gaussian, pgd and cell at --eps."
    ),
    no_attacks: bool = typer.Option(
        False, "--no-attacks", help="Certify and map only; run no attack."
    ),
    norm: Norm = typer.Option(
        Norm.INF,
        "--norm",
        help="Perturbation norm of certificates and attacks: inf, 2 or 1 (default: the suite's, "
        "else the model's, else inf).",
    ),
    weights: str = typer.Option(
        None,
        "--weights",
        help="Norm weights: 'range' (U - L), 'std' (the state std the checkpoint records) or "
        "comma-separated numbers (default: the suite's, else the model's, else 1).",
    ),
    eps: str = typer.Option(
        ",".join(f"{e:g}" for e in DEFAULT_EPS), "--eps", help="Budgets for the certified fraction."
    ),
    episodes: int = typer.Option(
        DEFAULT_EPISODES,
        "--episodes",
        help="Seeded episodes (certified states and every attack row).",
    ),
    seed: int = seed_option(),
    dims: str = typer.Option(
        None, "--dims", help="Grids with more than 2 dimensions: the pair to map, e.g. 0,2."
    ),
    slices: int = typer.Option(
        3, "--slices", help="Grids with more than 2 dimensions: slices through chosen states."
    ),
    top: int = typer.Option(5, "--top", help="How many smallest-certificate states to list."),
    strategy: Strategy = strategy_option("Certification: "),
    tau: float = typer.Option(
        None, "--tau", help="Continuous actions: same action within this l_inf distance."
    ),
    cell_budget: int = typer.Option(
        DEFAULT_CELL_BUDGET, "--cell-budget", help="Local strategy: cells per state."
    ),
    fail_under: list[str] = typer.Option(
        None, "--fail-under", help="CI gate, e.g. 'certified@0.01>=0.9' (repeatable)."
    ),
    from_results: Path = typer.Option(
        None, "--from", help="Re-render an earlier results.json without recomputing."
    ),
    certify_json: Path = typer.Option(
        None, "--certify-json", help="Use this 'certify --json' output instead of certifying."
    ),
    attack_json: Path = typer.Option(
        None, "--attack-json", help="Use this 'attack --json' output instead of attacking."
    ),
    pixels: str = typer.Option(
        DEFAULT_PIXELS, "--pixels", help="Image models: budgets in pixel units (1 = 1/255)."
    ),
    max_frames: int = typer.Option(
        32, "--max-frames", help="Image models: frames audited, evenly from the episodes."
    ),
    states: Path = typer.Option(
        None, "--states", help="Image models: audit the (B, C, H, W) frames in this .npy file."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
    backend: Backend = backend_option(),
    ray_address: str = ray_address_option(),
) -> None:
    """Certify and attack a model, then write index.html, report.md and results.json.

    Exit codes: 0 every gate passed, 1 a gate or the consistency check failed, 2 usage error,
    3 bad input, 5 a file or folder could not be read or written.
    """
    gates = parse_gates(fail_under)
    dims_pair = parse_dims(dims)
    at_least(episodes, "--episodes")
    if out_dir is not None:
        check_output_folder(out_dir.parent, out_dir)
    policy = None if from_results is not None else load_model(model)
    from sarob_audit.cli.images import (
        budgets,
        frames_for,
        given,
        refuse_pixels,
        refuse_vector_options,
        report_images,
    )

    if policy is not None:
        from sarob_audit.core.policy import is_image

        refuse_pixels(ctx, policy)
        if given(ctx, "states") and not is_image(policy):
            raise ConfigError("--states is for image models in report (use certify --states)")
    if policy is not None and is_image(policy):
        from sarob_audit.audit.images import ImageAuditConfig

        refuse_vector_options(ctx, VECTOR_ONLY, policy)
        frames, source = frames_for(policy, states, episodes, seed, max_frames)
        config = ImageAuditConfig(
            budgets=budgets(pixels), episodes=0 if no_attacks else min(episodes, 3), seed=seed
        )
        name = Path(str(model)).stem if model else "image"
        return report_images(policy, frames, source, config, out_dir or DEFAULT_FOLDER / name)
    if from_results is not None:
        result, folder = _rerender(ctx, from_results, out_dir, gates)
    else:
        opts = dict(
            suite=suite,
            norm=norm,
            weights=parse_weights(weights),
            episodes=episodes,
            seed=seed,
            eps=eps,
            strategy=strategy,
            tau=tau,
            cell_budget=cell_budget,
            top=top,
            dims=dims_pair,
            slices=slices,
            no_attacks=no_attacks,
        )
        saved = (certify_json, attack_json)
        where = (backend, ray_address)
        result = _audit(ctx, model, policy, gates, opts, saved, cli_progress(quiet), where)
        folder = out_dir or DEFAULT_FOLDER / result.title
    from sarob_audit.reports.output import append_step_summary, write_report

    write_report(result, folder)
    summary = os.environ.get("GITHUB_STEP_SUMMARY")
    if summary:
        append_step_summary(summary, result)
    _print_outcome(result, folder)
    if not result.passed:
        raise typer.Exit(1)
