"""What every command shares: consoles, the error wrapper, model loading and the options.

Data goes to stdout (``out``); progress bars, messages and errors go to stderr (``err``).
Every :class:`~sarob_audit.errors.SarobError` becomes one red line and the error's exit code.

Options are parsed here, once, at the edge, and merged by one precedence rule: a value given
on the command line wins, then the suite's, then the checkpoint's own (its default threat
model: norm and weights), then the command's built-in default (:func:`settle`). ``--weights`` becomes :class:`~sarob_audit.core.threat.Weights`, and
:func:`threat_model` resolves it against the policy's grid into the run's one
:class:`~sarob_audit.core.threat.ThreatModel`.

>>> settle({"seed": None, "episodes": 5}, None, {"seed": 0, "episodes": 20})
{'seed': 0, 'episodes': 5}
>>> settle({"norm": None}, None, {"norm": "inf"}, {"norm": "2"})
{'norm': '2'}
"""

from __future__ import annotations

import functools
import math
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console
from rich.markup import escape

from sarob_audit.backends import Backend, Executor
from sarob_audit.certify.strategy import (
    DEFAULT_BOX_BUDGET,
    DEFAULT_CELL_BUDGET,
    DEFAULT_SECONDS_BUDGET,
    CertifyOptions,
    Strategy,
)
from sarob_audit.core.threat import Norm, ThreatModel, Weights
from sarob_audit.errors import ConfigError, FileAccessError, SarobError, UsageError
from sarob_audit.models import resolve_model

if TYPE_CHECKING:
    from sarob_audit.core.policy import AbstractPolicy

#: Image models: default budgets in pixel units (the paper's 1/255, 3/255 and 5/255).
DEFAULT_PIXELS = "1,3,5"

# Piped output (CI logs, files) gets a fixed wide layout instead of rich's 80-column default.
_WIDTH = None if sys.stdout.isatty() else 160
out = Console(soft_wrap=True, width=_WIDTH)
err = Console(stderr=True, soft_wrap=True, width=None if sys.stderr.isatty() else 160)


def fail(message: str, code: int) -> typer.Exit:
    """Print ``message`` as one red line on stderr and return the exit to raise."""
    err.print(f"[bold red]error:[/] {escape(message)}", markup=True, highlight=False)
    return typer.Exit(code)


