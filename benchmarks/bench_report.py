"""Re-rendering a report from results.json against a full report run, measured side by side.

    python benchmarks/bench_report.py [MODEL] [--suite FILE] [--episodes N] [--repeat K]

Two measurements, each in fresh Python processes so neither profits from the other's warm
caches:

* **work**: a child process imports the tool, then times only the work: the full run
  (``run_audit`` + ``write_report``: certification, maps, attacks, rendering, atomic write)
  or the re-render (``load_results`` + gates + ``write_report``). Imports are the same for both
  and are left out.
* **command**: wall time of ``sarob-audit report ...`` against ``sarob-audit report --from ...``,
  interpreter start and imports included (the environment's own ``sarob-audit`` script, so no
  version-manager shim is timed). ``sarob-audit --help`` is timed too: the start-up floor.

The four measurements are interleaved, one of each per round, so that a change in the machine's
load falls on all of them alike; each time printed is the median over ``--repeat`` rounds.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, sys, time
import torch
torch.set_num_threads(1)
from pathlib import Path
from sarob_audit.cli.common import load_model
from sarob_audit.audit import AuditConfig, run_audit
from sarob_audit.reports import evaluate, load_results, parse_gates, write_report
from sarob_audit.reports.assemble import with_gates
# The figures import matplotlib when they first draw: load it here, outside the timed work.
import matplotlib.backends.backend_agg, matplotlib.backends.backend_svg, matplotlib.collections
import matplotlib.colors, matplotlib.figure, matplotlib.patches

mode, model, out, suite, episodes = sys.argv[1:6]
gates = parse_gates(["certified@0.01>=0.5"])
t0 = time.perf_counter()
if mode == "full":
    config = AuditConfig(episodes=int(episodes), suite=Path(suite) if suite else None, gates=gates)
    policy = load_model(model or None)
    report = run_audit(policy, config, checkpoint=model or "default", command="bench")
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


def sarob_audit() -> list[str]:
    """The environment's ``sarob-audit`` script, or the same entry point through ``-m``."""
    script = Path(sysconfig.get_path("scripts")) / "sarob-audit"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "sarob_audit.cli"]


def command(args: list[str]) -> float:
    """Wall time of one ``sarob-audit ARGS`` process."""
    t0 = time.perf_counter()
    subprocess.run([*sarob_audit(), *args], capture_output=True, text=True, check=True)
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
    parser.add_argument("--repeat", type=int, default=3, help="rounds (each runs all four)")
    a = parser.parse_args()
    times: dict[str, list[float]] = {
        k: [] for k in ("full", "again", "cli_full", "cli_again", "help")
    }
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.repeat):
            out, cli_out = Path(tmp) / f"work{i}", Path(tmp) / f"cli{i}"
            times["full"].append(child("full", a.model, out, a.suite, a.episodes))
            times["again"].append(child("rerender", a.model, out, a.suite, a.episodes))
            cmd = ["report", *([a.model] if a.model else []), "--episodes", str(a.episodes)]
            cmd += ["--suite", a.suite] if a.suite else []
            times["cli_full"].append(command([*cmd, "--out", str(cli_out), "--quiet"]))
            again = ["report", "--from", str(cli_out / "results.json"), "--quiet"]
            times["cli_again"].append(command(again))
            times["help"].append(command(["--help"]))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(
        f"model: {a.model or 'bundled default'}, episodes {a.episodes}, "
        f"suite {a.suite or 'default'}; median of {a.repeat} interleaved rounds"
    )
    print(
        f"work:    full run {med['full']:8.2f} s   re-render {med['again']:6.3f} s   "
        f"ratio {med['again'] / med['full']:6.2%}"
    )
    print(
        f"command: full run {med['cli_full']:8.2f} s   re-render {med['cli_again']:6.3f} s   "
        f"ratio {med['cli_again'] / med['cli_full']:6.2%}"
    )
    print(f"start-up: sarob-audit --help {med['help']:6.3f} s   ({' '.join(sarob_audit())})")


if __name__ == "__main__":
    main()
