"""Progress in logs: a plain line every few seconds when stderr is not a terminal (item 11)."""

from __future__ import annotations

import io
import threading

from sarob_audit import progress as progress_module
from sarob_audit.progress import LogProgress, RichProgress, cli_progress


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_lines_are_throttled_by_time():
    clock, stream = FakeClock(), io.StringIO()
    log = LogProgress(stream, every=5.0, clock=clock)
    with log.task("certifying (global, l_inf)", total=5000) as bar:
        for _ in range(12):  # 12 advances of 100 states, one clock second apart
            clock.now += 1.0
            bar.advance(100)
        clock.now += 0.5
    assert stream.getvalue().splitlines() == [
        "certifying (global, l_inf): 500/5000, 5 s",
        "certifying (global, l_inf): 1000/5000, 10 s",
        "certifying (global, l_inf): 1200/5000, 12 s (done)",
    ]


def test_short_work_prints_nothing():
    clock, stream = FakeClock(), io.StringIO()
    with LogProgress(stream, every=5.0, clock=clock).task("sweeping cells", total=None) as bar:
        clock.now += 4.9
        bar.advance(7)
    assert stream.getvalue() == ""


def test_unknown_total_counts_alone():
    clock, stream = FakeClock(), io.StringIO()
    with LogProgress(stream, every=2.0, clock=clock).task("training dqn", total=None) as bar:
        clock.now += 2.0
        bar.advance(3)
    assert stream.getvalue().splitlines()[0] == "training dqn: 3, 2 s"


def test_advances_from_threads_all_count():
    clock, stream = FakeClock(), io.StringIO()
    with LogProgress(stream, every=0.0, clock=clock).task("episodes", total=400) as bar:
        workers = [
            threading.Thread(target=lambda: [bar.advance() for _ in range(100)]) for _ in range(4)
        ]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
    assert stream.getvalue().splitlines()[-1].startswith("episodes: 400/400")


def test_cli_progress_picks_by_terminal(monkeypatch):
    class Stderr(io.StringIO):
        def __init__(self, tty: bool) -> None:
            super().__init__()
            self.tty = tty

        def isatty(self) -> bool:
            return self.tty

    monkeypatch.setattr(progress_module.sys, "stderr", Stderr(False))
    assert isinstance(cli_progress(False), LogProgress)
    assert not isinstance(cli_progress(True), (LogProgress, RichProgress))
    monkeypatch.setattr(progress_module.sys, "stderr", Stderr(True))
    assert isinstance(cli_progress(False), RichProgress)
