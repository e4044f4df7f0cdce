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
    SUITE_DEFAULTS,
    at_least,
    backend_option,
    check_output_folder,
    handle_errors,
    load_model,
    max_frames_option,
    model_argument,
    model_defaults,
    norm_option,
    open_executor,
    out,
    parse_floats,
    parse_weights,
    pixels_option,
    quiet_option,
    ray_address_option,
    seed_option,
    settle,
    strategy_option,
    tau_option,
    threat_model,
    top_option,
    weights_option,
)
from sarob_audit.core.threat import NORM_LABELS, Norm
from sarob_audit.errors import ConfigError, UsageError
from sarob_audit.models import DEFAULT_MODEL
from sarob_audit.numbers import vector_brief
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
#: Options an image model refuses: maps, norms, gates and vector documents.
VECTOR_ONLY = (
    "suite norm weights eps dims slices strategy tau cell_budget fail_under certify_json "
    "attack_json top"
).split()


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
        if getattr(param, "is_flag", False):
            words.append(_flag(param))
            continue
        for v in value if isinstance(value, (list, tuple)) else [value]:
            words += [_flag(param), str(getattr(v, "value", v))]
    return " ".join(shlex.quote(w) for w in words)


#: Options that change what is computed, and so mean nothing with --from.
_COMPUTING = (
    "model suite certify_json attack_json no_attacks norm weights eps episodes seed dims slices "
    "top strategy tau cell_budget backend ray_address"
).split()


def _flag(param) -> str:
    """How the command line writes ``param``: its longest flag, or ``MODEL`` for the argument."""
    return param.name.upper() if param.param_type_name == "argument" else max(param.opts, key=len)


def flags(ctx: typer.Context, names) -> dict[str, str]:
    """Parameter name -> how the command line writes it, for each of ``names``."""
    params = {p.name: p for p in ctx.command.params}
    return {name: _flag(params[name]) for name in names}


def _rerender(ctx, source: Path, out_dir: Path | None, gates) -> tuple[AuditReport, Path]:
    clash = [flag for name, flag in flags(ctx, _COMPUTING).items() if _from_command_line(ctx, name)]
    if clash:
        raise UsageError(
            f"--from re-renders earlier results and cannot be combined with {clash[0]}: it "
            "would be ignored (run without --from to recompute)"
        )
    from sarob_audit.reports.assemble import with_gates

    report = load_results(source)
    if not gates:
        gates = parse_gates(g.text for g in report.verdict.gates)
    report = with_gates(report, evaluate(report, gates))
    folder = source if source.is_dir() else source.parent
    return report, out_dir or folder


def _config(ctx, policy, gates, weights) -> AuditConfig:
    """The audit's configuration: options given on the command line, then the suite's, then
    the checkpoint's, then the defaults (:func:`~sarob_audit.cli.common.settle`)."""
    from sarob_audit.audit.pipeline import AuditConfig

    p = {**ctx.params, "weights": weights}
    loaded = None
    if p["suite"] is not None:
        from sarob_audit.attacks.suite import load_suite

        loaded = load_suite(p["suite"])
        loaded.check_model(policy.env_id)
    given = {k: p[k] if _from_command_line(ctx, k) else None for k in SUITE_DEFAULTS}
    defaults = {**SUITE_DEFAULTS, **{k: p[k] for k in SUITE_DEFAULTS}}
    run = settle(given, loaded, defaults, model_defaults(policy))
    return AuditConfig(
        threat=threat_model(policy, run["norm"], run["weights"], p["tau"]),
        options=CertifyOptions(p["strategy"], p["cell_budget"]),
        eps=tuple(parse_floats(p["eps"], "--eps")),
        extra_eps=tuple(g.eps for g in gates if g.eps is not None),
        episodes=int(run["episodes"]),
        seed=int(run["seed"]),
        top=p["top"],
        dims=parse_dims(p["dims"]),
        slices=p["slices"],
        suite=p["suite"],
        attacks=not p["no_attacks"],
    )


def _saved(certify_json: Path | None, attack_json: Path | None):
    """Saved ``certify --json`` and ``attack --json`` results, decoded (None when not given)."""
    from sarob_audit.attacks.document import AttackRecord
    from sarob_audit.certify.document import CertifyRecord

    def read(path: Path | None, record, what: str):
        return None if path is None else record.from_document(read_document(path, what))

    attacks = read(attack_json, AttackRecord, "attack")
    return read(certify_json, CertifyRecord, "certify"), attacks


