"""The ``sarob-audit`` command line: a thin shell over the library.

Each command lives in its own module beside this one and is listed in :data:`COMMANDS`. A
command's module is imported only when that command runs or shows its help, so that
``sarob-audit --help`` and ``sarob-audit report --from ...`` never pay for torch, gymnasium or
matplotlib when they do not use them.
"""

from __future__ import annotations

import importlib
import sys

import typer
from typer.core import TyperCommand, TyperGroup

from sarob_audit.cli.common import fail

#: Command name -> (module in this package, function, one-line help shown by ``--help``).
#: The line repeats the first line of the function's docstring (a test keeps them equal).
COMMANDS: dict[str, tuple[str, str, str]] = {
    "certify": (
        "certify_cmd",
        "certify",
        "Compute exact robustness certificates (largest safe perturbation) with witnesses.",
    ),
    "attack": (
        "attack_cmd",
        "attack",
        "Attack a policy in seeded episodes; action changes are checked against certificates.",
    ),
    "report": (
        "report_cmd",
        "report",
        "Certify and attack a model, then write index.html, report.md and results.json.",
    ),
    "train": (
        "train_cmd",
        "train",
        "Train a policy with an abstraction layer (nominal, or certificate-guided with --robust-k < 1), or without one (--plain).",
    ),
    "inspect": (
        "inspect_cmd",
        "inspect",
        "Show a checkpoint's environment, grid, actions, architecture, provenance and SHA-256.",
    ),
    "models": (
        "models_cmd",
        "models",
        "List the bundled models: environment, algorithm, recorded return and median certificate.",
    ),
    "import": (
        "import_cmd",
        "import_model",
        "Import a model trained on AbstractionWrapper observations (never unpickles anything).",
    ),
}


def load_command(name: str):
    """The function behind command ``name`` (imports its module)."""
    module, func, _ = COMMANDS[name]
    return getattr(importlib.import_module(f"sarob_audit.cli.{module}"), func)


#: Words a user may write after a flag as if it took a value (``--json true``).
_BOOL_WORDS = frozenset({"true", "false", "yes", "no", "on", "off", "1", "0"})


def _hide_flag_types(params) -> None:
    """Flags take no value: show no ``<bool>`` type beside them in the help."""
    for param in params:
        if getattr(param, "is_flag", False) and param.metavar is None:
            param.metavar = ""


class FlagCommand(TyperCommand):
    """A command whose flags show no value type and refuse a value written after them."""

    def get_params(self, ctx):
        params = super().get_params(ctx)
        _hide_flag_types(params)
        return params

    def parse_args(self, ctx, args: list[str]) -> list[str]:
        flags = {
            opt for p in self.get_params(ctx) if getattr(p, "is_flag", False) for opt in p.opts
        }
        for flag, word in zip(args, args[1:]):
            if flag in flags and word.lower() in _BOOL_WORDS:
                raise UsageError(
                    f"{flag} is a flag and takes no value: write {flag}, not {flag} {word}", ctx
                )
        return super().parse_args(ctx, args)


def build_command(name: str) -> TyperCommand:
    """The click command of ``name``, its options built by typer from the function's signature."""
    single = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    single.command(name, cls=FlagCommand)(load_command(name))
    return typer.main.get_command(single)


#: The click exception classes of the click that typer runs on (newer typers bundle their own).
_CLICK_ERRORS = {c.__name__: c for c in typer.BadParameter.__mro__}
ClickException, UsageError = _CLICK_ERRORS["ClickException"], _CLICK_ERRORS["UsageError"]


class FlagGroup(TyperGroup):
    """A group whose flags (``--help``, ``--version``) show no value type in the help."""

    def get_params(self, ctx):
        params = super().get_params(ctx)
        _hide_flag_types(params)
        return params


class LazyGroup(FlagGroup):
    """A group that imports a command's module only when the command is used.

    Listing the commands (``sarob-audit --help``) shows each one's help line from
    :data:`COMMANDS` instead of importing every module.
    """

    _listing = False

    def list_commands(self, ctx) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx, cmd_name: str):
        if cmd_name not in COMMANDS:
            return None
        if self._listing:
            return TyperCommand(cmd_name, help=COMMANDS[cmd_name][2])
        return build_command(cmd_name)

    def format_help(self, ctx, formatter) -> None:
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        """Run the command line; a usage error (an unknown option or command, a value outside
        its choices) prints one red line and the command's help hint, like every other bad input."""
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except UsageError as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":  # bare `sarob-audit`: the help, exit 2
                typer.echo(exc.ctx.get_help(), err=True)
                sys.exit(exc.exit_code)
            hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx else ""
            # Newer typers validate choices with pydantic, whose text starts "Value error, ".
            message = " ".join(exc.format_message().split()).replace("Value error, ", "")
            fail(message + hint, exc.exit_code)
            sys.exit(exc.exit_code)
        except ClickException as exc:
            fail(" ".join(exc.format_message().split()), exc.exit_code)
            sys.exit(exc.exit_code)
        except typer.Abort:
            fail("aborted", 1)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    name="sarob-audit",
    cls=LazyGroup,
    help="Exact robustness certificates and attack audits for abstraction-layer RL policies.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _print_version(value: bool) -> None:
    if value:
        from sarob_audit import __version__  # the package's own version; imports no torch

        typer.echo(f"sarob-audit {__version__}")
        raise typer.Exit(0)


@app.callback()
def _group(
    version: bool = typer.Option(
        False,
        "--version",
        callback=_print_version,
        is_eager=True,
        expose_value=False,
        help="Print the version and exit.",
    ),
) -> None:
    # Makes ``app`` a group; the commands come from LazyGroup.
    pass


def main() -> None:
    """Console entry point."""
    sys.exit(app())


if __name__ == "__main__":
    main()
