"""``sarob-audit attack [MODEL] --pgd eps=0.05 ...``: attacks in seeded episodes, checked against certificates."""

from __future__ import annotations

import functools
import inspect
import typing
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.table import Table

from sarob_audit.attacks.catalog import CATALOG, AttackDecl
from sarob_audit.attacks.settings import describe_settings
from sarob_audit.backends import Backend
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.cli.common import (
    SUITE_DEFAULTS,
    at_least,
    backend_option,
    err,
    fail,
    handle_errors,
    load_model,
    model_argument,
    model_defaults,
    norm_option,
    open_executor,
    out,
    parse_weights,
    quiet_option,
    ray_address_option,
    settle,
    tau_option,
    threat_model,
    threat_origin,
    weights_option,
)
from sarob_audit.core.threat import Norm
from sarob_audit.errors import ConsistencyError, UsageError
from sarob_audit.numbers import number, vector_brief
from sarob_audit.progress import cli_progress
from sarob_audit.serialize import dumps

if TYPE_CHECKING:
    from sarob_audit.attacks.report import AttackReport, RunResult


def _attack_option(decl: AttackDecl):
    """The repeatable ``--<kind>`` option of one declared attack."""
    settings = describe_settings(decl.settings)
    return typer.Option(
        None,
        decl.kind.option,
        help=f"{decl.help}, e.g. {decl.kind.option} {decl.example}. Settings: {settings}.",
        show_default=False,
    )


def with_attack_options(command: Callable[..., None]) -> Callable[..., None]:
    """Give ``command`` one ``--<kind>`` option per declared attack, right after MODEL.

    ``command`` takes the attacks' texts as ``**given`` (parameter name -> list of texts);
    typer reads the options from the signature set here, so a new declaration in
    :data:`~sarob_audit.attacks.catalog.CATALOG` becomes an option without editing this file.
    """
    signature = inspect.signature(command)
    params = [p for p in signature.parameters.values() if p.kind is not p.VAR_KEYWORD]
    options = [
        inspect.Parameter(
            d.param,
            inspect.Parameter.POSITIONAL_OR_KEYWORD,
            default=_attack_option(d),
            annotation=list[str],
        )
        for d in CATALOG
    ]

    @functools.wraps(command)
    def wrapper(**kwargs):
        return command(**kwargs)

    wrapper.__signature__ = signature.replace(parameters=[params[0], *options, *params[1:]])
    wrapper.__annotations__ = {
        **typing.get_type_hints(command),
        **{d.param: list[str] for d in CATALOG},
    }
    del wrapper.__wrapped__  # typer must read the signature above, not the function's own
    return wrapper


@with_attack_options
@handle_errors
def attack(
    model: str = model_argument(),
    suite: Path = typer.Option(
        None,
        "--suite",
        help="Run the attacks declared in a TOML suite (e.g. attacks/table1-mountaincar.toml).",
    ),
    episodes: int = typer.Option(
        None, "--episodes", help="Seeded episodes per row (default 20, or the suite's)."
    ),
    seed: int = typer.Option(
        None, "--seed", help="Episode i is reset with seed + i (default 0, or the suite's)."
    ),
    norm: Norm = norm_option(),
    weights: str = weights_option(),
    tau: float = tau_option(),
    strategy: Strategy = typer.Option(
        Strategy.AUTO,
        "--strategy",
        help="Certificates of the consistency check: auto, global (sweep once) or local (never).",
    ),
    json: bool = typer.Option(
        False, "--json", help="Print one sarob-audit/attack JSON document on stdout."
    ),
    quiet: bool = quiet_option(),
    backend: Backend = backend_option(),
    ray_address: str = ray_address_option(),
    **given: list[str],
) -> None:
    """Attack a policy in seeded episodes; action changes are checked against certificates.

    Settings are comma-separated key=value pairs; 'a|b|c' sweeps a value.
    Example: --pgd eps=0.01|0.03|0.05,steps=50 (options may be repeated).
    Budgets use --norm and --weights, exactly like certificates.
    Gradient attacks see through the floor with straight-through (BPDA) gradients.
    Rows: the clean run, suite entries, then options in the order listed below.
    """
    # The attacks need torch; loaded here so that --help stays quick.
    from sarob_audit.attacks import load_suite, run_attacks

    at_least(episodes, "--episodes")
    choice = parse_weights(weights)
    options = CertifyOptions(strategy)
    loaded = load_suite(suite) if suite is not None else None
    specs = _requested(loaded, given)
    policy = load_model(model)
    if loaded:
        loaded.check_model(policy.env_id)
    chosen = {"norm": norm, "weights": choice, "episodes": episodes, "seed": seed}
    run = settle(chosen, loaded, SUITE_DEFAULTS, model_defaults(policy))
    threat = threat_model(policy, run["norm"], run["weights"], tau)
    with open_executor(backend, ray_address) as executor:
        report = run_attacks(
            policy,
            specs,
            episodes=run["episodes"],
            seed=run["seed"],
            threat=threat,
            progress=cli_progress(quiet),
            strict=False,
            options=options,
            executor=executor,
        )
    _show(report, json, threat_origin(chosen, loaded, policy))