def _check_gate_rows(policy, config: AuditConfig, gates, attacks) -> None:
    """Attack gates must each select one row of the table-to-be, before any work starts."""
    from sarob_audit.audit.suite import planned_rows, record_rows

    if attacks is not None:
        check_planned_rows(gates, record_rows(attacks))
    elif config.attacks:
        check_planned_rows(gates, planned_rows(policy, config))


def _audit(ctx, policy, gates) -> AuditReport:
    """Run the audit of the loaded model (or read saved results) and assemble the report.

    The executor of ``--backend`` opens once every input has been checked.
    """
    from sarob_audit.audit.pipeline import check_saved, run_audit
    from sarob_audit.reports.assemble import assemble

    p = ctx.params
    weights = parse_weights(p["weights"])
    _check_gates_need(gates, not p["no_attacks"] or p["attack_json"] is not None)
    config = _config(ctx, policy, gates, weights)
    certificates, attacks = _saved(p["certify_json"], p["attack_json"])
    check_saved(policy, certificates, attacks)
    _check_gate_rows(policy, config, gates, attacks)
    with open_executor(p["backend"], p["ray_address"]) as executor:
        result = run_audit(
            policy,
            config,
            certificates=certificates,
            attacks=attacks,
            progress=cli_progress(p["quiet"]),
            executor=executor,
        )
    return assemble(
        result, checkpoint=p["model"] or DEFAULT_MODEL, command=command_line(ctx), gates=gates
    )


def _is_image(ctx, policy) -> bool:
    """Whether ``policy`` is an image model (a vector model refuses the image options)."""
    from sarob_audit.cli.images import refuse_pixels
    from sarob_audit.core.policy import is_image

    refuse_pixels(ctx, policy)
    if _from_command_line(ctx, "states") and not is_image(policy):
        raise ConfigError("--states is for image models in report (use certify --states)")
    return is_image(policy)


def _image_report(ctx, policy, out_dir: Path | None) -> None:
    """The image audit: frames, certified intervals and attacks at pixel budgets."""
    from sarob_audit.audit.images import ImageAuditConfig
    from sarob_audit.cli.images import budgets, frames_for, refuse_vector_options, report_images

    p = ctx.params
    refuse_vector_options(ctx, flags(ctx, VECTOR_ONLY), policy)
    frames, source = frames_for(policy, p["states"], p["episodes"], p["seed"], p["max_frames"])
    config = ImageAuditConfig(
        budgets=budgets(p["pixels"]),
        episodes=0 if p["no_attacks"] else min(p["episodes"], 3),
        seed=p["seed"],
    )
    name = Path(str(p["model"])).stem if p["model"] else "image"
    with open_executor(p["backend"], p["ray_address"]) as executor:
        report_images(policy, frames, source, config, out_dir or DEFAULT_FOLDER / name, executor)


def _publish(report: AuditReport, folder: Path) -> None:
    """Write the report folder (and the CI job summary), print the outcome, exit 1 on FAIL."""
    from sarob_audit.reports.output import append_step_summary, write_report

    write_report(report, folder)
    summary = os.environ.get("GITHUB_STEP_SUMMARY")
    if summary:
        append_step_summary(summary, report)
    _print_outcome(report, folder)
    if not report.passed:
        raise typer.Exit(1)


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
    threat = escape(f"{label}, weights {t.weights_kind} {vector_brief(t.weights)}")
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
    norm: Norm = norm_option(Norm.INF, " of certificates and attacks"),
    weights: str = weights_option(),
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
    top: int = top_option(),
    strategy: Strategy = strategy_option("Certification: "),
    tau: float = tau_option(),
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
    pixels: str = pixels_option(),
    max_frames: int = max_frames_option("audited"),
    states: Path = typer.Option(
        None, "--states", help="Image models: audit the (B, C, H, W) frames in this .npy file."
    ),
    quiet: bool = quiet_option(),
    backend: Backend = backend_option(),
    ray_address: str = ray_address_option(),
) -> None:
    """Certify and attack a model, then write index.html, report.md and results.json.

    Exit codes: 0 every gate passed, 1 a gate or the consistency check failed, 2 usage error,
    3 bad input, 5 a file or folder could not be read or written.
    """
    gates = parse_gates(fail_under)
    parse_dims(dims)  # refused before the model loads
    at_least(episodes, "--episodes")
    if out_dir is not None:
        check_output_folder(out_dir.parent, out_dir)
    if from_results is not None:
        return _publish(*_rerender(ctx, from_results, out_dir, gates))
    policy = load_model(model)
    if _is_image(ctx, policy):
        return _image_report(ctx, policy, out_dir)
    result = _audit(ctx, policy, gates)
    _publish(result, out_dir or DEFAULT_FOLDER / result.title)
