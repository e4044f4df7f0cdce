"""JSON conversion, atomic file writes and library versions shared by every output of the tool.

JSON has no infinity, and certificates are often ``+inf`` (every cell has the same action), so
documents write ``+inf`` as the string ``"inf"`` and NaN as ``null``; :func:`from_json_number`
reads them back.

>>> to_jsonable({"r": float("inf"), "x": [1.5, float("nan")]})
{'r': 'inf', 'x': [1.5, None]}
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import math
import os
import platform
import tempfile
import types
import typing
from collections.abc import Iterator
from dataclasses import is_dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Union

import numpy as np

from sarob_audit.errors import ConfigError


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
        own = getattr(obj, "to_document", None)
        return to_jsonable(own()) if own else encode(obj)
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


def encode(record) -> dict:
    """A dataclass as a JSON object, one key per field in declaration order (read back by
    :func:`decode`); a nested record with its own ``to_document`` is written by it.

    >>> @dataclasses.dataclass
    ... class Row:
    ...     state: np.ndarray
    ...     radius: float
    >>> encode(Row(np.array([0.5, 1.0]), float("inf")))
    {'state': [0.5, 1.0], 'radius': 'inf'}
    """
    return {f.name: to_jsonable(getattr(record, f.name)) for f in dataclasses.fields(record)}


def from_json_number(value) -> float:
    """Inverse of :func:`to_jsonable` for one number (``"inf"`` -> inf, ``None`` -> NaN)."""
    return float("nan") if value is None else float(value)


def check_schema(doc, schema: str, version: int, what: str, fix: str) -> dict:
    """``doc`` if it is a JSON object with this ``schema`` and ``version``, else :class:`ConfigError`.

    The one check every document reader uses (certify, attack and report results); ``what``
    names the document and ``fix`` says how to produce a good one.

    >>> check_schema({"schema": "s", "schema_version": 1}, "s", 1, "certify", "fix")["schema"]
    's'
    """
    if not isinstance(doc, dict):
        raise ConfigError(f"the {what} document is not a JSON object: {fix}")
    got = doc.get("schema"), doc.get("schema_version")
    if got != (schema, version):
        raise ConfigError(
            f"the {what} document has schema {got[0]!r} version {got[1]!r}, expected "
            f"{schema!r} version {version}: {fix}"
        )
    return doc


def decode_document(doc, schema: str, version: int, what: str, fix: str, decode):
    """``decode(doc)`` after :func:`check_schema`; a missing or malformed field becomes one
    :class:`ConfigError` line instead of a traceback."""
    check_schema(doc, schema, version, what, fix)
    try:
        return decode(doc)
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(
            f"the {what} document is incomplete or malformed ({type(exc).__name__}: {exc}): {fix}"
        ) from None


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


# ----------------------------------------------------- typed decoding of JSON data
def _float(value, where: str) -> float:
    if value is None:
        return float("nan")
    if isinstance(value, str) and value in ("inf", "-inf"):
        return float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"results field {where} should be a number, got {value!r}")
    return float(value)


def _array(value, where: str) -> np.ndarray:
    def conv(v):
        if isinstance(v, list):
            return [conv(u) for u in v]
        return _float(v, where)

    arr = np.asarray(conv(value), dtype=np.float64)
    if arr.size and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)) and _all_ints(value):
        return arr.astype(np.int64)
    return arr


def _all_ints(value) -> bool:
    if isinstance(value, list):
        return all(_all_ints(v) for v in value)
    return isinstance(value, int) and not isinstance(value, bool)


#: Scalar types: how to recognise a JSON value of each, and its name in errors.
_SCALARS = {
    bool: (lambda v: isinstance(v, bool), "true or false"),
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    str: (lambda v: isinstance(v, str), "text"),
}


def decode(tp, value, where: str):
    """Build a value of type ``tp`` (a frozen dataclass tree) from JSON data.

    ``where`` names the value in errors (``results.maps.slices[0]``); a mismatch raises
    :class:`~sarob_audit.errors.ConfigError` naming the field.
    """
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return _decode_union(typing.get_args(tp), value, where)
    if dataclasses.is_dataclass(tp):
        return _decode_record(tp, value, where)
    if origin is tuple:
        return _decode_tuple(typing.get_args(tp), value, where)
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"results field {where} should be an object")
        args = typing.get_args(tp)
        if args and args[1] is float:
            return {k: _float(v, f"{where}.{k}") for k, v in value.items()}
        if args and args[1] is str:
            return {k: str(v) for k, v in value.items()}
        return dict(value)
    if tp is np.ndarray:
        if not isinstance(value, list):
            raise ConfigError(f"results field {where} should be a list of numbers")
        return _array(value, where)
    if tp is float:
        return _float(value, where)
    if tp in _SCALARS:
        ok, what = _SCALARS[tp]
        if not ok(value):
            raise ConfigError(f"results field {where} should be {what}, got {value!r}")
        return value
    if tp is Any:
        return value
    raise TypeError(f"cannot decode type {tp!r}")  # a programming error, not a user error


def _decode_union(args, value, where: str):
    if value is None and type(None) in args:
        return None
    options = [a for a in args if a is not type(None)]
    if len(options) == 1:
        return decode(options[0], value, where)
    # Action: an int, or a list of floats.
    want = tuple if isinstance(value, list) else int
    for a in options:
        if (typing.get_origin(a) or a) is want:
            return decode(a, value, where)
    raise ConfigError(f"results field {where} has an unexpected value {value!r}")


def _decode_record(tp, value, where: str):
    if not isinstance(value, dict):
        raise ConfigError(f"results field {where} should be an object, got {type(value).__name__}")
    hints = typing.get_type_hints(tp)
    kwargs = {}
    for f in dataclasses.fields(tp):
        if f.name in value:
            kwargs[f.name] = decode(hints[f.name], value[f.name], f"{where}.{f.name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"results field {where}.{f.name} is missing")
    return tp(**kwargs)


def _decode_tuple(args, value, where: str) -> tuple:
    if not isinstance(value, list):
        raise ConfigError(f"results field {where} should be a list, got {value!r}")
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(decode(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
    if len(args) != len(value):
        raise ConfigError(f"results field {where} should have {len(args)} entries")
    return tuple(decode(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
