"""The ``sarob-audit`` command line: a thin shell over the library.

Each command lives in its own module beside this one and is registered below.
"""

from __future__ import annotations

import sys

import typer

from sarob_audit.cli import attack_cmd, certify_cmd, import_cmd, inspect_cmd, report_cmd, train_cmd

app = typer.Typer(
    name="sarob-audit",
    help="Exact robustness certificates and attack audits for abstraction-layer RL policies.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

app.command("certify")(certify_cmd.certify)
app.command("attack")(attack_cmd.attack)
app.command("report")(report_cmd.report)
app.command("train")(train_cmd.train)
app.command("inspect")(inspect_cmd.inspect)
app.command("import")(import_cmd.import_model)


def main() -> None:
    """Console entry point."""
    sys.exit(app())


if __name__ == "__main__":
    main()
