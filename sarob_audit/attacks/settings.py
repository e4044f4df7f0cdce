"""The ``key=value`` settings grammar of attack options and suite entries.

One attack option is a comma-separated list of settings; a value may list several
alternatives separated by ``|``, which sweeps them (the cartesian product when several keys
sweep, first key slowest)::

    --pgd eps=0.01|0.03|0.05,steps=50        three PGD runs
    --rs eps=0.05,steps=10|50                two RS runs
    --random eps=0.1,corners=true

Each attack's settings are a frozen dataclass whose fields carry a parser in their metadata
(:func:`setting`); unknown keys, bad values and non-positive budgets raise
:class:`~sarob_audit.errors.UsageError` naming the option, the key and the fix.

>>> from sarob_audit.attacks.configs import GaussianConfig
>>> [s.label for s in parse_option("gaussian", "sigma=0.02|0.04", GaussianConfig)]
['gaussian sigma=0.02', 'gaussian sigma=0.04']
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

from sarob_audit.errors import UsageError

SWEEP_SEPARATOR = "|"


class SettingError(ValueError):
    """A value that does not parse; its message says what was expected."""


# ------------------------------------------------------------------ value parsers
def budget(text: Any) -> float:
    """A positive finite number (an ``eps``)."""
    x = _number(text)
    if not (math.isfinite(x) and x > 0):
        raise SettingError(f"must be a positive finite number, got {text!r}")
    return x


def non_negative(text: Any) -> float:
    """A finite number ``>= 0`` (a ``sigma``, a regulariser weight)."""
    x = _number(text)
    if not (math.isfinite(x) and x >= 0):
        raise SettingError(f"must be a finite number >= 0, got {text!r}")
    return x


def unit_interval(text: Any) -> float:
    """A number in ``[0, 1]``."""
    x = _number(text)
    if not (0.0 <= x <= 1.0):
        raise SettingError(f"must be a number in [0, 1], got {text!r}")
    return x


def positive_int(text: Any) -> int:
    """An integer ``>= 1``."""
    return _integer(text, 1)


def non_negative_int(text: Any) -> int:
    """An integer ``>= 0``."""
    return _integer(text, 0)


def optional_budget(text: Any) -> float | None:
    """``auto`` (``None``) or a positive finite number."""
    if text is None or (isinstance(text, str) and text.strip().lower() == "auto"):
        return None
    return budget(text)


def boolean(text: Any) -> bool:
    """``true``/``false`` (also ``1``/``0``, ``yes``/``no``)."""
    if isinstance(text, bool):
        return text
    value = str(text).strip().lower()
    if value in ("true", "1", "yes", "on"):
        return True
    if value in ("false", "0", "no", "off"):
        return False
    raise SettingError(f"must be true or false, got {text!r}")


def choice(enum_cls: type[Enum]) -> Callable[[Any], Enum]:
    """A parser accepting the values of ``enum_cls``."""

    def parse(text: Any) -> Enum:
        try:
            return enum_cls(str(text).strip().lower())
        except ValueError:
            names = ", ".join(m.value for m in enum_cls)
            raise SettingError(f"must be one of {names}, got {text!r}") from None

    return parse


def _number(text: Any) -> float:
    if isinstance(text, bool):
        raise SettingError(f"must be a number, got {text!r}")
    try:
        return float(text)
    except (TypeError, ValueError):
        raise SettingError(f"must be a number, got {text!r}") from None


def _integer(text: Any, minimum: int) -> int:
    if isinstance(text, bool):
        raise SettingError(f"must be an integer >= {minimum}, got {text!r}")
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise SettingError(f"must be an integer >= {minimum}, got {text!r}") from None
    if not (math.isfinite(value) and value == int(value) and value >= minimum):
        raise SettingError(f"must be an integer >= {minimum}, got {text!r}")
    return int(value)


def setting(default: Any = dataclasses.MISSING, *, parse: Callable[[Any], Any], help: str):
    """A settings field: its default, the parser of its text, and one line of help."""
    return dataclasses.field(default=default, metadata={"parse": parse, "help": help})


# ------------------------------------------------------------------ specs
@dataclass(frozen=True)
class AttackSpec:
    """One attack at one setting, as requested."""

    kind: Any
    """The :class:`~sarob_audit.attacks.interface.AttackKind`."""
    config: Any
    """Its settings dataclass (e.g. :class:`~sarob_audit.attacks.configs.PGDConfig`)."""
    given: tuple[str, ...] = ()
    """The keys the user wrote, in order (the label shows these)."""

    @property
    def settings(self) -> dict[str, Any]:
        """Every setting, defaults included, JSON-ready."""
        out = {}
        for f in dataclasses.fields(self.config):
            value = getattr(self.config, f.name)
            out[f.name] = value.value if isinstance(value, Enum) else value
        return out

    @property
    def budget(self) -> float:
        """The size of the attack: ``eps`` (or ``sigma`` for Gaussian noise)."""
        return float(getattr(self.config, self.kind.budget_key))

    @property
    def label(self) -> str:
        """Readable name such as ``pgd eps=0.05 steps=50``."""
        keys = [self.kind.budget_key] + [k for k in self.given if k != self.kind.budget_key]
        parts = [f"{k}={_show(self.settings[k])}" for k in keys]
        return " ".join([self.kind.value, *parts])

    @property
    def seed_offset(self) -> int:
        """A stable number derived from the kind and every setting: the attack's own RNG stream."""
        text = self.kind.value + repr(sorted(self.settings.items()))
        return zlib.crc32(text.encode())


