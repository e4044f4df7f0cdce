"""The executor interface: map a function over units of work, gather the results in order.

A unit's function has the form ``fn(shared, unit) -> result``:

* ``shared`` is what every unit needs and is sent once (the policy, the grid, a threat model);
* ``unit`` is one unit of work; it carries everything that makes its result differ from the
  other units' (a slice of cells, a block of states, an episode seed), so its result does not
  depend on where or when it runs.

``fn`` must be a module-level function (a remote backend pickles it by reference), and
``shared``, each unit and each result must be plain data a remote worker can receive: numpy
arrays, dataclasses, tensors. Nothing else is required of them; in particular a backend never
reorders results.

>>> def square_plus(offset, x):
...     return x * x + offset
>>> LocalExecutor().map(square_plus, [1, 2, 3], shared=10)
[11, 14, 19]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from enum import Enum
from typing import Any, Protocol, TypeVar

from sarob_audit.errors import SarobError, UsageError
from sarob_audit.progress import Bar

S = TypeVar("S")
T = TypeVar("T")
R = TypeVar("R")


class Backend(str, Enum):
    """Where units of work run (the ``--backend`` choice)."""

    LOCAL = "local"
    RAY = "ray"


class BackendError(SarobError):
    """A backend cannot run the work: its extra is not installed, or its cluster failed."""


class Executor(Protocol):
    """Runs units of work and returns their results in the order of the units."""

    def map(
        self,
        fn: Callable[[S, T], R],
        units: Sequence[T],
        *,
        shared: S = None,
        bar: Bar | None = None,
        sizes: Sequence[int] | None = None,
    ) -> list[R]:
        """``[fn(shared, u) for u in units]``, wherever the backend runs them.

        Args:
            fn: a module-level function of ``(shared, unit)``.
            units: the units of work.
            shared: sent once to wherever the units run.
            bar: advanced as units complete, by ``sizes[i]`` (or 1) for unit ``i``.
            sizes: how much progress each unit is worth (for example its number of cells).
        """
        ...


def workers(executor: Executor | None) -> int:
    """How many units ``executor`` runs at once (its ``workers`` attribute; 1 if it has none).

    Algorithms that choose how to cut their work (the episode runner's blocks) read it; it
    never changes a result, only how many units there are.
    """
    return max(1, int(getattr(executor, "workers", 1)))


def episodes_per_task(executor: Executor | None) -> int | None:
    """The block of attack episodes ``executor`` was told to send per unit (``None``: choose)."""
    value = getattr(executor, "episodes_per_task", None)
    return None if value is None else int(value)


class LocalExecutor:
    """Runs every unit in this process, in order (the default backend)."""

    #: One unit at a time.
    workers = 1

    #: Attack episodes per unit: the episode runner's choice (a whole row in one lockstep block).
    episodes_per_task = None

    def map(
        self,
        fn: Callable[[S, T], R],
        units: Sequence[T],
        *,
        shared: S = None,
        bar: Bar | None = None,
        sizes: Sequence[int] | None = None,
    ) -> list[R]:
        out = []
        for i, unit in enumerate(units):
            out.append(fn(shared, unit))
            if bar is not None:
                bar.advance(1 if sizes is None else int(sizes[i]))
        return out

    def close(self) -> None:
        """Nothing to release (a remote backend disconnects here)."""

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def executor_for(backend: Backend | str = Backend.LOCAL, **settings: Any) -> Executor:
    """The executor of ``backend`` (``settings`` are the backend's own, such as an address).

    ``Backend.RAY`` takes the settings of :class:`~sarob_audit.backends.ray.RayExecutor`
    (``address``, ``num_cpus``, ``max_retries``, ``cpus_per_task``, ``episodes_per_task``);
    settings left at ``None``
    are dropped, so a command line can pass its options through whatever the backend.
    """
    backend = Backend(getattr(backend, "value", backend))
    settings = {key: value for key, value in settings.items() if value is not None}
    if backend is Backend.LOCAL:
        if settings:
            names = ", ".join(sorted(settings))
            raise UsageError(f"the local backend has no setting {names} (ray has)")
        return LocalExecutor()
    if backend is Backend.RAY:
        from sarob_audit.backends.ray import RayExecutor  # imports ray only when built

        return RayExecutor(**settings)
    raise AssertionError(f"no executor for backend {backend}")  # every Backend member is mapped
