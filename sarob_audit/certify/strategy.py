"""How certificates are computed (the ``--strategy`` choice) and the local strategy's budget.

A module of its own, with no torch import, so that the command line can build its options
without loading the network code.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from sarob_audit.errors import ConfigError

#: Default most cells the local strategy evaluates per state.
DEFAULT_CELL_BUDGET = 200_000


class Strategy(str, Enum):
    """How certificates are computed."""

    AUTO = "auto"
    GLOBAL = "global"
    LOCAL = "local"
    PLAIN = "plain"
    """A policy without an abstraction layer: a certified interval from bounds and an attack
    (what ``auto`` becomes for such a policy; global and local need a grid)."""

    @classmethod
    def parse(cls, value) -> Strategy:
        try:
            return cls(str(getattr(value, "value", value)).lower())
        except ValueError:
            raise ConfigError(
                f"unknown strategy {value!r}: use auto, global or local (plain for policies without a layer)"
            ) from None


@dataclass(frozen=True)
class CertifyOptions:
    """How certificates are computed: one object from the command line, a suite or a call."""

    strategy: Strategy = Strategy.AUTO
    """``auto``, ``global`` or ``local``."""
    cell_budget: int = DEFAULT_CELL_BUDGET
    """Local strategy: most cells evaluated per state before settling for a lower bound."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "strategy", Strategy.parse(self.strategy))
        if int(self.cell_budget) < 1:
            raise ConfigError(f"the cell budget must be at least 1, got {self.cell_budget}")
        object.__setattr__(self, "cell_budget", int(self.cell_budget))
