"""``sarob-audit certify [MODEL]``: exact certificates of visited or given states (certified
intervals for a policy without an abstraction layer)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from sarob_audit.backends import Backend
from sarob_audit.certify.strategy import Strategy
from sarob_audit.cli.common import (
    DEFAULT_EPISODES,
    at_least,
    backend_option,
    box_budget_option,
    cell_budget_option,
    certify_options,
    err,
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
    seconds_budget_option,
    seed_option,
    settle,
    strategy_option,
    tau_option,
    threat_model,
    threat_origin,
    top_option,
    weights_option,
)
from sarob_audit.core.threat import Norm
from sarob_audit.errors import UsageError
from sarob_audit.numbers import number, vector, vector_brief
from sarob_audit.progress import cli_progress
from sarob_audit.serialize import dumps

DEFAULT_EPS = "0.01,0.03,0.05"
#: Options an image model refuses (parameter -> flag).
VECTOR_ONLY = {
    "norm": "--norm",
    "eps": "--eps",
    "strategy": "--strategy",
    "weights": "--weights",
    "tau": "--tau",
    "cell_budget": "--cell-budget",
    "box_budget": "--box-budget",
    "seconds_budget": "--seconds-budget",
    "top": "--top",
}


_fmt = number


@handle_errors
def certify(
    ctx: typer.Context,
    model: str = model_argument(),
    norm: Norm = norm_option(fallback="the model's, else inf"),
    eps: str = typer.Option(
        DEFAULT_EPS, "--eps", help="Comma-separated budgets for the certified fraction (ACR)."
    ),
    episodes: int = typer.Option(
        DEFAULT_EPISODES, "--episodes", help="Seeded episodes whose visited states are certified."
    ),
    seed: int = seed_option(),
    states: Path = typer.Option(
        None, "--states", help="Certify the states in this .npy or .csv file instead."
    ),
    strategy: Strategy = strategy_option(),
    weights: str = weights_option("the model's, else 1"),
    tau: float = tau_option(),
    cell_budget: int = cell_budget_option(),
    box_budget: int = box_budget_option(),
    seconds_budget: float = seconds_budget_option(),
    top: int = top_option(),
    json: bool = typer.Option(False, "--json", help="Print one JSON document on stdout."),
    pixels: str = pixels_option(),
    max_frames: int = max_frames_option("certified"),
    quiet: bool = quiet_option(),
    backend: Backend = backend_option(),
    ray_address: str = ray_address_option(),
) -> None:
    """Compute exact robustness certificates (largest safe perturbation) with witnesses."""
    from sarob_audit.audit.states import file_source, load_states, visited_states
    from sarob_audit.certify.certificate import action_table
    from sarob_audit.certify.certificate import certify as run_certify
    from sarob_audit.certify.document import CertifyRecord
    from sarob_audit.certify.maps import action_regions

    eps_list = parse_floats(eps, "--eps", minimum=0.0)
    at_least(episodes, "--episodes")
    if top < 0:
        raise UsageError(f"--top must be 0 or more, got {top}")
    options = certify_options(strategy, cell_budget, box_budget, seconds_budget)
    choice = parse_weights(weights)
    policy = load_model(model)
    from sarob_audit.cli.images import (
        budgets,
        certify_images,
        frames_for,
        refuse_pixels,
        refuse_vector_options,
    )

    refuse_pixels(ctx, policy)
    from sarob_audit.core.policy import is_image

    if is_image(policy):
        refuse_vector_options(ctx, VECTOR_ONLY, policy)
        frames, source = frames_for(policy, states, episodes, seed, max_frames)
        return certify_images(policy, frames, source, budgets(pixels), json)
    progress = cli_progress(quiet)
    if states is not None:
        batch, source = load_states(states), file_source(states)
    run = settle(
        {"norm": norm, "weights": choice},
        None,
        {"norm": Norm.INF, "weights": None},
        model_defaults(policy),
    )
    threat = threat_model(policy, run["norm"], run["weights"], tau)
    with open_executor(backend, ray_address) as executor:
        table = action_table(policy, options.strategy, progress=progress, executor=executor)
        if states is None:
            batch, source = visited_states(
                policy, episodes, seed, table=table, strategy=strategy, executor=executor
            )
        certs = run_certify(
            policy, batch, threat, options, table=table, executor=executor, progress=progress
        )
    regions = action_regions(table) if table is not None and policy.action.is_discrete else None
    record = CertifyRecord.from_certificates(
        policy, certs, eps=eps_list, source=source, top=top, regions=regions
    )
    if json:
        out.print(dumps(record.to_document()), markup=False, highlight=False)
    else:
        origin = threat_origin({"norm": norm, "weights": choice}, None, policy)
        _print_summary(policy, certs, record, top, origin)
    _print_notes(certs, record)


def _print_notes(certs, record) -> None:
    """What the numbers are when they are not all exact certificates, on stderr."""
    from sarob_audit.certify.document import not_exact_note

    if record.kind == "plain":
        err.print(
            f"[yellow]note:[/] a policy without an abstraction layer gets certified intervals "
            f"(lower bound <= eps_bar <= upper bound), never exact certificates; "
            f"{record.tight} of {record.states} intervals meet within the tolerance"
        )
    elif not certs.all_exact and certs.strategy is Strategy.BAB:
        err.print(f"[yellow]note:[/] {not_exact_note(certs.strategy, record.not_exact)}")
    elif not certs.all_exact:
        err.print(
            f"[yellow]note:[/] {record.not_exact} certificates are lower bounds "
            "(local cell budget reached): raise --cell-budget for exact values"
        )


def _print_summary(policy, certs, rec, top: int, origin: str) -> None:
    from sarob_audit.certify.document import smallest

    tm, src = rec.threat, rec.states_source
    from sarob_audit.certify.document import ACR_DEFINITION, PLAIN_INTERVAL

    plain = rec.kind == "plain"
    out.print(f"[bold]model[/]   {rec.model['path']}  ({policy.env_id})")
    if plain:
        out.print(f"[bold]layer[/]   none: {policy.observation.describe()}")
    else:
        out.print(
            f"[bold]grid[/]    {policy.grid.describe()}, granularity {list(policy.grid.granularity)}"
        )
    weights = f"weights {tm.weights_kind.value} {vector_brief(tm.w)}"
    out.print(f"[bold]norm[/]    {tm.norm.label}, {weights}  ({origin})")
    where = (
        f"{src.episodes} episodes of {src.env_id} (seed {src.seed})"
        if src.is_episodes
        else src.path
    )
    out.print(f"[bold]states[/]  {rec.states} from {where}")
    exact = "exact" if certs.all_exact else f"{rec.not_exact} lower bounds"
    if certs.strategy is Strategy.BAB and not certs.all_exact:
        exact = (
            f"{rec.states - rec.not_exact} of {rec.states} exact, {rec.not_exact} certified "
            "intervals (radius <= eps_bar <= upper)"
        )
    if plain:
        exact = f"certified intervals, {rec.tight} of {rec.states} tight"
    took = f"{certs.seconds:.2f} s"
    if certs.sweep_seconds:
        took += f" (sweep {certs.sweep_seconds:.2f} s)"
    out.print(f"[bold]method[/]  {certs.strategy.value} strategy, {exact}, {took}")
    if rec.regions:
        r = rec.regions
        biggest = ", ".join(f"action {a}: {size} cells" for _, a, size in r.largest[:3])
        out.print(f"[bold]regions[/] {r.count} same-action regions (largest: {biggest})")
    if plain:
        out.print(f"[bold]interval[/] {PLAIN_INTERVAL}")
    stats = Table(title="certificates (lower bounds)" if plain else "certificates")
    for col in ("min", "median", "mean"):
        stats.add_column(col, justify="right")
    for row in rec.acr:
        stats.add_column(f"ACR @ {row.eps:g}", justify="right")
    stats.add_row(
        _fmt(rec.min),
        _fmt(rec.median),
        _fmt(rec.mean),
        *[f"{r.rate:.1%}" for r in rec.acr],
    )
    out.print(stats)
    out.print(f"[dim]{ACR_DEFINITION}[/]")
    low = Table(title=f"smallest {min(top, len(certs))} certificates")
    cols = ("state", "action", "radius", "upper", "witness", "witness action")
    if plain:
        cols = ("state", "action", "lower bound", "upper bound", "witness", "witness action")
    for col in cols:
        low.add_column(col)
    for i in smallest(certs, top):
        low.add_row(
            vector(certs.states[i]),
            str(certs.actions[i]),
            *_witness_cells(certs, i),
        )
    out.print(low)


def _witness_cells(certs, i: int) -> tuple[str, str, str, str]:
    """Radius, upper bound, witness and witness action of state ``i`` as the table shows them."""
    upper = _fmt(certs.upper[i])
    if certs.strategy is Strategy.PLAIN:
        if not certs.has_witness[i]:
            return _fmt(certs.radius[i]), upper, "none found by the attack", "-"
    elif not certs.exact[i] and certs.has_witness[i]:  # bab: a certified interval
        return (
            f">= {_fmt(certs.radius[i])}",
            upper,
            vector(certs.witness[i]),
            str(certs.witness_action[i]),
        )
    elif not certs.exact[i]:  # the search ran out of budget: the radius is a lower bound
        where = "the budget" if certs.strategy is Strategy.BAB else "--cell-budget"
        return f">= {_fmt(certs.radius[i])}", upper, f"not found within {where}", "-"
    elif not certs.has_witness[i]:
        return _fmt(certs.radius[i]), upper, "none (no cell differs)", "-"
    return (
        _fmt(certs.radius[i]),
        upper,
        vector(certs.witness[i]),
        str(certs.witness_action[i]),
    )
