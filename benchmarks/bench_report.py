"""Re-rendering a report from results.json against a full report run, measured side by side.

    python benchmarks/bench_report.py [MODEL] [--suite FILE] [--episodes N] [--repeat K]

Two measurements, each in fresh Python processes so neither profits from the other's warm
caches:

* **work**: a child process imports the tool, then times only the work: the full run
  (``build_report`` + ``write_report``: certification, maps, attacks, rendering, atomic write)
  or the re-render (``load_results`` + gates + ``write_report``). Imports are the same for both
  and are left out.
* **command**: wall time of ``sarob-audit report ...`` against ``sarob-audit report --from ...``,
  interpreter start and imports included.

It prints both ratios; the re-render's time is the median of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, sys, time
import torch
torch.set_num_threads(1)
from pathlib import Path
from sarob_audit.cli.common import load_model
from sarob_audit.reports import (
    ReportConfig, build_report, evaluate, load_results, parse_gates, write_report,
)
from sarob_audit.reports.assemble import with_gates

mode, model, out, suite, episodes = sys.argv[1:6]
gates = parse_gates(["certified@0.01>=0.5"])
t0 = time.perf_counter()
if mode == "full":
    config = ReportConfig(episodes=int(episodes), suite=Path(suite) if suite else None, gates=gates)
    policy = load_model(model or None)
    report = build_report(policy, config, checkpoint=model or "default", command="bench")
    write_report(report, out)
else:
    report = load_results(out)
    write_report(with_gates(report, evaluate(report, gates)), out)
print(json.dumps({"seconds": time.perf_counter() - t0}))
"""


def child(mode: str, model: str, out: Path, suite: str, episodes: int) -> float:
    args = [sys.executable, "-c", CHILD, mode, model, str(out), suite, str(episodes)]
    done = subprocess.run(args, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])["seconds"]


def command(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        ["sarob-audit", "report", *args, "--quiet"], capture_output=True, text=True, check=True
    )
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "model", nargs="?", default="", help="checkpoint (default: the bundled default)"
    )
    parser.add_argument(
        "--suite", default="", help="attack suite (default: the report's default attacks)"
    )
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    a = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "report"
        full = child("full", a.model, out, a.suite, a.episodes)
        again = statistics.median(
            child("rerender", a.model, out, a.suite, a.episodes) for _ in range(a.repeat)
        )
        cmd = [a.model] if a.model else []
        cmd += ["--episodes", str(a.episodes), "--out", str(Path(tmp) / "cli")]
        cmd += ["--suite", a.suite] if a.suite else []
        cli_full = command(cmd)
        cli_again = statistics.median(
            command(["--from", str(Path(tmp) / "cli" / "results.json")]) for _ in range(a.repeat)
        )
    print(
        f"model: {a.model or 'bundled default'}, episodes {a.episodes}, "
        f"suite {a.suite or 'default'}"
    )
    print(f"work:    full run {full:8.2f} s   re-render {again:6.3f} s   ratio {again / full:6.2%}")
    print(
        f"command: full run {cli_full:8.2f} s   re-render {cli_again:6.3f} s   "
        f"ratio {cli_again / cli_full:6.2%}"
    )


if __name__ == "__main__":
    main()
