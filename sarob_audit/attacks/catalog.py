"""Every attack, declared once: its kind, settings class, builder, summary and command-line help.

Adding an attack means a settings class in :mod:`.configs`, a module with ``build(config, ctx,
label) -> Attack``, a member of :class:`~sarob_audit.attacks.kinds.AttackKind` and one
:class:`AttackDecl` in :data:`CATALOG`. The registry (:data:`REGISTRY`), the ``attack``
command's options, the suite loader and the sanity baselines (:attr:`AttackDecl.gradient`) are
all derived from it. The module imports no torch: a builder is named as ``"module:function"``
and imported when an attack is first built, so ``attack --help`` stays quick.

>>> [d.kind.value for d in CATALOG] == [k.value for k in AttackKind]
True
>>> REGISTRY[AttackKind.PGD].gradient, REGISTRY[AttackKind.CELL].gradient
(True, False)
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sarob_audit.attacks import configs
from sarob_audit.attacks.kinds import AttackKind
from sarob_audit.attacks.settings import AttackSpec, build_specs, parse_option

if TYPE_CHECKING:
    from sarob_audit.attacks.interface import Attack, AttackContext


@dataclass(frozen=True)
class AttackDecl:
    """One attack as the rest of the tool sees it."""

    kind: AttackKind
    """Its kind; the value is also its command-line option (``--<value>``) and suite table."""
    settings: type
    """Its frozen settings dataclass (fields made with :func:`~.settings.setting`)."""
    builder: str
    """``"module:function"`` of ``build(config, ctx, label) -> Attack``, imported on first use."""
    summary: str
    """One line for the docs."""
    gradient: bool
    """Whether it follows input gradients (BPDA through the floor; gets a random baseline)."""
    example: str
    """Settings shown as the option's example, e.g. ``eps=0.05,steps=50``."""
    help: str
    """What the command-line option does, in a few words."""

    @property
    def param(self) -> str:
        """The name of its parameter in the ``attack`` command (``rs-mad`` -> ``rs_mad``)."""
        return self.kind.value.replace("-", "_")

    def load_builder(self) -> Callable[[Any, AttackContext, str], Attack]:
        """Import and return the builder function."""
        module, _, name = self.builder.partition(":")
        return getattr(importlib.import_module(module), name)


#: Every attack, in the order of the command's options and of the rows they add.
CATALOG: tuple[AttackDecl, ...] = (
    AttackDecl(
        AttackKind.GAUSSIAN,
        configs.GaussianConfig,
        "sarob_audit.attacks.gaussian:build",
        summary="i.i.d. Gaussian noise per step",
        gradient=False,
        example="sigma=0.02|0.04",
        help="Gaussian noise; sigma in units of the weights",
    ),
    AttackDecl(
        AttackKind.RANDOM,
        configs.RandomConfig,
        "sarob_audit.attacks.uniform:build",
        summary="uniform noise in the eps-ball (or corners)",
        gradient=False,
        example="eps=0.05,corners=true",
        help="Uniform noise in the eps-ball",
    ),
    AttackDecl(
        AttackKind.PGD,
        configs.PGDConfig,
        "sarob_audit.attacks.pgd:build",
        summary="projected gradient ascent away from the clean action",
        gradient=True,
        example="eps=0.05,steps=50,restarts=1",
        help="PGD away from the clean action (BPDA)",
    ),
    AttackDecl(
        AttackKind.MAD,
        configs.MADConfig,
        "sarob_audit.attacks.mad:build",
        summary="maximal action deviation (continuous only)",
        gradient=True,
        example="eps=0.05,steps=10",
        help="Maximal action deviation, continuous only (BPDA)",
    ),
    AttackDecl(
        AttackKind.CRITIC,
        configs.CriticConfig,
        "sarob_audit.attacks.critic:build",
        summary="minimise the checkpoint's critic",
        gradient=True,
        example="eps=0.05",
        help="Minimise the checkpoint's critic (BPDA)",
    ),
    AttackDecl(
        AttackKind.RS,
        configs.RSConfig,
        "sarob_audit.attacks.rs:build",
        summary="minimise a learned Robust Sarsa critic",
        gradient=True,
        example="eps=0.05,steps=50",
        help="Minimise a learned Robust Sarsa critic (BPDA; cached)",
    ),
    AttackDecl(
        AttackKind.RS_MAD,
        configs.RSMADConfig,
        "sarob_audit.attacks.rs_mad:build",
        summary="RS critic value traded against MAD",
        gradient=True,
        example="eps=0.05,ratio=0.1",
        help="RS value traded against MAD, continuous only",
    ),
    AttackDecl(
        AttackKind.CELL,
        configs.CellConfig,
        "sarob_audit.attacks.cell:build",
        summary="exact enumeration of the reachable cells",
        gradient=False,
        example="eps=0.05,by=q",
        help="Exact enumeration of the cells the eps-ball meets",
    ),
)

#: Kind -> its declaration.
REGISTRY: dict[AttackKind, AttackDecl] = {d.kind: d for d in CATALOG}


def is_gradient(kind: AttackKind) -> bool:
    """Whether attacks of ``kind`` follow input gradients."""
    return REGISTRY[AttackKind(kind)].gradient


def parse(kind: AttackKind | str, text: str) -> list[AttackSpec]:
    """Specs from one option's ``key=value`` text (``kind`` e.g. ``"pgd"``).

    >>> [s.label for s in parse("pgd", "eps=0.01|0.03,steps=5")]
    ['pgd eps=0.01 steps=5', 'pgd eps=0.03 steps=5']
    """
    kind = AttackKind(kind)
    return parse_option(kind, text, REGISTRY[kind].settings)


def specs_from_mapping(kind: AttackKind, values: dict[str, Any], where: str) -> list[AttackSpec]:
    """Specs from a suite entry's table (lists sweep), errors prefixed with ``where``."""
    pairs = []
    for key, value in values.items():
        items = value if isinstance(value, list) else [value]
        pairs.append((str(key).lower().replace("-", "_"), list(items)))
    return build_specs(kind, where, pairs, REGISTRY[kind].settings)


def build(spec: AttackSpec, ctx: AttackContext) -> Attack:
    """The attack of ``spec``, ready to perturb (RS critics are trained or loaded here)."""
    return REGISTRY[spec.kind].load_builder()(spec.config, ctx, spec.label)
