"""Writing a report folder atomically, and the CI job summary.

A report folder holds ``index.html``, ``report.md`` and ``results.json``. All three are written
into a temporary sibling folder first, which then takes the report's name with one rename, so a
reader (a CI job uploading artifacts) sees either the previous complete report or the new
complete one, never a mixture or a half-written file. When a previous report exists it is
renamed aside just before and removed just after; an interruption exactly between those two
renames leaves no report at that name, and never a partial one.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from sarob_audit.errors import ConfigError
from sarob_audit.reports.html import render_html
from sarob_audit.reports.jsonfmt import render_json
from sarob_audit.reports.markdown import SUMMARY_LIMIT, render_markdown, render_summary
from sarob_audit.reports.model import AuditReport

#: The files of a report folder.
REPORT_FILES = ("index.html", "report.md", "results.json")

#: Files a report folder may also hold, which a new report replaces (drops) with the rest: a
#: picture of the page would show the earlier report.
REPLACED_FILES = ("screenshot.png",)


def render_files(report: AuditReport) -> dict[str, str]:
    """File name -> text of every file of the report folder."""
    return {
        "index.html": render_html(report),
        "report.md": render_markdown(report),
        "results.json": render_json(report),
    }


def _check_target(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(
            f"--out {out} is a file: give a folder for the report, such as reports/NAME"
        )
    if out.is_dir():
        known = (*REPORT_FILES, *REPLACED_FILES)
        foreign = sorted(p.name for p in out.iterdir() if p.name not in known)
        if foreign:
            raise ConfigError(
                f"--out {out} holds other files ({', '.join(foreign[:3])}) and would be replaced: "
                "give a new folder or an earlier report's folder, such as reports/NAME"
            )


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_folder(out: str | os.PathLike, files: dict[str, str]) -> Path:
    """Write ``files`` as the folder ``out``, replacing an earlier report there atomically."""
    out = Path(out)
    _check_target(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=out.parent))
    old: Path | None = None
    try:
        for name, text in files.items():
            path = tmp / name
            path.write_text(text, encoding="utf-8")
            _fsync(path)
        os.chmod(tmp, 0o755)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.rename(out, old / out.name)  # moving into an empty folder cannot clash
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and (old / out.name).exists() and not out.exists():
            os.rename(old / out.name, out)  # put the earlier report back
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    return out


def write_report(report: AuditReport, out: str | os.PathLike) -> Path:
    """Render ``report`` and write its folder atomically."""
    return write_folder(out, render_files(report))


def append_step_summary(path: str | os.PathLike, report: AuditReport) -> int:
    """Append the Markdown summary to a GitHub job summary file; returns the bytes written.

    The text stays within what is left of GitHub's 1 MiB per-step limit.
    """
    path = Path(path)
    used = path.stat().st_size if path.exists() else 0
    text = render_summary(report, limit=max(0, SUMMARY_LIMIT - used - 2))
    if not text:
        return 0
    data = ("\n" if used else "") + text
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(data)
    return len(data.encode())
