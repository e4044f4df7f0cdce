"""The README's Python example runs and prints what the README says it prints."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")


def block(language: str) -> str:
    """The first fenced block of ``language`` after the README's Python API heading."""
    api = README[README.index("## Python API") :]
    match = re.search(rf"^```{language}\n(.*?)^```$", api, re.S | re.M)
    assert match, f"no {language} block under 'Python API'"
    return match.group(1)


def test_readme_python_example_prints_its_documented_output(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # the example writes nothing; if it did, not into the repo
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(block("python"), "README.md", "exec"), {"__name__": "readme"})
    assert printed.getvalue() == block("text")
    assert list(tmp_path.iterdir()) == []
