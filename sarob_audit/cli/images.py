"""The image branch of ``certify`` and ``report``: models whose grid is an image grid.

Budgets are in pixel units (``--pixels 1,3,5`` is the paper's 1/255, 3/255, 5/255). Options that
only make sense for vector grids (maps, norms other than l_inf, norm weights, the global sweep,
local cell budgets, ``--eps`` on the vector scale, gates and saved vector documents) are refused
with one line instead of being ignored.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from sarob_audit.cli.common import DEFAULT_PIXELS, out, parse_floats
from sarob_audit.errors import ConfigError, StateError, UsageError

__all__ = ["DEFAULT_PIXELS", "budgets", "certify_images", "frames_for", "report_images"]


def given(ctx: typer.Context, name: str) -> bool:
    # Compared by name: typer may ship its own copy of click and of its ParameterSource enum.
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "COMMANDLINE"


def refuse_vector_options(ctx: typer.Context, names: dict[str, str], policy) -> None:
    """One-line error if an option in ``names`` (parameter -> flag) was given for an image model."""
    for param, flag in names.items():
        if given(ctx, param):
            raise ConfigError(
                f"{flag} is for vector grids; this model observes {policy.observation.describe()} "
                "(image budgets are --pixels, in pixel units)"
            )


def refuse_pixels(ctx: typer.Context, policy) -> None:
    from sarob_audit.core.policy import is_image

    if given(ctx, "pixels") and not is_image(policy):
        raise ConfigError("--pixels is for image models; vector models take --eps")


def budgets(text: str) -> tuple[float, ...]:
    values = parse_floats(text, "--pixels", minimum=0.0)
    if not values:
        raise UsageError("--pixels needs at least one budget")
    return tuple(values)


def frames_for(policy, states: Path | None, episodes: int, seed: int, max_frames: int):
    """``(frames, source)``: a ``.npy`` file of ``(B, C, H, W)`` frames, or seeded episodes."""
    from sarob_audit.audit.images import collect_frames

    if max_frames < 1:
        raise UsageError(f"--max-frames must be at least 1, got {max_frames}")
    if states is not None:
        path = Path(states)
        if path.suffix.lower() != ".npy":
            raise UsageError("frames must be given as a .npy file of (B, C, H, W) values")
        if not path.is_file():
            raise StateError(f"frames file not found: {path}")
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise StateError(f"cannot read frames from {path}: {first}") from None
        if not np.issubdtype(arr.dtype, np.number):
            raise StateError(f"frames in {path} must be numbers, got dtype {arr.dtype}")
        return policy.observation.check_states(arr), str(states)
    frames = collect_frames(policy, episodes, seed, max_frames)
    return frames, f"{len(frames)} frames of {episodes} episodes of {policy.env_id} (seed {seed})"


def certify_images(policy, frames, source: str, pixels: tuple[float, ...], as_json: bool) -> None:
    from sarob_audit.certify.image import certify_frames

    certs = certify_frames(policy, frames, budgets=pixels)
    if as_json:
        doc = {
            "schema": "sarob-audit/image-certify",
            "schema_version": 1,
            "frames_source": source,
            "grid": policy.observation.describe(),
            "summary": certs.summary(),
            "frames": [
                {
                    "action": int(certs.actions[i]),
                    "lower": float(certs.lower[i]),
                    "upper": float(certs.upper[i]) if np.isfinite(certs.upper[i]) else None,
                    "exact": bool(certs.exact[i]),
                    "changeable": [int(v) for v in certs.changeable[i]],
                }
                for i in range(len(certs.lower))
            ],
        }
        out.print(json.dumps(doc, indent=2), markup=False, highlight=False)
        return
    from sarob_audit.core.policy import is_plain

    plain = is_plain(policy)
    label = "layer[/]   none:" if plain else "grid[/]   "
    out.print(f"[bold]{label} {policy.observation.describe()}")
    out.print(f"[bold]frames[/]  {len(frames)} from {source}")
    where, attack = (
        ("the l_inf box of each frame", "PGD and a line search")
        if plain
        else ("the reachable cells", "cell attack")
    )
    out.print(
        f"[bold]method[/]  bounds ({certs.relaxation.value}) over {where}, "
        f"{attack} for the upper bound, {certs.seconds:.2f} s"
    )
    table = Table(title="certified interval per frame (pixel units)")
    for col in ("frame", "action", "lower", "upper", *[f"px changeable @ {b:g}" for b in pixels]):
        table.add_column(col, justify="right")
    for i in range(len(certs.lower)):
        up = certs.upper[i]
        table.add_row(
            str(i),
            str(certs.actions[i]),
            f"{certs.lower[i]:.6g}",
            "exact" if certs.exact[i] else (f"{up:.6g}" if np.isfinite(up) else "none found"),
            *[str(v) for v in certs.changeable[i]],
        )
    out.print(table)
    summary = Table(title="per budget")
    for col in ("eps", "ACR (certified)", "mean radius (truncated)", "changeable pixels (mean)"):
        summary.add_column(col, justify="right")
    for row in certs.summary()["budgets"]:
        summary.add_row(
            f"{row['eps_pixels']:g}/255",
            f"{row['certified']:.1%}",
            f"{row['mean_radius']:.4g}",
            f"{row['changeable_mean']:.1f}",
        )
    out.print(summary)


def report_images(policy, frames, source: str, config, folder: Path, executor=None) -> None:
    from sarob_audit.audit.images import run_image_audit
    from sarob_audit.reports.images import render_html, render_markdown
    from sarob_audit.serialize import dumps

    result = run_image_audit(policy, frames, config, source=source, executor=executor)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "index.html").write_text(render_html(result), encoding="utf-8")
    (folder / "report.md").write_text(render_markdown(result), encoding="utf-8")
    (folder / "results.json").write_text(dumps(result.to_document()), encoding="utf-8")
    out.print(
        f"[bold green]PASS[/] image report written to {folder}/ (index.html, report.md, results.json)",
        highlight=False,
    )
