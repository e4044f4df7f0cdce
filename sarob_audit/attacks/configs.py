"""Every attack's settings, importable without torch.

The settings classes of all attacks live here rather than in each attack's module, so that the
``attack`` command can list every setting in its ``--help`` without loading torch; each attack
module builds its attack from its class (``pgd.build(PGDConfig(...), ...)``) and re-exports it.
:data:`~sarob_audit.attacks.catalog.CATALOG` pairs each class with its attack.

>>> sorted(PGDConfig.__dataclass_fields__)
['bpda', 'eps', 'restarts', 'step_size', 'steps']
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from enum import Enum

from sarob_audit.attacks.settings import (
    boolean,
    budget,
    choice,
    non_negative,
    non_negative_int,
    optional_budget,
    positive_int,
    setting,
    unit_interval,
)
from sarob_audit.attacks.settings import budget as budget_value


@dataclass(frozen=True, kw_only=True)
class GradientConfig:
    """Settings every gradient attack takes."""

    eps: float = setting(parse=budget, help="budget: the largest ||delta / w||_p")
    """Budget: the largest allowed ``||delta / w||_p``."""
    steps: int = setting(10, parse=positive_int, help="gradient steps per restart")
    """Gradient steps per restart."""
    step_size: float | None = setting(
        None, parse=optional_budget, help="step length (auto: 2 eps / steps)"
    )
    """Step length in normalised units; ``None`` means ``2 * eps / steps``."""
    restarts: int = setting(1, parse=positive_int, help="random restarts; the best is kept")
    """Independent random starts; the best iterate over all of them is kept."""
    bpda: bool = setting(True, parse=boolean, help="straight-through gradient through the floor")
    """Differentiate through the floor with straight-through BPDA (false shows gradient masking)."""

    @property
    def alpha(self) -> float:
        """The step length actually used."""
        return self.step_size if self.step_size is not None else 2.0 * self.eps / self.steps


@dataclass(frozen=True, kw_only=True)
class RSTraining:
    """How the Robust Sarsa critic is trained (part of the RS, RS+MAD and cell settings)."""

    train_steps: int = setting(20_000, parse=positive_int, help="TD gradient steps")
    """TD gradient steps."""
    train_eps: float = setting(
        0.02, parse=non_negative, help="smoothness radius on the action input"
    )
    """Radius of the smoothness regulariser on the scaled action input."""
    reg: float = setting(0.1, parse=non_negative, help="weight of the smoothness regulariser")
    """Weight of the smoothness regulariser."""
    explore: float = setting(0.2, parse=unit_interval, help="share of random actions in the data")
    """Probability that a data-collection step takes a random action."""
    gamma: float = setting(0.99, parse=unit_interval, help="discount factor")
    """Discount factor of the TD target."""
    data_episodes: int = setting(64, parse=positive_int, help="victim episodes of training data")
    """Seeded victim episodes collected as training data."""
    lr: float = setting(1e-3, parse=non_negative, help="Adam learning rate")
    """Adam learning rate."""
    hidden: int = setting(64, parse=positive_int, help="width of the two hidden layers")
    """Width of the critic's two hidden layers."""
    train_seed: int = setting(0, parse=non_negative_int, help="seed of data and training")
    """Seed of the data episodes, exploration and initialisation."""

    def training(self) -> RSTraining:
        """Just the training settings (the cache key), whatever the subclass."""
        names = {f.name for f in fields(RSTraining)}
        return RSTraining(**{k: v for k, v in asdict(self).items() if k in names})


@dataclass(frozen=True, kw_only=True)
class GaussianConfig:
    """Gaussian noise settings."""

    sigma: float = setting(parse=non_negative, help="standard deviation, in units of the weights")
    """Standard deviation of the noise, per dimension, in units of the norm weights."""


@dataclass(frozen=True, kw_only=True)
class RandomConfig:
    """Uniform random noise settings."""

    eps: float = setting(parse=budget, help="radius of the ball")
    """Radius of the ball, ``||delta / w||_p <= eps``."""
    corners: bool = setting(False, parse=boolean, help="draw extreme points of the ball")
    """Draw extreme points of the ball instead of uniform points inside it."""


@dataclass(frozen=True, kw_only=True)
class PGDConfig(GradientConfig):
    """PGD settings: ``eps``, ``steps``, ``step_size``, ``restarts``, ``bpda``."""


@dataclass(frozen=True, kw_only=True)
class MADConfig(GradientConfig):
    """MAD settings: the gradient settings plus ``sigma`` (the deviation scale)."""

    sigma: float = setting(1.0, parse=budget, help="scale of the action deviation")
    """Per-dimension scale ``sigma_bar`` of the action deviation (raw action units)."""


@dataclass(frozen=True, kw_only=True)
class CriticConfig(GradientConfig):
    """Critic attack settings: ``eps``, ``steps``, ``step_size``, ``restarts``, ``bpda``."""


@dataclass(frozen=True, kw_only=True)
class RSConfig(RSTraining, GradientConfig):
    """RS settings: the gradient attack settings plus the critic's training settings."""


@dataclass(frozen=True, kw_only=True)
class RSMADConfig(RSConfig):
    """RS settings plus the MAD weight ``ratio``."""

    ratio: float = setting(0.1, parse=unit_interval, help="weight r of the MAD term")
    """Weight ``r`` of the MAD term."""


DEFAULT_BUDGET = 65_536


class CellObjective(str, Enum):
    """How the cell attack ranks the actions it can reach."""

    AUTO = "auto"
    Q = "q"
    CRITIC = "critic"
    RS = "rs"
    DISTANCE = "distance"


@dataclass(frozen=True, kw_only=True)
class _CellSettings:
    eps: float = setting(parse=budget_value, help="radius of the ball")
    """Radius of the ball, ``||delta / w||_p <= eps``."""
    by: CellObjective = setting(
        CellObjective.AUTO, parse=choice(CellObjective), help="q, critic, rs or distance"
    )
    """How reachable actions are ranked (``auto``: ``q`` discrete, else ``critic`` or ``rs``)."""
    budget: int = setting(DEFAULT_BUDGET, parse=positive_int, help="most cells searched per step")
    """Most cells searched per step; beyond it the step is marked not exact."""


@dataclass(frozen=True, kw_only=True)
class CellConfig(RSTraining, _CellSettings):
    """Cell attack settings (the RS training settings apply with ``by=rs``)."""
