"""JSON conversion, atomic file writes and library versions shared by every output of the tool.

JSON has no infinity, and certificates are often ``+inf`` (every cell has the same action), so
documents write ``+inf`` as the string ``"inf"`` and NaN as ``null``; :func:`from_json_number`
reads them back.

>>> to_jsonable({"r": float("inf"), "x": [1.5, float("nan")]})
{'r': 'inf', 'x': [1.5, None]}
"""

from __future__ import annotations

import contextlib
import enum
import json
import math
import os
import platform
import tempfile
from collections.abc import Iterator
from dataclasses import asdict, is_dataclass
from importlib import metadata
from pathlib import Path

import numpy as np


def to_jsonable(obj):
    """Recursively convert numpy values, enums, paths and dataclasses to plain JSON values."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, enum.Enum):
        return to_jsonable(obj.value)
    if isinstance(obj, Path):
        return str(obj)
    if is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(asdict(obj))
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        if math.isnan(x):
            return None
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    return obj


def from_json_number(value) -> float:
    """Inverse of :func:`to_jsonable` for one number (``"inf"`` -> inf, ``None`` -> NaN)."""
    if value is None:
        return float("nan")
    if isinstance(value, str):
        return float(value)
    return float(value)


def dumps(doc, *, indent: int | None = 2) -> str:
    """Serialise a document (strict JSON: no NaN or Infinity literals)."""
    return json.dumps(to_jsonable(doc), indent=indent, allow_nan=False, sort_keys=False)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path in ``path``'s folder; on success it is renamed over ``path``.

    Readers see the old file or the complete new one, never a half-written file; on an error
    the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


#: Libraries whose versions provenance records and model cards list.
LIBRARIES = ("sarob-audit", "torch", "numpy", "scipy", "gymnasium", "matplotlib", "jinja2")


def library_versions(names: tuple[str, ...] = LIBRARIES) -> dict[str, str]:
    """Versions of Python and of the libraries that computed a result."""
    out = {"python": platform.python_version()}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
