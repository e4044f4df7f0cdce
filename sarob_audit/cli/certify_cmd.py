"""``sarob-audit certify [MODEL]``: exact certificates of visited or given states."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from sarob_audit.certify.strategy import DEFAULT_CELL_BUDGET, CertifyOptions, Strategy
from sarob_audit.cli.common import (
    DEFAULT_PIXELS,
    err,
    handle_errors,
    load_model,
    out,
    parse_floats,
    parse_weights,
    threat_model,
)
from sarob_audit.core.threat import Norm
from sarob_audit.errors import UsageError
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
    "top": "--top",
}


def _fmt(x: float) -> str:
    return "inf" if np.isinf(x) else f"{x:.6g}"


@handle_errors
def certify(
    ctx: typer.Context,
    model: str = typer.Argument(
        None, help="Checkpoint path or bundled model name (default: the bundled default)."
    ),
    norm: Norm = typer.Option(Norm.INF, "--norm", help="Perturbation norm: inf, 2 or 1."),
    eps: str = typer.Option(
        DEFAULT_EPS, "--eps", help="Comma-separated budgets for the certified fraction."
    ),
    episodes: int = typer.Option(
        10, "--episodes", help="Seeded episodes whose visited states are certified."
    ),
    seed: int = typer.Option(0, "--seed", help="Episode i is reset with seed + i."),
    states: Path = typer.Option(
        None, "--states", help="Certify the states in this .npy or .csv file instead."
    ),
    strategy: Strategy = typer.Option(
        Strategy.AUTO, "--strategy", help="auto, global (sweep) or local (search)."
    ),
    weights: str = typer.Option(
        None, "--weights", help="Norm weights: 'range' (U - L) or comma-separated numbers."
    ),
    tau: float = typer.Option(
        None, "--tau", help="Continuous actions: same action within this l_inf distance."
    ),
    cell_budget: int = typer.Option(
        DEFAULT_CELL_BUDGET, "--cell-budget", help="Local strategy: cells per state."
    ),
    top: int = typer.Option(5, "--top", help="How many smallest-certificate states to list."),
    json: bool = typer.Option(False, "--json", help="Print one JSON document on stdout."),
    pixels: str = typer.Option(
        DEFAULT_PIXELS, "--pixels", help="Image models: budgets in pixel units (1 = 1/255)."
    ),
    max_frames: int = typer.Option(
        32, "--max-frames", help="Image models: frames certified, evenly from the episodes."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
) -> None:
    """Compute exact robustness certificates (largest safe perturbation) with witnesses."""
    from sarob_audit.audit.states import file_source, load_states, visited_states
    from sarob_audit.certify.certificate import action_table
    from sarob_audit.certify.certificate import certify as run_certify
    from sarob_audit.certify.document import CertifyRecord
    from sarob_audit.certify.maps import action_regions

    eps_list = parse_floats(eps, "--eps", minimum=0.0)
    if top < 0:
        raise UsageError(f"--top must be 0 or more, got {top}")
    if cell_budget < 1:
        raise UsageError(f"--cell-budget must be at least 1, got {cell_budget}")
    options = CertifyOptions(strategy, cell_budget)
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
    if policy.grid.is_image:
        refuse_vector_options(ctx, VECTOR_ONLY, policy)
        frames, source = frames_for(policy, states, episodes, seed, max_frames)
        return certify_images(policy, frames, source, budgets(pixels), json)
    progress = cli_progress(quiet)
    if states is not None:
        batch, source = load_states(states), file_source(states)
    table = action_table(policy, options.strategy, progress=progress)
    if states is None:
        batch, source = visited_states(policy, episodes, seed, table=table, strategy=strategy)
    threat = threat_model(policy, norm, choice, tau)
    certs = run_certify(policy, batch, threat, options, table=table, progress=progress)
    regions = action_regions(table) if table is not None and policy.action.is_discrete else None
    record = CertifyRecord.from_certificates(
        policy, certs, eps=eps_list, source=source, top=top, regions=regions
    )
    if json:
        out.print(dumps(record.to_document()), markup=False, highlight=False)
    else:
        _print_summary(policy, certs, record, top)
    if not certs.all_exact:
        err.print(
            f"[yellow]note:[/] {record.not_exact} certificates are lower bounds "
            "(local cell budget reached): raise --cell-budget for exact values"
        )


def _print_summary(policy, certs, rec, top: int) -> None:
    from sarob_audit.certify.document import smallest

    tm, src = rec.threat, rec.states_source
    out.print(f"[bold]model[/]   {rec.model['path']}  ({policy.env_id})")
    out.print(
        f"[bold]grid[/]    {policy.grid.describe()}, granularity {list(policy.grid.granularity)}"
    )
    out.print(
        f"[bold]norm[/]    {tm.norm.label}, weights {tm.weights_kind.value} {np.round(tm.w, 6).tolist()}"
    )
    where = (
        f"{src.episodes} episodes of {src.env_id} (seed {src.seed})"
        if src.is_episodes
        else src.path
    )
    out.print(f"[bold]states[/]  {rec.states} from {where}")
    exact = "exact" if certs.all_exact else f"{rec.not_exact} lower bounds"
    took = f"{certs.seconds:.2f} s"
    if certs.sweep_seconds:
        took += f" (sweep {certs.sweep_seconds:.2f} s)"
    out.print(f"[bold]method[/]  {certs.strategy.value} strategy, {exact}, {took}")
    if rec.regions:
        r = rec.regions
        biggest = ", ".join(f"action {a}: {size} cells" for _, a, size in r.largest[:3])
        out.print(f"[bold]regions[/] {r.count} same-action regions (largest: {biggest})")
    stats = Table(title="certificates")
    for col in ("min", "median", "mean"):
        stats.add_column(col, justify="right")
    for row in rec.certified:
        stats.add_column(f"certified @ {row.eps:g}", justify="right")
    stats.add_row(
        _fmt(rec.min),
        _fmt(rec.median),
        _fmt(rec.mean),
        *[f"{r.fraction:.1%}" for r in rec.certified],
    )
    out.print(stats)
    low = Table(title=f"smallest {min(top, len(certs))} certificates")
    for col in ("state", "action", "radius", "witness", "witness action"):
        low.add_column(col)
    for i in smallest(certs, top):
        low.add_row(
            np.array2string(certs.states[i], precision=5),
            str(certs.actions[i]),
            *_witness_cells(certs, i),
        )
    out.print(low)


def _witness_cells(certs, i: int) -> tuple[str, str, str]:
    """Radius, witness and witness action of state ``i`` as the table shows them."""
    if not certs.exact[i]:  # the local search ran out of budget: the radius is a lower bound
        return f">= {_fmt(certs.radius[i])}", "not found within --cell-budget", "-"
    if not certs.has_witness[i]:
        return _fmt(certs.radius[i]), "none (no cell differs)", "-"
    return (
        _fmt(certs.radius[i]),
        np.array2string(certs.witness[i], precision=5),
        str(certs.witness_action[i]),
    )
