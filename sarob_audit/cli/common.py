"""What every command shares: consoles, the error wrapper, model loading and the options.

Data goes to stdout (``out``); progress bars, messages and errors go to stderr (``err``).
Every :class:`~sarob_audit.errors.SarobError` becomes one red line and the error's exit code.

Options are parsed here, once, at the edge, and merged with a suite's defaults by one
precedence rule: a value given on the command line wins, then the suite's, then the command's
default (:func:`settle`). ``--weights`` becomes :class:`~sarob_audit.core.threat.Weights`, and
:func:`threat_model` resolves it against the policy's grid into the run's one
:class:`~sarob_audit.core.threat.ThreatModel`.

>>> settle({"seed": None, "episodes": 5}, None, {"seed": 0, "episodes": 20})
{'seed': 0, 'episodes': 5}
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

from sarob_audit.core.threat import Norm, ThreatModel, Weights
from sarob_audit.errors import ConfigError, SarobError, UsageError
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
            raise fail(f"{exc.strerror or exc}{where}", 1) from None

    return wrapper


def check_output_file(path: Path, option: str = "--out") -> None:
    """Refuse an output file that cannot be written, before any work is spent on it."""
    if path.is_dir():
        raise UsageError(f"{option} {path} is a directory: give a file name such as model.pt")
    parent = path.parent
    if not parent.is_dir():
        what = "is not a folder" if parent.exists() else "does not exist"
        raise UsageError(f"{option} {path}: {parent} {what}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: folder {parent} is not writable")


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


#: The options a suite file may set (``[suite]`` keys), with every command's default.
SUITE_DEFAULTS: dict[str, Any] = {"norm": Norm.INF, "weights": None, "episodes": 20, "seed": 0}


def settle(given: Mapping[str, Any], suite, defaults: Mapping[str, Any]) -> dict[str, Any]:
    """Each option of ``defaults``: from ``given`` (the command line) unless it is None, else
    from ``suite`` (an attack :class:`~sarob_audit.attacks.suite.Suite` or None), else the
    default."""
    settled = {}
    for key, default in defaults.items():
        values = (given.get(key), getattr(suite, key, None) if suite is not None else None)
        settled[key] = next((v for v in values if v is not None), default)
    return settled


def parse_weights(text: str | None) -> Weights | None:
    """``--weights`` text (``range`` or comma-separated numbers) as :class:`Weights`."""
    return None if text is None else Weights.parse(text)


def threat_model(policy, norm, weights: Weights | None, tau: float | None) -> ThreatModel:
    """The run's threat model: ``norm`` and ``weights`` resolved against ``policy``'s grid;
    ``tau`` (continuous actions) defaults to the policy's own tolerance."""
    if tau is not None and not (tau >= 0 and tau != float("inf")):
        raise ConfigError(f"tau must be a finite number >= 0, got {tau}")
    return ThreatModel.for_policy(policy, Norm.parse(norm), weights, tau)
