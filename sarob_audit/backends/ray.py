"""The Ray backend: the same units of work as Ray tasks, on a local instance or a cluster.

``RayExecutor.map(fn, units, shared=...)`` puts ``shared`` into Ray's object store once, starts
one task ``fn(shared, unit)`` per unit (each worker deserializes ``shared`` once), and gathers the results in the order of the units,
advancing the progress bar as tasks complete. Each unit carries its own seed, so the results
equal :class:`~sarob_audit.backends.LocalExecutor`'s whatever worker runs which unit, and when.

Failures, as a local run would report them:

* a worker process that dies (killed, out of memory, its node lost) is restarted by Ray and
  its task retried, up to ``max_retries`` times; a rerun unit gives the same result;
* an error raised by ``fn`` itself is never retried: the original exception (a
  :class:`~sarob_audit.errors.SarobError` with its one-line message) is raised here;
* anything else Ray reports (a lost connection, retries used up) is one
  :class:`~sarob_audit.backends.executor.BackendError` line.

Ray itself is imported only when an executor is built, so this module imports without it.
"""

from __future__ import annotations

import os
import socket
import sys
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from sarob_audit.backends.executor import BackendError
from sarob_audit.progress import Bar

S = TypeVar("S")
T = TypeVar("T")
R = TypeVar("R")

INSTALL_HINT = 'pip install -e ".[ray]" (or pip install "sarob-audit[ray]")'

#: Shared objects kept in the object store per executor, most recent first.
_SHARED_CACHE_SIZE = 4

#: Seconds to wait for a cluster address to accept a connection before giving up.
_CONNECT_TIMEOUT = 5.0


def import_ray():
    """The ``ray`` module, or a :class:`BackendError` naming the install command."""
    try:
        import ray
    except ImportError:
        raise BackendError(f"the ray backend needs Ray: {INSTALL_HINT}") from None
    return ray


#: In a worker process: the last shared object it read, by object-store id. Units of one map
#: call that land on the same worker reuse it instead of deserializing it again for each task.
_worker_shared: dict[str, Any] = {}


def _shared_in_worker(box: list) -> Any:
    """The shared object behind ``box[0]`` (a reference Ray does not resolve by itself)."""
    ref = box[0]
    if ref is None:
        return None
    key = ref.hex()
    if key not in _worker_shared:
        import ray

        _worker_shared.clear()  # keep one: a long-lived worker must not pile up old policies
        _worker_shared[key] = ray.get(ref)
    return _worker_shared[key]


def _run_unit(fn: Callable[[S, T], R], box: list, unit: T, threads: int) -> R:
    """The body of every task: ``fn(shared, unit)`` on the threads Ray reserved for it.

    Torch would otherwise start one thread per core of the node in every worker, so two
    workers on two cores would each run two threads.
    """
    shared = _shared_in_worker(box)
    if "torch" in sys.modules:
        torch = sys.modules["torch"]
        if torch.get_num_threads() != threads:
            torch.set_num_threads(threads)
    return fn(shared, unit)


