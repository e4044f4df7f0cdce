"""Declared observation boxes other than the wrapper's, and grids given by their cell counts.

A hand-written wrapper declares its own observation box; the import accepts any box that
contains the abstraction layer's feature range and refuses, naming the feature and the value,
one that contradicts the grid.
"""

from __future__ import annotations

import numpy as np
import pytest
from integrations.sb3_layout import base_data, dqn_tensors, pickled_entry
from typer.testing import CliRunner

from sarob_audit import Grid, load
from sarob_audit.cli.app import app
from sarob_audit.envs.defaults import default_grid
from sarob_audit.errors import ConfigError, GridError
from sarob_audit.integrations import import_sb3
from sarob_audit.integrations.observation_box import check_declared_box
from sarob_audit.integrations.wrapper import abstract_observation_bounds, grid_from_cells

MC = "MountainCar-v0"
GRID = default_grid(MC)  # cells of 0.05 x 0.005 over [-1.2, 0.6] x [-0.07, 0.07]
runner = CliRunner()


def run(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


def declaring(low, high) -> dict:
    """A DQN ``data`` document whose observation space declares the box ``[low, high]``."""
    data = base_data("DQN", GRID)
    data["observation_space"] = pickled_entry(
        "<class 'gymnasium.spaces.box.Box'>",
        b"",
        dtype="float32",
        _shape=[len(low)],
        low=str(np.asarray(low, dtype=np.float32)),
        high=str(np.asarray(high, dtype=np.float32)),
    )
    return data


L, U = list(GRID.low), list(GRID.high)


# ------------------------------------------------------------------------- boxes accepted
def test_a_box_of_the_grid_bounds_for_both_halves_is_accepted(sb3_zip, tmp_path):
    path = sb3_zip(declaring(L + L, U + U), dqn_tensors([4, 8, 3]))
    policy = import_sb3(path, MC)
    assert policy.grid == GRID
    assert policy.info["observation_bounds"].startswith(
        "contain the grid's feature range (looser at features [0, 1, 2, 3])"
    )
    result = run("import", "sb3", path, "--env", MC, "--out", tmp_path / "m.pt")
    assert result.exit_code == 0, result.output
    assert "note: observation bounds contain the grid's feature range" in result.stderr
    assert "cannot confirm its granularity" in result.stderr


def test_unbounded_and_partly_looser_boxes_are_accepted():
    inf = [-np.inf] * 4, [np.inf] * 4
    assert check_declared_box(*inf, GRID, "m.zip").looser == (0, 1, 2, 3)
    low, high = abstract_observation_bounds(GRID)
    wider = high.astype(np.float64).copy()
    wider[3] = 1.0  # only the velocity's upper-bound feature is declared looser
    check = check_declared_box(low, wider, GRID, "m.zip")
    assert check.looser == (3,) and not check.matches_exactly


def test_the_wrappers_own_box_matches_exactly_up_to_float32():
    low, high = abstract_observation_bounds(GRID)
    assert check_declared_box(low, high, GRID, "m.zip").matches_exactly
    # a float64 declaration of the same edges: U - g and L + g as decimals
    check = check_declared_box([-1.2, -0.07, -1.15, -0.065], [0.55, 0.065, 0.6, 0.07], GRID, "m")
    assert check.matches_exactly and check.looser == ()


# ------------------------------------------------------------------------- boxes refused
def test_lower_and_upper_halves_interleaved_are_refused_naming_the_feature(sb3_zip):
    # (lo_0, hi_0, lo_1, hi_1), each declared over its dimension's bounds
    path = sb3_zip(
        declaring([L[0], L[0], L[1], L[1]], [U[0], U[0], U[1], U[1]]), dqn_tensors([4, 3])
    )
    with pytest.raises(ConfigError) as info:
        import_sb3(path, MC)
    message = str(info.value)
    # features 0 and 1 happen to contain the layer's range; feature 2 (position uppers) does not
    assert message.startswith(
        "model.zip: observation 2 (the upper bound of grid dimension 0) is declared in "
        "[-0.07, 0.07], but this grid's layer gives it the value -1.15"
    )
    assert "all lower bounds, then all upper bounds" in message and "\n" not in message


def test_a_box_that_leaves_out_a_feature_value_is_refused(sb3_zip):
    low, high = abstract_observation_bounds(GRID)
    high = high.astype(np.float64)
    high[0] = 0.5  # the layer gives the position's lower bound up to 0.55
    path = sb3_zip(declaring(low, high), dqn_tensors([4, 3]))
    with pytest.raises(
        ConfigError,
        match=r"observation 0 \(the lower bound of grid dimension 0\) "
        r"is declared in \[-1\.2, 0\.5\], but this grid's layer gives it the value "
        r"0\.55: the model was trained on another grid",
    ):
        import_sb3(path, MC)


def test_a_bound_inside_the_last_cell_names_the_width_it_implies():
    low, high = abstract_observation_bounds(GRID)
    up = low.astype(np.float64)
    up[2] = -1.175  # the position's upper bounds declared from L + 0.025
    with pytest.raises(
        ConfigError,
        match=r"observation 2 \(the upper bound of grid dimension 0\) "
        r"is declared at least -1\.175, between this grid's bound -1\.2 and its "
        r"smallest value there -1\.15: the wrapper of training had cells of width "
        r"0\.025 there, this grid 0\.05",
    ):
        check_declared_box(up, high, GRID, "m.zip")


def test_a_model_of_a_finer_grid_is_refused_on_the_coarser_one(sb3_zip, tmp_path):
    path = sb3_zip(base_data("DQN", GRID), dqn_tensors([4, 3]))  # the wrapper box of cells 0.05
    coarse = default_grid(MC, granularity=[0.1, 0.005])
    with pytest.raises(
        ConfigError, match=r"observation 0 .* cells of width 0\.05 there, this grid 0\.1"
    ):
        import_sb3(path, MC, coarse)
    result = run("import", "sb3", path, "--env", MC, "--cells", "18,28", "--out", tmp_path / "m.pt")
    assert result.exit_code == 3 and "observation 0" in result.output
    assert not (tmp_path / "m.pt").exists()


# ------------------------------------------------------------------------------- --cells
def test_grid_from_cells_gives_exactly_k_cells_with_edges_at_the_bounds():
    grid = grid_from_cells([-1.2, -0.07], [0.6, 0.07], [18, 14])
    assert grid.shape == (18, 14)
    assert grid.granularity == ((0.6 - -1.2) / 18, (0.07 - -0.07) / 14)
    for e, lo, hi in zip(grid.edges, grid.low, grid.high):
        assert e[0] == lo and abs(e[-1] - hi) <= 2 * np.spacing(hi)
    assert grid_from_cells([0.0, 0.0], [1.0, 3.0], 4) == Grid([0, 0], [1, 3], [0.25, 0.75])


@pytest.mark.parametrize(
    "cells, match",
    [
        ([0, 4], "cells of dimension 0 must be a whole number >= 1, got 0"),
        ([4, 2.5], "cells of dimension 1 must be a whole number >= 1, got 2.5"),
        ([4, 4, 4], "cells has 3 values but the grid has 2 dimensions"),
    ],
)
def test_grid_from_cells_refuses_bad_counts(cells, match):
    with pytest.raises(GridError, match=match):
        grid_from_cells([0.0, 0.0], [1.0, 1.0], cells)


def test_import_with_cells(sb3_zip, tmp_path):
    grid = grid_from_cells(GRID.low, GRID.high, [16, 16])
    data = base_data("DQN", grid)
    path = sb3_zip(data, dqn_tensors([4, 8, 3]))
    result = run("import", "sb3", path, "--env", MC, "--cells", "16", "--out", tmp_path / "m.pt")
    assert result.exit_code == 0, result.output
    policy = load(tmp_path / "m.pt")
    assert policy.grid == grid and policy.grid.shape == (16, 16)
    assert "--cells 16" in policy.info["command"]
    assert policy.info["observation_bounds"].startswith("match")


def test_cells_on_the_command_line_refused(sb3_zip, tmp_path):
    path = sb3_zip(base_data("DQN", GRID), dqn_tensors([4, 3]))
    out = tmp_path / "m.pt"
    both = run(
        "import", "sb3", path, "--env", MC, "--cells", "4", "--granularity", "0.1", "--out", out
    )
    assert both.exit_code == 2 and "give --granularity or --cells, not both" in both.output
    half = run("import", "sb3", path, "--env", MC, "--cells", "4,2.5", "--out", out)
    assert half.exit_code == 2 and "--cells expects whole numbers >= 1, got '4,2.5'" in half.output
    three = run("import", "sb3", path, "--env", MC, "--cells", "4,4,4", "--out", out)
    assert (
        three.exit_code == 3 and "cells has 3 values but the grid has 2 dimensions" in three.output
    )
