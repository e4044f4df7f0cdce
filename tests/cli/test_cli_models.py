"""``sarob-audit models`` and ``sarob_audit.load(name)``."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

import sarob_audit
from sarob_audit.cli.app import app
from sarob_audit.core.checkpoint import load_meta
from sarob_audit.models import DEFAULT_MODEL, bundled_models


def test_models_lists_each_bundled_model_on_one_line():
    result = CliRunner().invoke(app, ["models"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == list(bundled_models())
    default = next(line for line in lines if line.startswith(DEFAULT_MODEL))
    meta, _ = load_meta(bundled_models()[DEFAULT_MODEL])
    ev = meta["info"]["evaluation"]  # the checkpoint's recorded evaluation
    assert default.split() == [
        DEFAULT_MODEL, "MountainCar-v0", "dqn", "return", f"{ev['mean_return']:.1f}", "±",
        f"{ev['std_return']:.1f}", "median", "l_inf", "certificate", "0.01997", "(unit",
        "weights,", "20", "episodes)", "(default)",
    ]  # fmt: skip
    assert f"{ev['median_certificate']:.4g}" == "0.01997"


def test_load_accepts_a_bundled_name():
    by_name = sarob_audit.load(DEFAULT_MODEL)
    by_path = sarob_audit.load(bundled_models()[DEFAULT_MODEL])
    states = by_name.grid.cell_centre(by_name.grid.unravel([0, 7, 99]))
    assert by_name.env_id == "MountainCar-v0"
    assert np.array_equal(by_name.act(states), by_path.act(states))
