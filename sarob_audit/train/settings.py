"""The training settings that import without torch: the algorithm names and the robust term's
configuration, so that ``sarob-audit train --help`` is quick.

>>> RobustConfig(k=0.8, target_radius=0.04, ramp_start=0.25, ramp_end=0.5).radius_at(0.375)
0.02
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from sarob_audit.certify.norms import Norm
from sarob_audit.errors import ConfigError


class Algorithm(str, Enum):
    """Training algorithms."""

    DQN = "dqn"
    PPO = "ppo"
    DDPG = "ddpg"
    SAC = "sac"


@dataclass(frozen=True)
class RobustConfig:
    """How strongly and towards what the certificate-guided term pushes."""

    k: float = 1.0
    """Weight of the nominal loss in ``k * L_nominal + (1 - k) * L_robust``; 1.0 is nominal."""
    target_radius: float = 0.01
    """Cells closer than this to a batch state (in the weighted norm) should share its action."""
    margin: float = 0.1
    """Discrete: the Q/logit gap by which a neighbour cell should prefer the state's action."""
    norm: Norm = Norm.INF
    """The norm certificates, and hence the target radius, are measured in."""
    weights: tuple[float, ...] | str | None = None
    """Norm weights as for :func:`sarob_audit.certify.certify`: None, "range" or numbers."""
    cells_per_state: int = 2
    """At most this many nearest differing cells per batch state enter the surrogate."""
    pair_states: int = 0
    """Off-policy trainers: search pairs for at most this many states of each batch (its first
    rows, already a uniform sample of the buffer); 0 searches every batch state. The surrogate
    is the mean over the searched states."""
    ramp_start: float = 0.0
    """Share of the training steps before the robust term switches on."""
    ramp_end: float = 0.0
    """Share of the steps by which the target radius has grown linearly from 0 to its value
    (as robust-RL methods ramp their perturbation budget); ``ramp_start`` (or 0) means no ramp:
    the full radius from ``ramp_start`` on."""
    table_every: int = 10
    """Calls of :meth:`CertificateGuide.step` (DQN: training rounds) between re-sweeps of the
    action table that neighbours are read from."""

    @classmethod
    def from_record(cls, record: dict) -> RobustConfig:
        """The config a checkpoint's provenance recorded (``policy.info["robust"]``)."""
        fields = dict(record)
        fields["norm"] = Norm.parse(fields.get("norm", "inf"))
        if isinstance(fields.get("weights"), list):
            fields["weights"] = tuple(fields["weights"])
        try:
            return cls(**fields).validate()
        except TypeError as exc:
            raise ConfigError(f"not a recorded robust config: {exc}") from None

    @property
    def enabled(self) -> bool:
        """Whether the robust term contributes at all (``k < 1``)."""
        return self.k < 1.0

    def searched(self, batch: int) -> int:
        """How many states of a ``batch``-row batch are searched for pairs."""
        return batch if self.pair_states == 0 else min(batch, self.pair_states)

    def radius_at(self, progress: float) -> float:
        """The target radius after ``progress`` (0..1) of training; 0 while switched off."""
        if not self.enabled or progress < self.ramp_start:
            return 0.0
        if self.ramp_end <= self.ramp_start:
            return self.target_radius
        share = (progress - self.ramp_start) / (self.ramp_end - self.ramp_start)
        return self.target_radius * min(1.0, share)

    def validate(self) -> RobustConfig:
        """Return ``self``, or raise :class:`ConfigError` naming the bad value."""
        if not 0.0 <= self.k <= 1.0:
            raise ConfigError(f"robust k must lie in [0, 1] (1 is nominal training), got {self.k}")
        if not (math.isfinite(self.target_radius) and self.target_radius > 0):
            raise ConfigError(f"target radius must be a positive number, got {self.target_radius}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ConfigError(f"robust margin must be >= 0, got {self.margin}")
        if self.cells_per_state < 1:
            raise ConfigError(f"cells per state must be at least 1, got {self.cells_per_state}")
        if self.pair_states < 0:
            raise ConfigError(f"pair states must be >= 0 (0: all), got {self.pair_states}")
        if not (0.0 <= self.ramp_start <= 1.0 and 0.0 <= self.ramp_end <= 1.0):
            raise ConfigError(
                f"robust ramp must lie in [0, 1] (shares of the steps), got "
                f"{self.ramp_start} .. {self.ramp_end}"
            )
        if self.ramp_end < self.ramp_start and self.ramp_end > 0.0:
            raise ConfigError(
                f"robust ramp ends ({self.ramp_end}) before it starts ({self.ramp_start}): give "
                "START,END with END >= START (END = START switches the full radius on at START)"
            )
        if self.table_every < 1:
            raise ConfigError(f"table refresh interval must be at least 1, got {self.table_every}")
        Norm.parse(self.norm)
        return self
