"""Package names loaded on first use, so that light modules import without torch.

A package lists where each public name lives and takes its module-level ``__getattr__`` and
``__dir__`` from :func:`lazy_exports`::

    __getattr__, __dir__ = lazy_exports(globals(), {"Grid": "sarob_audit.core"})
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(
    namespace: dict, homes: dict[str, str]
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for a package whose names are imported on first use.

    Args:
        namespace: the package's ``globals()``; a loaded name is cached there.
        homes: public name -> the module that defines it under that name.
    """
    package = namespace["__name__"]

    def __getattr__(name: str):
        if name not in homes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(homes[name]), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(namespace.get("__all__", ())))

    return __getattr__, __dir__
