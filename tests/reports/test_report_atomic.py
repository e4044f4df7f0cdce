"""Atomic report folders: an interrupted write leaves the earlier report (or none), never a mix."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import pytest

from sarob_audit.reports import output
from sarob_audit.reports.output import REPORT_FILES, write_folder, write_report


def files(text: str) -> dict[str, str]:
    """Three files whose contents all name ``text``, so a mixture is easy to see."""
    return {name: f"{text} {name}\n" * 2000 for name in REPORT_FILES}


def read(folder) -> dict[str, str]:
    return {p.name: p.read_text(encoding="utf-8") for p in folder.iterdir()}


def test_writes_and_replaces(tmp_path):
    out = tmp_path / "r"
    write_folder(out, files("old"))
    assert read(out) == files("old")
    write_folder(out, files("new"))
    assert read(out) == files("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no temporary folders left


def test_a_screenshot_of_the_earlier_report_is_replaced_other_files_are_refused(tmp_path):
    out = tmp_path / "r"
    write_folder(out, files("old"))
    (out / "screenshot.png").write_bytes(b"picture of the old page")
    write_folder(out, files("new"))
    assert read(out) == files("new")  # the stale picture went with the old report
    (out / "keep.txt").write_text("mine", encoding="utf-8")
    with pytest.raises(output.ConfigError, match=r"holds other files \(keep.txt\)"):
        write_folder(out, files("newer"))
    assert (out / "keep.txt").read_text(encoding="utf-8") == "mine"


def test_failure_while_writing_keeps_the_old_report(tmp_path, monkeypatch):
    out = tmp_path / "r"
    write_folder(out, files("old"))
    calls = []

    def interrupted(path):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(output, "_fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_folder(out, files("new"))
    assert read(out) == files("old")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_failure_between_the_renames_puts_the_old_report_back(tmp_path, monkeypatch):
    out = tmp_path / "r"
    write_folder(out, files("old"))
    real = os.rename
    calls = []

    def rename(src, dst):
        calls.append(dst)
        if len(calls) == 2:  # the new folder taking the report's name
            raise OSError("disk gone")
        return real(src, dst)

    monkeypatch.setattr(output.os, "rename", rename)
    with pytest.raises(OSError, match="disk gone"):
        write_folder(out, files("new"))
    assert read(out) == files("old")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_render_failure_writes_nothing(tmp_path, tiny, monkeypatch):
    out = tmp_path / "r"
    write_folder(out, files("old"))

    def broken(report):
        raise RuntimeError("renderer broke")

    monkeypatch.setattr(output, "render_json", broken)
    with pytest.raises(RuntimeError):
        write_report(tiny, out)
    assert read(out) == files("old")


KILLER = """
import os, random, signal, sys, time
from pathlib import Path
from sarob_audit.reports.output import REPORT_FILES, write_folder

out = Path(sys.argv[1])
rng = random.Random(0)
for k in range(25):
    child = os.fork()
    if child == 0:  # the writer: rewrite the report until killed
        i = 0
        while True:
            i += 1
            write_folder(out, {n: f"run{k}.{i} {n}\\n" * 20000 for n in REPORT_FILES})
    time.sleep(rng.uniform(0.002, 0.08))
    os.kill(child, signal.SIGKILL)
    os.waitpid(child, 0)
    if not out.exists():
        print("missing", flush=True)
        continue
    names = sorted(p.name for p in out.iterdir())
    texts = {p.name: p.read_text() for p in out.iterdir()}
    runs = {t.split(" ", 1)[0] for t in texts.values()}
    whole = names == sorted(REPORT_FILES) and len(runs) == 1 and all(
        t == f"{next(iter(runs))} {n}\\n" * 20000 for n, t in texts.items()
    )
    state = "whole" if whole else "BROKEN"
    print(state, " ".join(names), " ".join(sorted(runs)), flush=True)
"""


def test_killed_writer_leaves_a_whole_report_or_none(tmp_path):
    """SIGKILL a process that keeps rewriting the report, at 25 random moments: every time the
    folder holds three complete files from one single write, or (between the two renames) no
    folder at all; never a mixture or a truncated file."""
    result = subprocess.run(
        [sys.executable, "-c", KILLER, str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 25
    assert not [line for line in lines if line.startswith("BROKEN")], lines
    assert sum(line.startswith("whole") for line in lines) >= 10  # most kills land mid-write


def test_report_folder_from_a_real_report(full_report, tmp_path):
    from sarob_audit.reports.jsonfmt import load_results

    report = load_results(full_report)
    out = write_report(dataclasses.replace(report, title="copy"), tmp_path / "copy")
    assert json.loads((out / "results.json").read_text(encoding="utf-8"))["title"] == "copy"
