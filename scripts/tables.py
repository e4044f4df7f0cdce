"""What the table scripts (table2.py, table3.py) share: their cache of measured runs, the
recorded training command of a bundled model, and writing the page."""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
from collections.abc import Callable
from pathlib import Path

from sarob_audit.core.checkpoint import load, policy_sha256
from sarob_audit.serialize import write_atomic

REPO = Path(__file__).resolve().parent.parent


def saved_run(folder: Path | None, path: Path, settings: dict, build: Callable[[dict], object]):
    """A run measured earlier with the same checkpoint and settings (``--runs``), built from its
    saved fields by ``build``, or ``None``."""
    if folder is None or not (folder / f"{path.stem}.json").exists():
        return None
    data = json.loads((folder / f"{path.stem}.json").read_text(encoding="utf-8"))
    if data.get("settings") != settings or data["run"]["sha256"] != policy_sha256(load(path)):
        return None
    return build(data["run"])


def save_run(folder: Path | None, run, settings: dict) -> None:
    """Keep ``run`` (a dataclass with a ``name``) in ``folder`` beside the settings it used."""
    if folder is not None:
        page = json.dumps({"settings": settings, "run": dataclasses.asdict(run)}, indent=1)
        write_atomic(folder / f"{run.name}.json", page + "\n")


def train_command(prefix: str, suffix: str) -> str | None:
    """The recorded command of the bundled model ``<prefix>-<suffix>``, if
    scripts/train_bundled.sh has it."""
    script = REPO / "scripts" / "train_bundled.sh"
    for line in script.read_text(encoding="utf-8").splitlines():
        if line.startswith("sarob-audit train ") and f"{prefix}-{suffix}.pt" in line:
            return line.strip()
    return None


def command_line(script: str, argv) -> str:
    """The command that wrote a page, as the page quotes it."""
    return shlex.join(["python", script, *(argv if argv is not None else sys.argv[1:])])


def write_page(page: str, out: Path | None) -> None:
    """The page to ``out`` (atomically), or to stdout."""
    if out is None:
        sys.stdout.write(page)
    else:
        write_atomic(out, page)
