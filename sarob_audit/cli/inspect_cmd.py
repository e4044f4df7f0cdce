"""``sarob-audit inspect MODEL``: show what a checkpoint holds."""

from __future__ import annotations

import typer
from rich.table import Table

from sarob_audit.cli.common import handle_errors, load_model, model_argument, out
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
    for name, value in _rows(card, threat):
        table.add_row(name, value)
    return table


def _rows(card: dict, threat) -> list[tuple[str, str]]:
    grid = card["grid"]
    rows = [
        ("checkpoint", str(card["path"])),
        ("kind", "plain (no abstraction layer)" if card["kind"] == "plain" else "layer"),
        ("sha256", card["sha256"]),
        ("environment", str(card["env_id"])),
    ]
    if grid is None:
        obs = card["observation"]
        rows += [
            ("observations", f"{obs['shape']} (no grid)"),
            ("bounds", f"low {obs['low']}  high {obs['high']} (None: unbounded)"),
        ]
    else:
        rows += [
            ("grid", f"{'x'.join(map(str, grid['shape']))} = {grid['n_cells']:,} cells"),
            ("bounds", f"low {grid['low']}  high {grid['high']}"),
            ("granularity", str(grid["granularity"])),
        ]
    rows += [
        ("layer", card["layer"]),
        ("actions", card["action"]["semantics"]),
        ("architecture", str(card["arch"])),
        ("default threat", threat.describe if threat else "none recorded (l_inf, unit weights)"),
    ]
    rows += [(f"extra: {name}", str(extra)) for name, extra in card["extras"].items()]
    rows += [(f"provenance: {key}", str(value)) for key, value in card["provenance"].items()]
    return rows
