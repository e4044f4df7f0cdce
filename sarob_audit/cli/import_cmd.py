"""``sarob-audit import FORMAT MODEL --env ID --out FILE``: bring in a model trained elsewhere."""

from __future__ import annotations

import shlex
from enum import Enum
from pathlib import Path

import typer
from rich.markup import escape

from sarob_audit.cli.common import check_output_file, err, handle_errors, out, parse_floats
from sarob_audit.errors import UsageError


class ImportFormat(str, Enum):
    """Libraries whose model files can be imported."""

    SB3 = "sb3"
    CLEANRL = "cleanrl"


def _floats(text: str | None, name: str) -> list[float] | None:
    return None if text is None else parse_floats(text, name)


def _counts(text: str | None, name: str = "--cells") -> list[int] | None:
    values = _floats(text, name)
    if values is not None and not all(v.is_integer() and v >= 1 for v in values):
        raise UsageError(f"{name} expects whole numbers >= 1, got {text!r}")
    return None if values is None else [int(v) for v in values]


def _command_line(fmt, model, env, granularity, cells, low, high, out_path, extra) -> str:
    words = ["sarob-audit", "import", fmt.value, str(model), "--env", env]
    options = {"--granularity": granularity, "--cells": cells, "--low": low, "--high": high}
    for flag, value in {**options, **extra}.items():
        if value is not None:
            words += [flag, value]
    return shlex.join([*words, "--out", str(out_path)])


