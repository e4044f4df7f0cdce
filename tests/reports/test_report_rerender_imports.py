"""``report --from results.json`` re-renders without importing torch or gymnasium.

The re-render runs in a fresh interpreter so that ``sys.modules`` shows only what it loaded;
its files must equal those of the same re-render done in this process.
"""

from __future__ import annotations

import json
import subprocess
import sys

from sarob_audit.reports.jsonfmt import render_json

from .conftest import invoke, tiny_report

CHILD = r"""
import json, sys
from typer.testing import CliRunner
from sarob_audit.cli.app import app
result = CliRunner().invoke(app, sys.argv[1:])
loaded = sorted(m for m in ("torch", "gymnasium", "scipy", "matplotlib") if m in sys.modules)
print(json.dumps({"exit_code": result.exit_code, "loaded": loaded, "output": result.output}))
"""


def test_rerender_loads_neither_torch_nor_gymnasium(tmp_path):
    source = tmp_path / "results.json"
    source.write_text(render_json(tiny_report(failing=False)), encoding="utf-8")
    args = ["report", "--from", str(source), "--quiet"]
    done = subprocess.run(
        [sys.executable, "-c", CHILD, *args, "--out", str(tmp_path / "fresh")],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["exit_code"] == 0, got["output"]
    assert got["loaded"] == ["matplotlib"]  # the figures; nothing that computes

    here = invoke(*args, "--out", tmp_path / "here")
    assert here.exit_code == 0, here.output
    for name in ("index.html", "report.md", "results.json"):
        fresh = (tmp_path / "fresh" / name).read_bytes()
        assert fresh == (tmp_path / "here" / name).read_bytes(), name
