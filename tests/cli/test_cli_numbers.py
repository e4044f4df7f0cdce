"""Printed numbers carry no float noise."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from sarob_audit.cli.app import app
from sarob_audit.cli.train_cmd import _shown


def test_a_witness_just_below_zero_prints_as_minus_zero(tmp_path):
    np.save(tmp_path / "s.npy", np.array([[-0.5, 0.0]]))
    result = CliRunner().invoke(app, ["certify", "--states", str(tmp_path / "s.npy"), "--top", "1"])
    assert result.exit_code == 0, result.output
    row = next(line for line in result.stdout.splitlines() if "[-0.5, 0]" in line)
    cells = [c.strip() for c in row.strip("│ ").split("│")]
    assert cells == ["[-0.5, 0]", "2", "0.02778", "0.02778", "[-0.45, -0]", "0"]
    assert "e-324" not in result.stdout


def test_train_summary_numbers_are_rounded():
    assert _shown(-98.75000000000001) == "-98.75"
    assert _shown(0.07000000000000006) == "0.07"
    assert _shown(None) == "-"