def handle_errors(func):
    """Turn :class:`SarobError` into a one-line message and its exit code (never a traceback)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except SarobError as exc:
            raise fail(
                str(exc).splitlines()[0] if str(exc) else type(exc).__name__, exc.exit_code
            ) from None
        except KeyboardInterrupt:
            raise fail("interrupted", 130) from None
        except OSError as exc:  # a file that could not be read or written
            where = f": {exc.filename}" if exc.filename else ""
            raise fail(f"{exc.strerror or exc}{where}", FileAccessError.exit_code) from None

    return wrapper


def check_output_folder(folder: Path, target: Path, option: str = "--out") -> None:
    """Refuse an output ``target`` whose ``folder`` cannot be made or written, before any
    work is spent on it.

    Missing folders are fine (they are created when the output is written, as ``mkdir -p``
    would); the nearest existing one must be a writable folder.
    """
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"{option} {target}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise FileAccessError(f"{option} {target}: folder {existing} is not writable")


def check_output_file(path: Path, option: str = "--out", *, force: bool = False) -> None:
    """Refuse an output file that cannot be written, or one that exists without ``--force``."""
    if path.is_dir():
        raise UsageError(f"{option} {path} is a directory: give a file name such as model.pt")
    if path.exists() and not force:
        raise UsageError(f"{option} {path} already exists: pass --force to overwrite it")
    check_output_folder(path.parent, path, option)


def at_least(value: int | None, option: str, minimum: int = 1) -> None:
    """A command-line count below ``minimum`` is a usage error (exit 2)."""
    if value is not None and value < minimum:
        raise UsageError(f"{option} must be at least {minimum}, got {value}")


def model_argument():
    """The ``MODEL`` argument, the same on every command that reads a checkpoint."""
    return typer.Argument(
        None, help="Checkpoint path or bundled model name (default: the bundled default)."
    )


def seed_option():
    """``--seed``: episode ``i`` of a run is reset with ``seed + i``."""
    return typer.Option(0, "--seed", help="Episode i is reset with seed + i.")


def strategy_option(prefix: str = ""):
    """``--strategy auto|global|local|bab`` (plain is what auto becomes without a layer)."""
    return typer.Option(
        Strategy.AUTO,
        "--strategy",
        help=f"{prefix}auto (global where the grid can be swept, bab above), global "
        "(sweep every cell), local (outward search over cells) or bab (branch and bound over "
        "boxes of cells with sound bounds).",
    )


def cell_budget_option():
    """``--cell-budget``: cells evaluated per state by the local and bab searches."""
    return typer.Option(
        DEFAULT_CELL_BUDGET,
        "--cell-budget",
        help="local and bab: most cells evaluated per state before a state settles for a "
        "lower bound (local) or a certified interval (bab).",
    )


def box_budget_option():
    """``--box-budget``: boxes of cells bounded per state by the bab search."""
    return typer.Option(
        DEFAULT_BOX_BUDGET,
        "--box-budget",
        help="bab: most boxes of cells bounded per state before it settles for a certified "
        "interval.",
    )


def seconds_budget_option():
    """``--seconds-budget``: wall-clock seconds per state of the bab search."""
    return typer.Option(
        DEFAULT_SECONDS_BUDGET,
        "--seconds-budget",
        help="bab: most seconds per state before it settles for a certified interval "
        "(the one budget that depends on the machine; inf for none).",
    )


def certify_options(
    strategy: Strategy, cell_budget: int, box_budget: int, seconds_budget: float
) -> CertifyOptions:
    """The ``--strategy`` and budget options as :class:`CertifyOptions`; a budget that is not
    positive is a usage error."""
    for value, option in ((cell_budget, "--cell-budget"), (box_budget, "--box-budget")):
        at_least(value, option)
    if not seconds_budget > 0:
        raise UsageError(
            f"--seconds-budget must be a positive number of seconds, got {seconds_budget}"
        )
    return CertifyOptions(strategy, cell_budget, box_budget, seconds_budget)


def backend_option():
    """``--backend local|ray``, the same on every command that computes."""
    return typer.Option(
        Backend.LOCAL,
        "--backend",
        help="Where the work runs: local (this process) or ray (Ray tasks; the ray extra).",
    )


def ray_address_option():
    """``--ray-address HOST:PORT`` (with ``--backend ray``)."""
    return typer.Option(
        None,
        "--ray-address",
        help="Ray cluster HOST:PORT for --backend ray (default: RAY_ADDRESS, else a new local instance).",
    )


def open_executor(backend: Backend, ray_address: str | None) -> Executor:
    """The executor of ``--backend`` (use it in a ``with`` block: it disconnects at the end)."""
    from sarob_audit.backends import executor_for

    if ray_address is not None and backend is not Backend.RAY:
        raise UsageError("--ray-address needs --backend ray")
    return executor_for(backend, address=ray_address)


def load_model(model: str | None) -> AbstractPolicy:
    """Load ``MODEL`` (a path or a bundled name; ``None`` is the bundled default)."""
    from sarob_audit.core.checkpoint import load  # torch: only commands that load a model

    return load(resolve_model(model))


def parse_floats(text: str, name: str, *, minimum: float | None = None) -> list[float]:
    """``"0.01,0.03"`` -> ``[0.01, 0.03]``, or a :class:`UsageError` naming the option.

    With ``minimum``, every value must also be finite and at least ``minimum``.

    >>> parse_floats("0.01, 0.05", "--eps", minimum=0.0)
    [0.01, 0.05]
    """
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{name} expects comma-separated numbers, got {text!r}") from None
    if not values:
        raise UsageError(f"{name} expects at least one number")
    if minimum is not None:
        bad = [v for v in values if not math.isfinite(v) or v < minimum]
        if bad:
            raise UsageError(
                f"{name} values must be finite and at least {minimum:g}, got {bad[0]:g}"
            )
    return values


#: Seeded episodes of ``certify``, ``attack`` and ``report`` unless told otherwise.
DEFAULT_EPISODES = 20

#: The options a suite file may set (``[suite]`` keys), with every command's default.
SUITE_DEFAULTS: dict[str, Any] = {
    "norm": Norm.INF,
    "weights": None,
    "episodes": DEFAULT_EPISODES,
    "seed": 0,
}


def settle(
    given: Mapping[str, Any],
    suite,
    defaults: Mapping[str, Any],
    model: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Each option of ``defaults``: from ``given`` (the command line) unless it is None, else
    from ``suite`` (an attack :class:`~sarob_audit.attacks.suite.Suite` or None), else from
    ``model`` (the checkpoint's defaults, :func:`model_defaults`), else the default."""
    settled = {}
    model = model or {}
    for key, default in defaults.items():
        values = (
            given.get(key),
            getattr(suite, key, None) if suite is not None else None,
            model.get(key),
        )
        settled[key] = next((v for v in values if v is not None), default)
    return settled


