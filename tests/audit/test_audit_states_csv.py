"""States from text tables: commas, semicolons or spaces; one-line errors naming file lines."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sarob_audit.audit.states import load_states
from sarob_audit.errors import StateError

WANT = np.array([[-0.5, 0.0], [0.3, -0.05]])


@pytest.mark.parametrize(
    "text",
    [
        "pos,vel\n-0.5,0.0\n0.3,-0.05\n",
        "pos;vel\n-0.5;0.0\n0.3;-0.05\n",
        "pos vel\n-0.5 0.0\n  0.3\t-0.05\n",
        "-0.5, 0.0\n\n0.3, -0.05\n",
    ],
    ids=["comma", "semicolon", "space", "no-header-blank-line"],
)
def test_separators_are_read_alike(tmp_path, text):
    path = tmp_path / "s.csv"
    path.write_text(text)
    assert np.array_equal(load_states(path), WANT)


def test_a_single_data_line_is_one_state(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("-0.5,0.0")
    assert np.array_equal(load_states(path), WANT[:1])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("pos,vel\n-0.5,0.0\n0.3,abc\n", "line 3: 'abc' is not a number"),
        ("pos,vel\n-0.5,0.0\n0.3,nan\n", "line 3: dimension 1 is nan (states must be finite)"),
        ("pos,vel\n-0.5,0.0\n0.3\n", "line 3 has 1 numbers, line 2 has 2"),
        ("0,5;0,1\n", "line 1: '0,5' is not a number (write decimals with a point)"),
        ("pos,vel\n", "holds no states (one state a line, e.g. -0.5,0.0)"),
        ("", "holds no states (one state a line, e.g. -0.5,0.0)"),
    ],
    ids=["word", "nan", "ragged", "decimal-comma", "header-only", "empty"],
)
def test_bad_tables_are_one_line_with_file_lines(tmp_path, text, message):
    path = tmp_path / "s.csv"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing leaks as a numpy warning
        with pytest.raises(StateError) as info:
            load_states(path)
    assert str(info.value) == f"states file {path} {message}"
    assert "\n" not in str(info.value)
