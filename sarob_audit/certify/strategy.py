"""How certificates are computed (the ``--strategy`` choice) and the per-state search budgets.

A module of its own, with no torch import, so that the command line can build its options
without loading the network code.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from sarob_audit.errors import ConfigError

#: Default most cells the local and bab strategies evaluate per state.
DEFAULT_CELL_BUDGET = 200_000
#: Default most boxes of cells the bab strategy bounds per state.
DEFAULT_BOX_BUDGET = 50_000
#: Default most wall-clock seconds the bab strategy spends on one state: keeps a few hundred
#: states of an 11-D, 256x256 policy within minutes; a state it stops gets a certified interval.
DEFAULT_SECONDS_BUDGET = 0.5


class Strategy(str, Enum):
    """How certificates are computed."""

    AUTO = "auto"
    GLOBAL = "global"
    LOCAL = "local"
    BAB = "bab"
    """Branch and bound over boxes of cells with sound bounds (what ``auto`` picks for a grid
    too large to sweep): exact where it finishes, a certified interval where a budget stops it."""
    PLAIN = "plain"
    """A policy without an abstraction layer: a certified interval from bounds and an attack
    (what ``auto`` becomes for such a policy; global and local need a grid)."""

    @classmethod
    def parse(cls, value) -> Strategy:
        try:
            return cls(str(getattr(value, "value", value)).lower())
        except ValueError:
            raise ConfigError(
                f"unknown strategy {value!r}: use auto, global, local or bab (plain for policies without a layer)"
            ) from None


@dataclass(frozen=True)
class CertifyOptions:
    """How certificates are computed: one object from the command line, a suite or a call."""

    strategy: Strategy = Strategy.AUTO
    """``auto``, ``global``, ``local``, ``bab`` or ``plain``."""
    cell_budget: int = DEFAULT_CELL_BUDGET
    """Local and bab strategies: most cells evaluated per state before settling for a lower
    bound (local) or a certified interval (bab)."""
    box_budget: int = DEFAULT_BOX_BUDGET
    """Bab strategy: most boxes of cells bounded per state."""
    seconds_budget: float = DEFAULT_SECONDS_BUDGET
    """Bab strategy: most wall-clock seconds per state (checked between rounds of boxes). The
    only budget that depends on the machine: where it stops a search, another run may stop
    elsewhere."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "strategy", Strategy.parse(self.strategy))
        for name in ("cell_budget", "box_budget"):
            value = getattr(self, name)
            label = name.replace("_", " ")
            if not _whole(value):
                raise ConfigError(f"the {label} must be a whole number, got {value!r}")
            if int(value) < 1:
                raise ConfigError(f"the {label} must be at least 1, got {value}")
            object.__setattr__(self, name, int(value))
        try:
            seconds = float(self.seconds_budget)
        except (TypeError, ValueError):
            seconds = float("nan")
        if not seconds > 0:
            raise ConfigError(
                f"the seconds budget must be a positive number of seconds, got {self.seconds_budget!r}"
            )
        object.__setattr__(self, "seconds_budget", seconds)


def _whole(value) -> bool:
    """Whether ``value`` is an integer (a float with no fraction counts; a bool does not)."""
    if isinstance(value, bool):
        return False
    try:
        return float(value) == int(value)
    except (TypeError, ValueError, OverflowError):
        return False