class RayExecutor:
    """Runs units of work as Ray tasks and returns their results in the order of the units.

    Args:
        address: the cluster to connect to (``host:port`` of its head, or ``ray://...``).
            Without one, Ray's own rule applies: ``RAY_ADDRESS``, then a cluster started
            with ``ray start`` on this machine, else a new local instance.
        num_cpus: CPUs of the local instance to start (then always a new one); only without
            an address.
        max_retries: how often Ray reruns a task whose worker died.
        cpus_per_task: CPUs Ray reserves for each task (and torch threads it runs on).
        episodes_per_task: attack episodes per task (the episode runner's block); ``None``
            lets the runner choose from :attr:`workers`. No size changes a result.

    If this process is already connected to Ray (``ray.init`` was called before), that
    connection is used and left open by :meth:`close`.
    """

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        max_retries: int = 3,
        cpus_per_task: int = 1,
        episodes_per_task: int | None = None,
    ) -> None:
        if num_cpus is not None and (address or os.environ.get("RAY_ADDRESS")):
            raise BackendError(
                "num_cpus sets the size of a new local Ray instance: leave it out "
                f"when connecting to a cluster ({address or os.environ['RAY_ADDRESS']})"
            )
        if max_retries < 0 or cpus_per_task < 1:
            raise BackendError(
                f"max_retries must be >= 0 and cpus_per_task >= 1 "
                f"(got {max_retries} and {cpus_per_task})"
            )
        if episodes_per_task is not None and episodes_per_task < 1:
            raise BackendError(f"episodes_per_task must be at least 1, got {episodes_per_task}")
        self.episodes_per_task = episodes_per_task
        self._ray = ray = import_ray()
        self._shared: OrderedDict[int, tuple[Any, Any]] = OrderedDict()
        self._threads = cpus_per_task
        self._owns_connection = not ray.is_initialized()
        if self._owns_connection:
            self._connect(address, num_cpus)
        self._task = ray.remote(
            num_cpus=cpus_per_task, max_retries=max_retries, retry_exceptions=False
        )(_run_unit)

    def _connect(self, address: str | None, num_cpus: int | None) -> None:
        ray = self._ray
        target = address or os.environ.get("RAY_ADDRESS") or None
        if target is not None:
            _check_reachable(target)
        # num_cpus: a new local instance of this size, even where a cluster runs on this machine.
        where = (
            {"address": address} if num_cpus is None else {"address": "local", "num_cpus": num_cpus}
        )
        try:
            ray.init(
                **where,
                include_dashboard=False,  # ignored by Ray when it connects to a cluster
                ignore_reinit_error=True,
                log_to_driver=False,
                logging_level="ERROR",
            )
        except (ConnectionError, ValueError, RuntimeError) as err:
            what = f"the Ray cluster at {target}" if target else "a local Ray instance"
            raise BackendError(f"cannot start or reach {what}: {_first_line(err)}") from None

    @property
    def workers(self) -> int:
        """Tasks the cluster runs at once now: its CPUs over ``cpus_per_task`` (at least 1)."""
        cpus = self._ray.cluster_resources().get("CPU", 1)
        return max(1, int(cpus) // self._threads)

    def map(
        self,
        fn: Callable[[S, T], R],
        units: Sequence[T],
        *,
        shared: S = None,
        bar: Bar | None = None,
        sizes: Sequence[int] | None = None,
    ) -> list[R]:
        """``[fn(shared, u) for u in units]``, each unit one Ray task (see :class:`Executor`)."""
        ray = self._ray
        if not units:
            return []
        # The reference travels inside a list, so that Ray hands it to the task unresolved and
        # each worker deserializes the shared object once (see _shared_in_worker).
        box = [self._put_shared(shared)]
        refs = [self._task.remote(fn, box, unit, self._threads) for unit in units]
        index = {ref: i for i, ref in enumerate(refs)}
        out: list[Any] = [None] * len(refs)
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                if pending:  # take every other task that finished meanwhile in the same step
                    more, pending = ray.wait(pending, num_returns=len(pending), timeout=0)
                    done += more
                for ref, result in zip(done, ray.get(done)):
                    i = index[ref]
                    out[i] = result
                    if bar is not None:
                        bar.advance(1 if sizes is None else int(sizes[i]))
        except ray.exceptions.RayTaskError as err:
            raise _task_error(err) from None
        except ray.exceptions.RayError as err:
            raise BackendError(f"the Ray run failed: {_first_line(err)}") from None
        finally:
            for ref in pending:  # a failed or interrupted run leaves no work on the cluster
                ray.cancel(ref, force=False)
        return out

    def send_by_value(self, module: Any) -> None:
        """Send ``module``'s functions and classes to workers by value, not by name.

        For units of work defined where workers cannot import them (a script run as a file, and
        the script modules it imports); an installed package travels by name.
        """
        self._ray.cloudpickle.register_pickle_by_value(module)

    def _put_shared(self, shared: Any) -> Any:
        """The object-store reference of ``shared``, put once per object (by identity)."""
        if shared is None:
            return None
        key = id(shared)
        if key in self._shared:
            self._shared.move_to_end(key)
            return self._shared[key][1]
        # Keep the object itself beside its reference so that its id is not reused meanwhile.
        self._shared[key] = (shared, self._ray.put(shared))
        while len(self._shared) > _SHARED_CACHE_SIZE:
            self._shared.popitem(last=False)
        return self._shared[key][1]

    def close(self) -> None:
        """Release the shared objects; disconnect (and stop a local instance) if this connected."""
        self._shared.clear()
        if self._owns_connection and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns_connection = False

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _task_error(err: Exception) -> BaseException:
    """What a task raised, as it was raised there (a Ray failure when it is not available)."""
    cause = getattr(err, "cause", None)
    if isinstance(cause, BaseException):
        return cause
    return BackendError(f"a Ray task failed: {_first_line(err)}")


def _check_reachable(address: str) -> None:
    """Fail fast on a ``host:port`` nobody listens on (``ray.init`` would retry for minutes)."""
    if "://" in address or address in ("auto", "local"):
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise BackendError(f"Ray address {address!r} is not host:port (for example head:6379)")
    try:
        socket.create_connection((host, int(port)), timeout=_CONNECT_TIMEOUT).close()
    except OSError as err:
        raise BackendError(
            f"no Ray cluster answers at {address} ({err.strerror or err}): start one with "
            "`ray start --head`, or check --ray-address / RAY_ADDRESS"
        ) from None


def _first_line(err: BaseException) -> str:
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return lines[0] if lines else type(err).__name__