def model_defaults(policy) -> dict[str, Any]:
    """The options a checkpoint sets for itself: its default threat model's norm and weights."""
    threat = getattr(policy, "default_threat", None)
    return {} if threat is None else {"norm": threat.norm, "weights": threat.weights}


def threat_origin(given: Mapping[str, Any], suite, policy) -> str:
    """Where the run's norm and weights came from, as a summary shows it."""
    keys = ("norm", "weights")
    if all(given.get(k) is not None for k in keys):
        return "command line"
    if suite is not None and any(getattr(suite, k, None) is not None for k in keys):
        return "the suite"
    if getattr(policy, "default_threat", None) is not None:
        return "the model's default"
    return "built-in default" if all(given.get(k) is None for k in keys) else "command line"


def parse_weights(text: str | None) -> Weights | None:
    """``--weights`` text (``range`` or comma-separated numbers) as :class:`Weights`; a bad
    value is a usage error."""
    if text is None:
        return None
    try:
        return Weights.parse(text)
    except ConfigError as exc:
        raise UsageError(f"--weights {text}: {exc}") from None


def threat_model(policy, norm, weights: Weights | None, tau: float | None) -> ThreatModel:
    """The run's threat model: ``norm`` and ``weights`` resolved against ``policy``'s grid;
    ``tau`` (continuous actions) defaults to the policy's own tolerance."""
    if tau is not None and not (tau >= 0 and tau != float("inf")):
        raise ConfigError(f"tau must be a finite number >= 0, got {tau}")
    return ThreatModel.for_policy(policy, Norm.parse(norm), weights, tau)


# ----------------------------------------------- options declared alike on several commands
def quiet_option():
    """``--quiet`` / ``-q``: no progress bars."""
    return typer.Option(False, "--quiet", "-q", help="No progress bars.")


def norm_option(
    default: Norm | None = None,
    of: str = "",
    fallback: str = "the suite's, else the model's, else inf",
):
    """``--norm inf|2|1`` (``of``: what it measures; ``fallback``: where an omitted value comes
    from)."""
    return typer.Option(
        default, "--norm", help=f"Perturbation norm{of}: inf, 2 or 1 (default: {fallback})."
    )


def weights_option(default: str = "the suite's, else the model's, else 1"):
    """``--weights range|std|w1,w2,...``; ``default`` says where an omitted value comes from."""
    return typer.Option(
        None,
        "--weights",
        help="Norm weights: 'range' (U - L), 'std' (the state std the checkpoint records) or "
        f"comma-separated numbers (default: {default}).",
    )


def tau_option():
    """``--tau``: continuous actions within this l_inf distance count as the same action."""
    return typer.Option(
        None, "--tau", help="Continuous actions: same action within this l_inf distance."
    )


def top_option():
    """``--top``: how many smallest-certificate states a summary lists."""
    return typer.Option(5, "--top", help="How many smallest-certificate states to list.")


def pixels_option():
    """``--pixels``: image models' budgets in pixel units."""
    return typer.Option(
        DEFAULT_PIXELS, "--pixels", help="Image models: budgets in pixel units (1 = 1/255)."
    )


def max_frames_option(what: str):
    """``--max-frames``: image models' frames taken evenly from the episodes (``what``: their use)."""
    return typer.Option(
        32, "--max-frames", help=f"Image models: frames {what}, evenly from the episodes."
    )
