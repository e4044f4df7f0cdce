"""The attack kinds, in a module of their own (no torch import) for the command line and gates."""

from __future__ import annotations

from enum import Enum


class AttackKind(str, Enum):
    """The attacks the tool runs; each value is also its command-line option (``--<value>``)."""

    GAUSSIAN = "gaussian"
    RANDOM = "random"
    PGD = "pgd"
    MAD = "mad"
    CRITIC = "critic"
    RS = "rs"
    RS_MAD = "rs-mad"
    CELL = "cell"

    @property
    def option(self) -> str:
        """The command-line option that requests it, e.g. ``--rs-mad``."""
        return f"--{self.value}"

    @property
    def budget_key(self) -> str:
        """The setting that sizes the attack: ``sigma`` for Gaussian noise, else ``eps``."""
        return "sigma" if self is AttackKind.GAUSSIAN else "eps"
