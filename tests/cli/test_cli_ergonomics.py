"""Command-line ergonomics: --version, flags, exit codes, output files."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sarob_audit import __version__
from sarob_audit.cli.app import app
from sarob_audit.cli.common import handle_errors
from sarob_audit.errors import FileAccessError

runner = CliRunner()
EXAMPLE = Path(__file__).parents[2] / "reports" / "example" / "results.json"


def run(*args, **kwargs):
    result = runner.invoke(app, [str(a) for a in args], **kwargs)
    assert "Traceback" not in result.output
    return result


def test_version_prints_the_package_version_without_torch():
    child = (
        "import json, sys\n"
        "from typer.testing import CliRunner\n"
        "from sarob_audit.cli.app import app\n"
        "r = CliRunner().invoke(app, ['--version'])\n"
        "print(json.dumps([r.exit_code, r.output, 'torch' in sys.modules]))\n"
    )
    done = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=60)
    code, output, torch_loaded = json.loads(done.stdout.strip().splitlines()[-1])
    assert code == 0
    assert output.strip() == f"sarob-audit {__version__}" == "sarob-audit 0.1.0"
    assert not torch_loaded


@pytest.mark.parametrize("command", ["certify", "report", "train", "import"])
def test_flags_show_no_bool_type(command):
    result = run(command, "--help")
    assert result.exit_code == 0
    assert "<bool>" not in result.output
    assert "--json" in result.output or "--force" in result.output or "--quiet" in result.output


def test_top_level_help_shows_no_bool_type():
    result = run("--help")
    assert "--version" in result.output and "<bool>" not in result.output


@pytest.mark.parametrize("word", ["true", "False", "1", "yes"])
def test_a_value_after_a_flag_is_a_usage_error(word):
    result = run("certify", "--json", word)
    assert result.exit_code == 2
    assert f"error: --json is a flag and takes no value: write --json, not --json {word}" in (
        result.output
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["certify", "--weights", "0,1"],
            "--weights 0,1: norm weights must be finite and positive, got [0.0, 1.0]",
        ),
        (["certify", "--episodes", "0"], "--episodes must be at least 1, got 0"),
        (
            ["attack", "--episodes", "0", "--pgd", "eps=0.05"],
            "--episodes must be at least 1, got 0",
        ),
        (["report", "--episodes", "0"], "--episodes must be at least 1, got 0"),
        (
            ["train", "--env", "MountainCar-v0", "--steps", "0", "--out", "{tmp}/m.pt"],
            "--steps must be at least 1, got 0",
        ),
        (
            ["train", "--env", "MountainCar-v0", "--weights", "-1", "--out", "{tmp}/m.pt"],
            "--weights -1: norm weights must be finite and positive, got [-1.0]",
        ),
    ],
)
def test_bad_option_values_exit_2(args, message, tmp_path):
    result = run(*[a.format(tmp=tmp_path) for a in args])
    assert result.exit_code == 2, result.output
    assert f"error: {message}" in " ".join(result.output.split())


def test_an_os_error_exits_5_not_1():
    @handle_errors
    def writes():
        raise PermissionError(13, "Permission denied", "out/x")

    with pytest.raises(Exception) as info:
        writes()
    assert info.value.exit_code == FileAccessError.exit_code == 5


def test_a_bad_step_summary_path_exits_5(tmp_path):
    shutil.copy(EXAMPLE, tmp_path / "results.json")
    result = run(
        "report", "--from", tmp_path / "results.json", env={"GITHUB_STEP_SUMMARY": str(tmp_path)}
    )
    assert result.exit_code == 5, result.output
    assert f"error: Is a directory: {tmp_path}" in result.output


def test_report_out_creates_missing_folders(tmp_path):
    shutil.copy(EXAMPLE, tmp_path / "results.json")
    target = tmp_path / "a" / "b" / "report"
    result = run("report", "--from", tmp_path / "results.json", "--out", target)
    assert result.exit_code == 0, result.output
    assert (target / "index.html").is_file()


def test_out_under_a_file_is_refused_alike(tmp_path):
    (tmp_path / "f").write_text("x")
    shutil.copy(EXAMPLE, tmp_path / "results.json")
    rep = run("report", "--from", tmp_path / "results.json", "--out", tmp_path / "f" / "r")
    trn = run("train", "--env", "MountainCar-v0", "--out", tmp_path / "f" / "m.pt")
    for result, target in ((rep, "r"), (trn, "m.pt")):
        assert result.exit_code == 2
        assert f"{tmp_path / 'f' / target}: {tmp_path / 'f'} is not a folder" in result.output


def test_train_writes_into_missing_folders(tmp_path):
    target = tmp_path / "new" / "m.pt"
    result = run(
        "train", "--env", "MountainCar-v0", "--steps", "300", "--eval-episodes", "0",
        "--out", target, "-q",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert target.is_file()


@pytest.mark.parametrize(
    "args",
    [
        ["train", "--env", "MountainCar-v0", "--steps", "300"],
        ["import", "sb3", "model.zip", "--env", "MountainCar-v0", "--granularity", "0.1,0.01"],
    ],
    ids=["train", "import"],
)
def test_existing_file_needs_force(args, tmp_path):
    target = tmp_path / "m.pt"
    target.write_text("keep me")
    result = run(*args, "--out", target)
    assert result.exit_code == 2
    assert f"error: --out {target} already exists: pass --force to overwrite it" in (
        " ".join(result.output.split())
    )
    assert target.read_text() == "keep me"