def _show(report: AttackReport, as_json: bool, origin: str) -> None:
    """The document or the table on stdout, then notes and warnings; a violation exits non-zero."""
    from sarob_audit.attacks.run import consistency_message

    if as_json:
        out.print(dumps(report.to_document()), markup=False, highlight=False)
    else:
        render(report, origin)
    for note in report.notes:
        err.print(f"[dim]note:[/] {note}", highlight=False)
    for warning in report.warnings:
        err.print(f"[bold yellow]warning:[/] {warning}", highlight=False)
    if not report.consistent:
        raise fail(consistency_message(report), ConsistencyError.exit_code)


def _requested(suite, given: dict[str, list[str]]) -> list:
    """The suite's attacks, then each declared attack's options in catalog order."""
    from sarob_audit.attacks.catalog import parse

    specs = list(suite.specs) if suite else []
    for decl in CATALOG:
        for text in given.get(decl.param) or []:
            specs.extend(parse(decl.kind, text))
    if not specs:
        raise UsageError(
            "no attacks given: add e.g. --pgd eps=0.05 or --suite attacks/table1-mountaincar.toml"
        )
    return specs


#: The table's columns and how each is aligned.
COLUMNS = (
    ("attack", "left"),
    ("setting", "left"),
    ("return", "right"),
    ("min", "right"),
    ("action change", "right"),
    ("mean ||delta||", "right"),
    ("certificate check", "left"),
    ("notes", "left"),
)


def render(report: AttackReport, origin: str = "") -> None:
    """Header lines and one table: the clean run first, then each attack and budget."""
    from sarob_audit.attacks.document import BPDA_NOTE

    m, t = report.model, report.threat
    out.print(
        f"[bold]model[/]     {m['path'] or '(in memory)'}  ({report.env_id})  sha256 {m['sha256'][:12]}"
    )
    out.print(
        f"[bold]threat[/]    {t.norm.label}, weights {t.weights_kind.value} {vector_brief(t.weights)}: eps is the {t.units}"
        + (f"  ({origin})" if origin else "")
    )
    out.print(
        f"[bold]episodes[/]  {report.episodes} per row, episode i reset with seed {report.seed} + i (clean and attacked alike)"
    )
    if report.bpda_attacks:
        out.print(f"[bold]gradients[/] {BPDA_NOTE}")
    table = Table(title="accumulated reward under attack (mean ± std over episodes)")
    for col, justify in COLUMNS:
        table.add_column(col, justify=justify)
    for row in report.rows:
        table.add_row(*_cells(row))
    out.print(table)


def _cells(row: RunResult) -> tuple[str, ...]:
    """One row of the table, in the order of :data:`COLUMNS`."""
    kind = row.spec.kind.value if row.spec else "clean"
    setting = row.label[len(kind) :].strip() if row.spec else "-"
    if row.consistency is None:
        check = "-"
    elif row.consistency.ok:
        check = f"ok ({row.consistency.checked} changes)"
    else:
        check = f"[bold red]VIOLATED x{row.consistency.violations}[/]"
    notes = []
    if row.bpda:
        notes.append("BPDA")
    if row.exact_fraction is not None:
        notes.append(
            "exact" if row.exact_fraction == 1.0 else f"exact at {row.exact_fraction:.1%} of steps"
        )
    if row.stats.capped_episodes:
        notes.append(f"[bold yellow]{row.stats.capped_episodes} capped[/]")
    if row.label.endswith("(baseline)"):
        notes.append("sanity baseline")
    return (
        kind,
        setting,
        f"{number(row.mean)} ± {number(row.std)}",
        number(row.min),
        f"{row.stats.action_change_rate:.1%}",
        f"{row.stats.mean_norm:.4g}",
        check,
        ", ".join(notes),
    )
