"""Choosing a backend: the enum, the local backend's settings, and the ray extra's absence.

These run without Ray installed.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sarob_audit.backends import Backend, BackendError, LocalExecutor, executor_for
from sarob_audit.errors import SarobError, UsageError


def run_fresh(code: str) -> dict:
    """Run ``code`` in a new interpreter; it prints one JSON line last."""
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_every_backend_has_an_executor_name():
    assert [b.value for b in Backend] == ["local", "ray"]
    assert isinstance(executor_for("local"), LocalExecutor)
    assert isinstance(executor_for(Backend.LOCAL, address=None), LocalExecutor)


def test_local_refuses_a_ray_setting():
    with pytest.raises(UsageError, match=r"^the local backend has no setting address \(ray has\)$"):
        executor_for(Backend.LOCAL, address="head:6379")


def test_importing_backends_loads_neither_ray_nor_torch():
    out = run_fresh(
        "import json, sys\n"
        "import sarob_audit.backends, sarob_audit.backends.ray\n"
        "print(json.dumps(sorted(m for m in ('ray', 'torch') if m in sys.modules)))"
    )
    assert out == []


def test_missing_ray_extra_is_one_line_naming_the_install_command():
    # sys.modules["ray"] = None makes ``import ray`` fail as it does without the extra.
    out = run_fresh(
        "import json, sys\n"
        "sys.modules['ray'] = None\n"
        "from sarob_audit.backends import executor_for\n"
        "try:\n"
        "    executor_for('ray')\n"
        "except Exception as err:\n"
        "    print(json.dumps([type(err).__name__, str(err), err.exit_code]))"
    )
    name, message, code = out
    assert name == "BackendError" and code == BackendError.exit_code
    assert message == (
        'the ray backend needs Ray: pip install -e ".[ray]" (or pip install "sarob-audit[ray]")'
    )
    assert "\n" not in message


def test_backend_error_is_a_sarob_error():
    assert issubclass(BackendError, SarobError)


def _script_args(*argv: str):
    import argparse

    from sarob_audit.backends.options import add_backend_options

    parser = argparse.ArgumentParser()
    add_backend_options(parser)
    return parser.parse_args(list(argv))


def test_script_options_default_to_the_local_backend():
    from sarob_audit.backends.options import open_backend

    args = _script_args()
    assert args.backend is Backend.LOCAL and isinstance(open_backend(args), LocalExecutor)
    assert _script_args("--backend", "ray").backend is Backend.RAY


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--ray-address", "head:6379"], "--ray-address needs --backend ray"),
        (["--episodes-per-task", "4"], "--episodes-per-task needs --backend ray"),
        (["--backend", "ray", "--episodes-per-task", "0"], "--episodes-per-task must be at least 1, got 0"),
    ],
)  # fmt: skip
def test_script_options_are_checked_as_the_command_line_checks_them(argv, message):
    from sarob_audit.backends.options import open_backend

    with pytest.raises(UsageError) as caught:
        open_backend(_script_args(*argv))
    assert str(caught.value) == message


def test_script_without_the_ray_extra_gets_the_command_lines_error_line():
    out = run_fresh(
        "import argparse, json, sys\n"
        "sys.modules['ray'] = None\n"
        "from sarob_audit.backends.options import add_backend_options, open_backend\n"
        "parser = argparse.ArgumentParser()\n"
        "add_backend_options(parser)\n"
        "try:\n"
        "    open_backend(parser.parse_args(['--backend', 'ray']))\n"
        "except Exception as err:\n"
        "    print(json.dumps([type(err).__name__, str(err)]))"
    )
    assert out == [
        "BackendError",
        'the ray backend needs Ray: pip install -e ".[ray]" (or pip install "sarob-audit[ray]")',
    ]
