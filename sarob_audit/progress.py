"""Progress reporting for long work, decoupled from rich so the library stays quiet by default.

Library functions take an optional :class:`Progress`; the command line passes a rich-backed one
that draws bars on stderr when stderr is a terminal, and a :class:`LogProgress` that prints a
plain line every few seconds when it is not (CI logs, files); ``--quiet`` shows nothing.

>>> with null_progress().task("work", total=3) as bar:
...     bar.advance(3)
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Protocol, TextIO


class Bar(Protocol):
    def advance(self, amount: int = 1) -> None: ...


def note(bar, text: str) -> None:
    """Show ``text`` beside ``bar``'s description (long work's latest news, such as a
    trainer's recent return); a bar without a ``note`` method shows nothing more."""
    show = getattr(bar, "note", None)
    if show is not None:
        show(text)


class Progress(Protocol):
    def task(
        self, description: str, total: int | None
    ) -> contextlib.AbstractContextManager[Bar]: ...


class _NullBar:
    def advance(self, amount: int = 1) -> None:
        pass

    def note(self, text: str) -> None:
        pass


class _NullProgress:
    @contextlib.contextmanager
    def task(self, description: str, total: int | None) -> Iterator[Bar]:
        yield _NullBar()


def null_progress() -> Progress:
    """A progress reporter that shows nothing."""
    return _NullProgress()


class _RichBar:
    def __init__(self, progress, task_id, description: str) -> None:
        self._progress, self._task, self._description = progress, task_id, description

    def advance(self, amount: int = 1) -> None:
        self._progress.advance(self._task, amount)

    def note(self, text: str) -> None:
        self._progress.update(self._task, description=f"{self._description} ({text})")


class RichProgress:
    """Rich progress bars on stderr.

    Bars draw in the process that made them: sent to another process (a worker of a remote
    backend, inside the work's shared objects), a reporter arrives as one that shows nothing.
    """

    def __reduce__(self):
        return (null_progress, ())

    def __init__(self) -> None:
        from rich.console import Console

        self._console = Console(stderr=True)

    @contextlib.contextmanager
    def task(self, description: str, total: int | None) -> Iterator[Bar]:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
        )
        with Progress(*columns, console=self._console, transient=True) as prog:
            yield _RichBar(prog, prog.add_task(description, total=total), description)


class _LogBar:
    """Counts work done and prints a line when ``every`` seconds passed since the last one."""

    def __init__(self, owner: LogProgress, description: str, total: int | None) -> None:
        self._owner, self._description, self._total = owner, description, total
        self._done, self._lines, self._note = 0, 0, ""
        self._start = self._last = owner.clock()
        self._lock = threading.Lock()  # executors may advance from worker threads

    def advance(self, amount: int = 1) -> None:
        with self._lock:
            self._done += amount
            now = self._owner.clock()
            if now - self._last >= self._owner.every:
                self._last = now
                self._print(now)

    def note(self, text: str) -> None:
        with self._lock:
            self._note = f" ({text})"

    def finish(self) -> None:
        """A closing line, only for work that already printed one (short work stays silent)."""
        if self._lines:
            self._print(self._owner.clock(), " (done)")

    def _print(self, now: float, end: str = "") -> None:
        count = f"{self._done}/{self._total}" if self._total is not None else f"{self._done}"
        elapsed = f"{now - self._start:.0f} s"
        self._owner.stream.write(f"{self._description}: {count}, {elapsed}{self._note}{end}\n")
        self._owner.stream.flush()
        self._lines += 1


class LogProgress:
    """Plain progress lines for logs, at most one every ``every`` seconds per task.

    >>> import io
    >>> ticks = iter([0.0, 1.0, 6.0, 7.0, 8.0])
    >>> log = LogProgress(io.StringIO(), every=5.0, clock=lambda: next(ticks))
    >>> with log.task("certifying (global, l_inf)", total=3) as bar:
    ...     bar.advance(); bar.advance(); note(bar, "2 exact"); bar.advance()
    >>> print(log.stream.getvalue(), end="")
    certifying (global, l_inf): 2/3, 6 s
    certifying (global, l_inf): 3/3, 8 s (2 exact) (done)
    """

    def __init__(
        self,
        stream: TextIO | None = None,
        *,
        every: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.every, self.clock = every, clock

    @contextlib.contextmanager
    def task(self, description: str, total: int | None) -> Iterator[Bar]:
        bar = _LogBar(self, description, total)
        yield bar
        bar.finish()


def cli_progress(quiet: bool) -> Progress:
    """Nothing when ``quiet``; rich bars when stderr is a terminal; plain lines otherwise."""
    if quiet:
        return null_progress()
    if not sys.stderr.isatty():
        return LogProgress()
    return RichProgress()
