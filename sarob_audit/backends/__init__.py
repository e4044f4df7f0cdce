"""Where units of work run: the executor interface and its backends.

Algorithms that split into independent units (chunks of a sweep's cells, shards of states to
certify, seeded attack episodes) never loop over them themselves: they hand a module-level
function and the list of units to an :class:`Executor`, which returns the results in the order
of the units. :class:`LocalExecutor` runs them in this process, one after the other; other
backends run the same units elsewhere and must return the same results: ``Backend.RAY``
(:mod:`sarob_audit.backends.ray`, the ``ray`` extra) runs each unit as a Ray task.
"""

from sarob_audit.backends.executor import (
    Backend,
    BackendError,
    Executor,
    LocalExecutor,
    episodes_per_task,
    executor_for,
    workers,
)

__all__ = [
    "Backend",
    "BackendError",
    "Executor",
    "LocalExecutor",
    "episodes_per_task",
    "executor_for",
    "workers",
]
