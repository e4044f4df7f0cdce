"""The command line loads a command's module only when needed: help stays free of torch.

Each check runs in a fresh interpreter, so ``sys.modules`` shows exactly what one command
imported.
"""

from __future__ import annotations

import inspect
import json
import subprocess
import sys

import pytest
import typer
from typer.testing import CliRunner

from sarob_audit.cli.app import COMMANDS, FlagCommand, FlagGroup, app, load_command

#: Runs the CLI on argv[1:] and prints its exit code, its output and the heavy libraries loaded.
CHILD = r"""
import json, sys
from typer.testing import CliRunner
from sarob_audit.cli.app import app
result = CliRunner().invoke(app, sys.argv[1:])
heavy = sorted(m for m in ("torch", "gymnasium", "matplotlib", "scipy", "ray") if m in sys.modules)
print(json.dumps({"exit_code": result.exit_code, "heavy": heavy, "output": result.output}))
"""


def run_fresh(*args: str) -> dict:
    """Run ``sarob-audit ARGS`` in a new interpreter; its exit code, output and heavy imports."""
    done = subprocess.run(
        [sys.executable, "-c", CHILD, *args],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        [],
        ["report", "--help"],
        ["certify", "--help"],
        ["inspect", "--help"],
        ["import", "--help"],
        ["train", "--help"],
        ["attack", "--help"],
    ],
    ids=lambda a: " ".join(a) or "no-args",
)
def test_help_imports_no_heavy_library(args):
    got = run_fresh(*args)
    assert got["exit_code"] == (2 if not args else 0), got["output"]
    assert "Usage: sarob-audit" in got["output"]
    assert got["heavy"] == []


def test_a_command_module_loads_only_when_that_command_is_used():
    code = (
        "import json, sys; from typer.testing import CliRunner; from sarob_audit.cli.app import app; "
        "CliRunner().invoke(app, ['report', '--help']); "
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('sarob_audit.cli.'))))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(done.stdout.strip().splitlines()[-1])
    assert loaded == ["sarob_audit.cli.app", "sarob_audit.cli.common", "sarob_audit.cli.report_cmd"]


def _eager_app() -> typer.Typer:
    """Every command registered up front, as a plain typer app would."""
    eager = typer.Typer(
        name="sarob-audit",
        cls=FlagGroup,
        help=app.info.help,
        no_args_is_help=True,
        pretty_exceptions_enable=False,
        add_completion=False,
    )
    eager.callback()(app.registered_callback.callback)  # --version
    for name in COMMANDS:
        eager.command(name, cls=FlagCommand)(load_command(name))
    return eager


@pytest.mark.parametrize("args", [["--help"], ["report", "--help"], ["attack", "--help"]])
def test_lazy_help_is_the_help_of_the_eager_app(args):
    runner = CliRunner()
    lazy, eager = runner.invoke(app, args), runner.invoke(_eager_app(), args)
    assert lazy.exit_code == eager.exit_code == 0
    assert lazy.output == eager.output


@pytest.mark.parametrize("name", list(COMMANDS))
def test_each_listed_help_line_is_the_first_line_of_the_docstring(name):
    assert COMMANDS[name][2] == inspect.getdoc(load_command(name)).splitlines()[0]


def test_an_unknown_command_is_a_usage_error():
    result = CliRunner().invoke(app, ["certfy"])
    assert result.exit_code == 2
    assert "No such command 'certfy'" in result.output


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["certfy"], "error: No such command 'certfy'. (see 'sarob-audit --help')"),
        (
            ["train", "--env", "MountainCar-v0", "--algo", "xyz", "--out", "m.pt"],
            "error: Invalid value for '--algo': 'xyz' is not one of 'dqn', 'ppo', 'ddpg', "
            "'sac'. (see 'sarob-audit train --help')",
        ),
        (
            ["certify", "--bogus"],
            "error: No such option: --bogus (see 'sarob-audit certify --help')",
        ),
        (["attack", "--pgd"], "error: Option '--pgd' requires an argument."),
    ],
    ids=["command", "choice", "option", "missing value"],
)
def test_usage_errors_are_one_line(args, line):
    """Typer's usage errors read like every other bad input: one red line, exit 2."""
    got = run_fresh(*args)
    assert got["exit_code"] == 2
    assert got["output"].strip().splitlines() == [line]