@handle_errors
def import_model(
    fmt: ImportFormat = typer.Argument(
        ...,
        metavar="FORMAT",
        help="Source: sb3 (a stable-baselines3 .zip) or cleanrl (a torch state_dict of an MLP).",
    ),
    model: Path = typer.Argument(
        ...,
        metavar="MODEL",
        help="The model file: for sb3 the .zip that model.save() writes, for cleanrl the file "
        "torch.save(model.state_dict()) writes.",
    ),
    env: str = typer.Option(..., "--env", help="Gymnasium id the model was trained on."),
    granularity: str = typer.Option(
        None,
        "--granularity",
        help="Grid cell width: one number or one per dimension (default: the env's).",
    ),
    cells: str = typer.Option(
        None,
        "--cells",
        help="Cells per dimension instead of --granularity: one count or one per dimension "
        "(granularity (high - low) / cells).",
    ),
    low: str = typer.Option(
        None, "--low", help="Grid lower bounds, comma-separated (default: the env's)."
    ),
    high: str = typer.Option(
        None, "--high", help="Grid upper bounds, comma-separated (default: the env's)."
    ),
    prefix: str = typer.Option(
        None,
        "--prefix",
        help="cleanrl: key prefix of the policy network (network, actor, or '' for a bare "
        "Sequential; default: the only one besides a critic).",
    ),
    hidden: str = typer.Option(
        None, "--hidden", help="cleanrl: hidden widths, checked against the tensors (64,64)."
    ),
    activation: str = typer.Option(
        None,
        "--activation",
        help="cleanrl: relu, tanh, elu, gelu or silu (default: that of CleanRL's layout).",
    ),
    std_episodes: int = typer.Option(
        10,
        "--std-episodes",
        help="Seeded greedy episodes whose states' per-dimension std is recorded for "
        "--weights std (0: record none).",
    ),
    out_path: Path = typer.Option(
        ..., "--out", "-o", help="Where to write the sarob-audit checkpoint (.pt)."
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --out file."),
) -> None:
    """Import a model trained on AbstractionWrapper observations (never unpickles anything).

    A model trained on raw observations becomes a plain policy (no abstraction layer): give no
    grid options for it.
    """
    from sarob_audit.core.checkpoint import save
    from sarob_audit.envs.atari import is_image_env
    from sarob_audit.integrations.common import record_state_std

    check_output_file(out_path, force=force)
    if std_episodes < 0:
        raise UsageError(f"--std-episodes must be >= 0, got {std_episodes}")
    if granularity is not None and cells is not None:
        raise UsageError("give --granularity or --cells, not both")
    gran = _floats(granularity, "--granularity")
    if is_image_env(env):
        return _import_image(fmt, model, env, gran, cells, low, high, out_path)
    grid = _vector_grid(env, gran, cells, low, high)
    extra = {"--prefix": prefix, "--hidden": hidden, "--activation": activation}
    given = [flag for flag, value in extra.items() if value is not None]
    if fmt is ImportFormat.SB3 and given:
        raise UsageError(f"{given[0]} is for import cleanrl (an sb3 zip records its network)")
    command = _command_line(fmt, model, env, granularity, cells, low, high, out_path, extra)
    policy = _import_vector(fmt, model, env, grid, command, prefix, hidden, activation)
    std = record_state_std(policy, env, episodes=std_episodes)
    if std is not None:
        policy.info = {**policy.info, "state_std": std}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    save(policy, out_path)
    _print_summary(policy, model, out_path)


def _vector_grid(env: str, gran: list[float] | None, cells, low, high):
    """The grid the grid options give, or None when none is given: the import then picks the
    env's default grid for a model of abstract observations, and none for one of raw
    observations (a plain policy)."""
    from sarob_audit.integrations.wrapper import resolve_grid

    if all(v is None for v in (gran, cells, low, high)):
        return None
    width = gran[0] if gran is not None and len(gran) == 1 else gran
    return resolve_grid(
        env, width, _floats(low, "--low"), _floats(high, "--high"), cells=_counts(cells)
    )


def _import_vector(fmt, model: Path, env: str, grid, command: str, prefix, hidden, activation):
    """The policy of an sb3 zip or a CleanRL state dict of vector observations."""
    from sarob_audit.integrations.sb3 import import_sb3
    from sarob_audit.integrations.state_dict import import_state_dict

    if fmt is ImportFormat.SB3:
        return import_sb3(model, env, grid, command=command)
    return import_state_dict(
        model,
        env,
        grid,
        prefix=prefix,
        hidden=_counts(hidden, "--hidden"),
        activation=activation,
        command=command,
    )


def _import_image(fmt, model, env, gran, cells, low, high, out_path) -> None:
    """An sb3 CnnPolicy model trained on ImageAbstractionWrapper observations of ``env``."""
    from sarob_audit.core.checkpoint import save
    from sarob_audit.core.image import ImageGrid
    from sarob_audit.envs.atari import image_obs_shape
    from sarob_audit.integrations.sb3_images import import_sb3_cnn

    if fmt is not ImportFormat.SB3:
        raise UsageError("image models import from sb3 CnnPolicy zips only (import sb3)")
    for flag, value in (("--cells", cells), ("--low", low), ("--high", high)):
        if value is not None:
            raise UsageError(f"{flag} is for vector grids; frames use 0-256 and --granularity")
    if gran is not None and len(gran) != 1:
        raise UsageError("image models take one --granularity (pixel levels per cell)")
    grid = ImageGrid(image_obs_shape(env), 0, 256, gran[0] if gran else 8.0)
    command = _command_line(fmt, model, env, None, None, None, None, out_path, {})
    policy = import_sb3_cnn(model, env, grid, command=command)
    if policy.kind == "plain" and gran is not None:
        raise UsageError(
            "--granularity is for models trained on the image layer's bounds; this CnnPolicy "
            "reads raw frames (a plain policy, no layer)"
        )
    save(policy, out_path)
    what = f"raw {policy.observation.describe()}" if policy.kind == "plain" else grid.describe()
    err.print(f"imported {policy.info['algorithm']} CnnPolicy on {what}; wrote {out_path}")


def _layer_order(stem: str) -> tuple[int, str]:
    """``fc1 < fc2 < fc_mu``, ``0 < 2 < 10``: number first, then name."""
    digits = "".join(c for c in stem.rsplit(".", 1)[-1] if c.isdigit())
    return (int(digits) if digits else 1 << 30, stem)


def _print_summary(policy, model: Path, out_path: Path) -> None:
    from sarob_audit.core.checkpoint import policy_sha256

    info, arch, grid = policy.info, policy.arch, policy.observation
    if info["imported_from"] == "stable-baselines3":
        source = f"{info['algorithm']} (stable-baselines3 {info['sb3_version']}) from {model}"
        rule = ("sb3 rule", info["action_rule"])
    else:
        source = f"state dict ({info['layout']}) from {model}"
        layers = ",".join(str(2 * j) for j in range(len(arch["sizes"]) - 1))
        sources = sorted({k.rsplit(".", 1)[0] for k in info["key_mapping"]}, key=_layer_order)
        names = ", ".join(f"{s}.*" for s in sources) if not info["network_prefix"] else None
        keys = names or f"{info['network_prefix']}{{{layers}}}.*"
        rule = ("keys", f"{keys} -> net.{{{layers}}}.*")
    rows = (
        ("imported", source),
        ("network", f"mlp {arch['sizes']}, {arch['activation']}: {info['activation_source']}"),
        ("actions", policy.action.describe()),
        rule,
        ("layer", f"none (a plain policy): {grid.describe()}")
        if policy.kind == "plain"
        else ("grid", f"{grid.describe()}, granularity {list(grid.granularity)}"),
        ("wrote", f"{out_path} (tensors sha256 {policy_sha256(policy)})"),
    )
    for label, text in rows:
        out.print(f"[bold]{label:<10}[/]{escape(text)}", highlight=False)
    if info["activation_source"].startswith("assumed"):
        err.print(f"[yellow]note:[/] activation {escape(info['activation_source'])}")
    if info["observation_bounds"].startswith(("not checked", "contain")):
        err.print(f"[yellow]note:[/] observation bounds {escape(info['observation_bounds'])}")