def _show(value: Any) -> str:
    if isinstance(value, Enum):
        return str(value.value)
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    return "auto" if value is None else str(value)


def describe_settings(config_cls) -> str:
    """``key: help`` lines of a settings dataclass, for --help and the docs."""
    return "; ".join(
        f"{f.name}" + ("" if f.default is dataclasses.MISSING else f"={_show(f.default)}")
        for f in dataclasses.fields(config_cls)
    )


def split_option(option: str, text: str) -> list[tuple[str, list[str]]]:
    """``"eps=0.1|0.2,steps=5"`` -> ``[("eps", ["0.1", "0.2"]), ("steps", ["5"])]``."""
    pairs: list[tuple[str, list[str]]] = []
    seen: set[str] = set()
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        if "=" not in item:
            raise UsageError(f"{option}: expected key=value, got {item!r} (e.g. {option} eps=0.05)")
        key, _, value = item.partition("=")
        key = key.strip().lower().replace("-", "_")
        if key in seen:
            raise UsageError(f"{option}: setting {key!r} is given twice")
        seen.add(key)
        values = [v.strip() for v in value.split(SWEEP_SEPARATOR)]
        if any(not v for v in values):
            raise UsageError(f"{option}: {key} has an empty value in {value!r}")
        pairs.append((key, values))
    return pairs


def build_specs(
    kind, option: str, pairs: list[tuple[str, list[Any]]], config_cls
) -> list[AttackSpec]:
    """Validate ``(key, values)`` pairs against ``config_cls`` and expand the sweep."""
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    parsed: list[tuple[str, list[Any]]] = []
    for key, values in pairs:
        if key not in fields:
            near = difflib.get_close_matches(key, fields, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise UsageError(f"{option}: unknown setting {key!r}{hint}; known: {', '.join(fields)}")
        parse = fields[key].metadata["parse"]
        try:
            parsed.append((key, [parse(v) for v in values]))
        except SettingError as exc:
            raise UsageError(f"{option}: {key} {exc}") from None
    missing = [
        name
        for name, f in fields.items()
        if f.default is dataclasses.MISSING and name not in dict(parsed)
    ]
    if missing:
        raise UsageError(f"{option} needs {missing[0]}=VALUE (e.g. {option} {missing[0]}=0.05)")
    keys = [k for k, _ in parsed]
    specs = []
    for combo in itertools.product(*[v for _, v in parsed]):
        specs.append(AttackSpec(kind, config_cls(**dict(zip(keys, combo))), tuple(keys)))
    return specs


def parse_option(kind, text: str, config_cls) -> list[AttackSpec]:
    """Specs of one command-line option's text (a sweep gives several)."""
    from sarob_audit.attacks.kinds import AttackKind

    kind = AttackKind(kind)
    return build_specs(kind, kind.option, split_option(kind.option, text or ""), config_cls)
