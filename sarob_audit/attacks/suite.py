"""Declarative attack suites: TOML files listing attacks to run together.

A suite names its environment, optional run defaults, and one ``[[attack]]`` table per attack
family; a list value sweeps that setting, exactly as ``|`` does on the command line::

    [suite]
    name = "table1-mountaincar"
    description = "Table I of the SaRob paper, Mountain Car"
    env_id = "MountainCar-v0"     # optional: refuse models of other environments
    episodes = 20                 # optional run defaults (the command line wins)
    seed = 0
    norm = "inf"
    weights = "range"             # or a list of numbers; omit for unit weights

    [[attack]]
    kind = "gaussian"
    sigma = [0.02, 0.04, 0.06]

    [[attack]]
    kind = "pgd"
    eps = [0.01, 0.03, 0.05]
    steps = 50

Every problem (unreadable TOML, unknown key, unknown attack, bad value) raises
:class:`~sarob_audit.errors.ConfigError` naming the file and the entry.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from sarob_audit.attacks import catalog
from sarob_audit.attacks.interface import AttackKind
from sarob_audit.attacks.settings import AttackSpec
from sarob_audit.core.threat import Norm, Weights
from sarob_audit.errors import ConfigError, SarobError

SUITE_KEYS = ("name", "description", "env_id", "episodes", "seed", "norm", "weights")


@dataclass(frozen=True)
class Suite:
    """A parsed, validated attack suite."""

    path: Path
    """The file it was read from."""
    name: str
    """Short name (defaults to the file stem)."""
    description: str
    """What the suite reproduces."""
    env_id: str | None
    """Environment the suite is meant for (``None``: any)."""
    episodes: int | None
    """Default episodes per row."""
    seed: int | None
    """Default first episode seed."""
    norm: Norm | None
    """Default norm."""
    weights: Weights | None
    """Default norm weights (``"range"`` or numbers in the file), parsed; ``None`` if not given."""
    specs: tuple[AttackSpec, ...]
    """The attacks, sweeps expanded, in file order."""

    def check_model(self, env_id: str | None) -> None:
        """Refuse a model of another environment than the suite's."""
        if self.env_id and env_id and env_id != self.env_id:
            raise ConfigError(
                f"suite {self.path.name} is for {self.env_id} but the model is for {env_id}: "
                "pick the suite of the model's environment"
            )


def load_suite(path: str | Path) -> Suite:
    """Read and validate a suite file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"suite file not found: {path}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path.name} is not valid TOML: {str(exc).splitlines()[0]}") from None
    unknown = sorted(set(data) - {"suite", "attack"})
    if unknown:
        raise ConfigError(
            f"{path.name}: unknown top-level table {unknown[0]!r} (expected [suite] and [[attack]])"
        )
    head = data.get("suite", {})
    if not isinstance(head, dict):
        raise ConfigError(f"{path.name}: [suite] must be a table")
    bad = sorted(set(head) - set(SUITE_KEYS))
    if bad:
        raise ConfigError(
            f"{path.name}: unknown [suite] key {bad[0]!r}; known: {', '.join(SUITE_KEYS)}"
        )
    entries = data.get("attack", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path.name}: no [[attack]] entries")
    specs: list[AttackSpec] = []
    for i, entry in enumerate(entries, 1):
        specs.extend(_entry_specs(path, i, entry))
    return Suite(
        path=path,
        name=str(head.get("name", path.stem)),
        description=str(head.get("description", "")),
        env_id=_optional(path, head, "env_id", str),
        episodes=_optional_int(path, head, "episodes", 1),
        seed=_optional_int(path, head, "seed", 0),
        norm=_norm(path, head),
        weights=_weights(path, head),
        specs=tuple(specs),
    )


def _entry_specs(path: Path, i: int, entry: Any) -> list[AttackSpec]:
    where = f"{path.name} [[attack]] #{i}"
    if not isinstance(entry, dict) or "kind" not in entry:
        raise ConfigError(
            f'{where}: needs kind = "..." (one of {", ".join(k.value for k in AttackKind)})'
        )
    entry = dict(entry)
    kind_text = str(entry.pop("kind")).strip().lower()
    try:
        kind = AttackKind(kind_text)
    except ValueError:
        raise ConfigError(
            f"{where}: unknown attack {kind_text!r}; known: {', '.join(k.value for k in AttackKind)}"
        ) from None
    try:
        return catalog.specs_from_mapping(kind, entry, f"{where} ({kind.value})")
    except SarobError as exc:
        raise ConfigError(str(exc)) from None


def _optional(path: Path, head: dict, key: str, typ):
    if key not in head:
        return None
    if not isinstance(head[key], typ):
        raise ConfigError(f"{path.name}: [suite] {key} must be a {typ.__name__}, got {head[key]!r}")
    return head[key]


def _optional_int(path: Path, head: dict, key: str, minimum: int) -> int | None:
    value = head.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(
            f"{path.name}: [suite] {key} must be an integer >= {minimum}, got {value!r}"
        )
    return value


def _norm(path: Path, head: dict) -> Norm | None:
    if "norm" not in head:
        return None
    try:
        return Norm.parse(head["norm"])
    except SarobError as exc:
        raise ConfigError(f"{path.name}: [suite] {exc}") from None


def _weights(path: Path, head: dict) -> Weights | None:
    if "weights" not in head:
        return None
    try:
        return Weights.parse(head["weights"])
    except SarobError as exc:
        raise ConfigError(f"{path.name}: [suite] {exc}") from None
