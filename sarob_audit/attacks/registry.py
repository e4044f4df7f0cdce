"""Every attack kind mapped to its settings class and builder (exhaustive by construction).

>>> sorted(k.value for k in REGISTRY) == sorted(k.value for k in AttackKind)
True
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sarob_audit.attacks import cell, critic, gaussian, mad, pgd, rs, rs_mad, uniform
from sarob_audit.attacks.configs import CONFIGS
from sarob_audit.attacks.interface import Attack, AttackContext, AttackKind
from sarob_audit.attacks.settings import AttackSpec, build_specs, parse_option, split_option


@dataclass(frozen=True)
class Entry:
    """How one attack kind is configured and built."""

    config: type
    """Its frozen settings dataclass."""
    build: Callable[[Any, AttackContext, str], Attack]
    """``build(config, ctx, label) -> Attack``."""
    summary: str
    """One line for --help and the docs."""


#: Kind -> (builder, one-line summary); the settings class comes from :data:`CONFIGS`.
_BUILDERS: dict[AttackKind, tuple[Callable[[Any, AttackContext, str], Attack], str]] = {
    AttackKind.GAUSSIAN: (gaussian.build, "i.i.d. Gaussian noise per step"),
    AttackKind.RANDOM: (uniform.build, "uniform noise in the eps-ball (or corners)"),
    AttackKind.PGD: (pgd.build, "projected gradient ascent away from the clean action"),
    AttackKind.MAD: (mad.build, "maximal action deviation (continuous only)"),
    AttackKind.CRITIC: (critic.build, "minimise the checkpoint's critic"),
    AttackKind.RS: (rs.build, "minimise a learned Robust Sarsa critic"),
    AttackKind.RS_MAD: (rs_mad.build, "RS critic value traded against MAD"),
    AttackKind.CELL: (cell.build, "exact enumeration of the reachable cells"),
}

assert set(_BUILDERS) == set(AttackKind), "every attack kind needs a builder"

REGISTRY: dict[AttackKind, Entry] = {
    kind: Entry(CONFIGS[kind], build, summary) for kind, (build, summary) in _BUILDERS.items()
}


def parse(kind: AttackKind | str, text: str) -> list[AttackSpec]:
    """Specs from one option's ``key=value`` text (``kind`` e.g. ``"pgd"``)."""
    kind = AttackKind(kind)
    return parse_option(kind, text, REGISTRY[kind].config)


def specs_from_mapping(kind: AttackKind, values: dict[str, Any], where: str) -> list[AttackSpec]:
    """Specs from a suite entry's table (lists sweep), errors prefixed with ``where``."""
    pairs = []
    for key, value in values.items():
        items = value if isinstance(value, list) else [value]
        pairs.append((str(key).lower().replace("-", "_"), list(items)))
    return build_specs(kind, where, pairs, REGISTRY[kind].config)


def build(spec: AttackSpec, ctx: AttackContext) -> Attack:
    """The attack of ``spec``, ready to perturb (RS critics are trained or loaded here)."""
    return REGISTRY[spec.kind].build(spec.config, ctx, spec.label)


__all__ = ["REGISTRY", "Entry", "build", "parse", "specs_from_mapping", "split_option"]
