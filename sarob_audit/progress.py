"""Progress reporting for long work, decoupled from rich so the library stays quiet by default.

Library functions take an optional :class:`Progress`; the command line passes a rich-backed one
that draws bars on stderr, and only when stderr is a terminal and ``--quiet`` is not given.

>>> with null_progress().task("work", total=3) as bar:
...     bar.advance(3)
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Protocol


class Bar(Protocol):
    def advance(self, amount: int = 1) -> None: ...


class Progress(Protocol):
    def task(
        self, description: str, total: int | None
    ) -> contextlib.AbstractContextManager[Bar]: ...


class _NullBar:
    def advance(self, amount: int = 1) -> None:
        pass


class _NullProgress:
    @contextlib.contextmanager
    def task(self, description: str, total: int | None) -> Iterator[Bar]:
        yield _NullBar()


def null_progress() -> Progress:
    """A progress reporter that shows nothing."""
    return _NullProgress()


class _RichBar:
    def __init__(self, progress, task_id) -> None:
        self._progress, self._task = progress, task_id

    def advance(self, amount: int = 1) -> None:
        self._progress.advance(self._task, amount)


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
            yield _RichBar(prog, prog.add_task(description, total=total))


def cli_progress(quiet: bool) -> Progress:
    """Rich bars when stderr is a terminal and not ``quiet``; otherwise nothing."""
    if quiet or not sys.stderr.isatty():
        return null_progress()
    return RichProgress()
