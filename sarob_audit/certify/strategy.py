"""How certificates are computed (the ``--strategy`` choice) and the local strategy's budget.

A module of its own, with no torch import, so that the command line can build its options
without loading the network code.
"""

from __future__ import annotations

from enum import Enum

from sarob_audit.errors import ConfigError

#: Default most cells the local strategy evaluates per state.
DEFAULT_CELL_BUDGET = 200_000


class Strategy(str, Enum):
    """How certificates are computed."""

    AUTO = "auto"
    GLOBAL = "global"
    LOCAL = "local"

    @classmethod
    def parse(cls, value) -> Strategy:
        try:
            return cls(str(getattr(value, "value", value)).lower())
        except ValueError:
            raise ConfigError(f"unknown strategy {value!r}: use auto, global or local") from None
