"""``sarob-audit inspect MODEL``: show what a checkpoint holds."""

from __future__ import annotations

import typer
from rich.table import Table

from sarob_audit.cli.common import handle_errors, load_model, model_argument, out
from sarob_audit.numbers import vector_brief
from sarob_audit.serialize import dumps


@handle_errors
def inspect(
    model: str = model_argument(),
    json: bool = typer.Option(False, "--json", help="Print the model card as JSON on stdout."),
) -> None:
    """Show a checkpoint's environment, grid, actions, architecture, provenance and SHA-256."""
    from sarob_audit.core.card import model_card

    policy = load_model(model)
    card = model_card(policy)
    if json:
        out.print(dumps(card), markup=False, highlight=False)
        return
    out.print(card_table(card, policy.default_threat))


def card_table(card: dict, threat) -> Table:
    """The model card as a two-column table (``threat``: the checkpoint's default, or None)."""
    table = Table(title="model card", show_header=False)
    table.add_column("field", style="bold")
    table.add_column("value")
    grid = card["grid"]
    table.add_row("checkpoint", str(card["path"]))
    table.add_row("kind", "plain (no abstraction layer)" if card["kind"] == "plain" else "layer")
    table.add_row("sha256", card["sha256"])
    table.add_row("environment", str(card["env_id"]))
    if grid is None:
        obs = card["observation"]
        table.add_row("observations", f"{obs['shape']} (no grid)")
        table.add_row("bounds", f"low {obs['low']}  high {obs['high']} (None: unbounded)")
    elif "obs_shape" in grid:  # an image grid
        cells = "/".join(map(str, grid["cells_per_pixel"]))
        table.add_row(
            "grid", f"{'x'.join(map(str, grid['obs_shape']))} frames, {cells} cells per pixel"
        )
        table.add_row("bounds", f"low {grid['low']}  high {grid['high']} (per channel)")
        table.add_row("granularity", str(grid["granularity"]))
    else:
        table.add_row("grid", f"{'x'.join(map(str, grid['shape']))} = {grid['n_cells']:,} cells")
        table.add_row("bounds", f"low {grid['low']}  high {grid['high']}")
        table.add_row("granularity", str(grid["granularity"]))
    table.add_row("layer", card["layer"])
    table.add_row("actions", card["action"]["semantics"])
    table.add_row("architecture", str(card["arch"]))
    default = threat.describe if threat else "none recorded (l_inf, unit weights)"
    table.add_row("default threat", default)
    for name, extra in card["extras"].items():
        table.add_row(f"extra: {name}", str(extra))
    for key, value in card["provenance"].items():
        table.add_row(f"provenance: {key}", str(_brief(value)))
    return table


def _brief(value):
    """``value`` with long lists of numbers (per-state radii, per-game returns) in one phrase;
    ``--json`` keeps them whole."""
    if isinstance(value, dict):
        return {k: _brief(v) for k, v in value.items()}
    numbers = isinstance(value, list) and all(isinstance(v, (int, float)) for v in value)
    if numbers and len(value) > 12:
        return vector_brief(value)
    return value
