"""The backend options of the study scripts, declared once: ``--backend``, ``--ray-address``,
``--episodes-per-task``.

A script built on :mod:`argparse` adopts them with two calls, one where it builds its parser
and one where it opens the executor its work goes through::

    from sarob_audit.backends.options import add_backend_options, open_backend

    add_backend_options(parser)
    ...
    with open_backend(args) as executor:   # inside the script's SarobError handling
        run_attacks(policy, specs, executor=executor)

The checks and messages are the command line's: ``--ray-address`` needs ``--backend ray``, and
without the ``ray`` extra ``--backend ray`` is one :class:`BackendError` line that names the
install command. ``RAY_ADDRESS`` is read as Ray reads it (see
:class:`~sarob_audit.backends.ray.RayExecutor`).

>>> import argparse
>>> parser = argparse.ArgumentParser()
>>> add_backend_options(parser)
>>> args = parser.parse_args([])
>>> (args.backend, args.ray_address, args.episodes_per_task)
(<Backend.LOCAL: 'local'>, None, None)
>>> type(open_backend(args)).__name__
'LocalExecutor'
"""

from __future__ import annotations

import argparse
import sys
from types import ModuleType

from sarob_audit.backends.executor import Backend, Executor, executor_for
from sarob_audit.errors import UsageError


def add_backend_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--backend``, ``--ray-address`` and ``--episodes-per-task`` to ``parser``."""
    group = parser.add_argument_group("where the work runs")
    group.add_argument(
        "--backend",
        type=Backend,
        choices=list(Backend),
        default=Backend.LOCAL,
        metavar="{" + ",".join(b.value for b in Backend) + "}",
        help="local (this process, the default) or ray (Ray tasks; the ray extra)",
    )
    group.add_argument(
        "--ray-address",
        default=None,
        metavar="HOST:PORT",
        help="Ray cluster for --backend ray (default: RAY_ADDRESS, else a new local instance)",
    )
    group.add_argument(
        "--episodes-per-task",
        type=int,
        default=None,
        metavar="N",
        help="attack episodes per Ray task (default: chosen from the workers; never changes "
        "a result)",
    )


def open_backend(args: argparse.Namespace, *, send: tuple[ModuleType, ...] = ()) -> Executor:
    """The executor the options ask for (use it in a ``with`` block: it disconnects at the end).

    ``send``: modules whose functions are units of work but which workers cannot import by
    name (a script, and the script modules it imports); on Ray they travel by value.
    """
    backend = Backend(args.backend)
    ray_only = {"--ray-address": args.ray_address, "--episodes-per-task": args.episodes_per_task}
    for option, value in ray_only.items():
        if value is not None and backend is not Backend.RAY:
            raise UsageError(f"{option} needs --backend ray")
    if args.episodes_per_task is not None and args.episodes_per_task < 1:
        raise UsageError(f"--episodes-per-task must be at least 1, got {args.episodes_per_task}")
    executor = executor_for(
        backend, address=args.ray_address, episodes_per_task=args.episodes_per_task
    )
    for module in send:
        if module.__name__ != "__main__" and module.__name__ in sys.modules:
            getattr(executor, "send_by_value", lambda _: None)(module)
    return executor
