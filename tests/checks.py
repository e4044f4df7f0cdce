"""Assertions several test files share."""

from __future__ import annotations


def one_line_error(res, *needles) -> None:
    """A CLI result that failed with one ``error:`` line containing every needle."""
    assert res.exit_code != 0
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), res.output
    for n in needles:
        assert n in lines[0], lines[0]
