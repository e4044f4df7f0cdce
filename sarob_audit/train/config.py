"""The fields every trainer's config shares, declared once.

:class:`TrainConfig` holds what every algorithm has (environment, budget, network, evaluation,
logging, the robust term); :class:`ReplayConfig` adds the replay buffer of the off-policy
algorithms (DQN, DDPG, SAC); :class:`ActorCriticConfig` adds the critic, the target networks,
exploring starts and ``action_tau`` of the continuous-action ones (DDPG, SAC). Each
algorithm's config (``DQNConfig``, ``PPOConfig``, ``DDPGConfig``, ``SACConfig``) derives from
one of them, adds its own fields and overrides only the defaults that differ.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from sarob_audit.core.grid import Grid
from sarob_audit.errors import ConfigError
from sarob_audit.train.settings import RobustConfig


def check_positive(name: str, value, *, allow_zero: bool = False) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a positive (or non-negative) number."""
    ok = value >= 0 if allow_zero else value > 0
    if isinstance(value, bool) or not ok:
        bound = ">= 0" if allow_zero else "positive"
        raise ConfigError(f"{name} must be {bound}, got {value!r}")


def check_exploring_share(share: float) -> None:
    """Raise :class:`ConfigError` unless ``share`` (of the training episodes) lies in [0, 1]."""
    if not 0.0 <= share <= 1.0:
        raise ConfigError(
            f"exploring starts must be a share in [0, 1] of the episodes, got {share}"
        )


@dataclass(frozen=True)
class TrainConfig:
    """What every training run needs besides its seed."""

    env_id: str = "MountainCar-v0"
    """A gymnasium id (its default grid comes from :mod:`sarob_audit.envs`)."""
    steps: int = 100_000
    """Environment steps to train for."""
    granularity: float | tuple[float, ...] | None = None
    """Grid cell widths; None uses the environment's default grid."""
    low: tuple[float, ...] | None = None
    """Grid lower bounds (with ``high``); None uses the environment's default bounds."""
    high: tuple[float, ...] | None = None
    """Grid upper bounds (with ``low``)."""
    cells: tuple[int, ...] | None = None
    """Cells per dimension instead of ``granularity`` (:meth:`Grid.from_cells`)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the networks after the abstraction layer."""
    activation: str = "relu"
    """Hidden activation (see :class:`sarob_audit.core.policy.Activation`)."""
    learning_rate: float = 1e-3
    """Adam step size (of the actor, where there is a separate critic)."""
    gamma: float = 0.99
    """Discount factor."""
    robust: RobustConfig = field(default_factory=RobustConfig)
    """The certificate-guided term; ``robust.k = 1`` is nominal training."""
    eval_every: int = 0
    """Every this many steps, run greedy validation episodes and remember the best weights;
    the run returns them if they beat the final weights. 0 keeps the final weights."""
    eval_episodes: int = 10
    """Validation episodes per check."""
    eval_seed: int = 10_000
    """Validation episode i is reset with this seed + i (far from the usual evaluation seeds)."""
    log_every: int = 2_000
    """Environment steps between log rows (each computes exact batch certificates); the last
    step always logs."""
    threads: int = 1
    """Torch threads during training (restored afterwards)."""

    @property
    def grid(self) -> Grid:
        """The abstraction grid: ``low``/``high`` with ``granularity`` or ``cells`` when given
        (any registered environment with a ``Box`` observation space), else the
        environment's default grid with any of its parts replaced."""
        from sarob_audit.envs.defaults import env_defaults

        if self.granularity is not None and self.cells is not None:
            raise ConfigError("give granularity or cells, not both")
        if (self.low is None) != (self.high is None):
            raise ConfigError("give both grid bounds (--low and --high), or neither")
        sized = self.granularity is not None or self.cells is not None
        if self.low is not None and not sized:
            raise ConfigError("grid bounds need a cell size too: add --granularity or --cells")
        if self.low is None or not sized:
            d = env_defaults(self.env_id)  # raises, naming the fix, when there is none
            low, high = d.low, d.high
            width = d.granularity if self.granularity is None else self.granularity
        else:
            low, high, width = self.low, self.high, self.granularity
        if self.cells is not None:
            return Grid.from_cells(low, high, self.cells)
        return Grid(low, high, width)

    def with_robust(self, **changes):
        """A copy with some robust settings changed, e.g. ``cfg.with_robust(k=0.5)``."""
        return replace(self, robust=replace(self.robust, **changes))

    def _check(self, positive=(), non_negative=()) -> None:
        """The shared checks, then ``positive`` and ``non_negative`` field names."""
        for name in ("steps", "log_every", "eval_episodes", "learning_rate", *positive):
            check_positive(name, getattr(self, name))
        for name in ("eval_every", *non_negative):
            check_positive(name, getattr(self, name), allow_zero=True)
        if not 0.0 <= self.gamma <= 1.0:
            raise ConfigError(f"gamma must lie in [0, 1], got {self.gamma}")


@dataclass(frozen=True)
class ReplayConfig(TrainConfig):
    """An off-policy run: transitions go to a replay buffer and updates sample from it."""

    buffer_size: int = 100_000
    """Replay buffer capacity in transitions."""
    batch_size: int = 128
    """Transitions per gradient step."""
    learning_starts: int = 1_000
    """Environment steps of exploration before the first update."""
    train_frequency: int = 1
    """Environment steps between rounds of gradient steps."""
    gradient_steps: int = 1
    """Gradient steps per round."""

    def _check(self, positive=(), non_negative=()) -> None:
        super()._check(
            ("buffer_size", "batch_size", "train_frequency", "gradient_steps", *positive),
            ("learning_starts", *non_negative),
        )


@dataclass(frozen=True)
class ActorCriticConfig(ReplayConfig):
    """An off-policy actor-critic run with continuous actions (DDPG, SAC)."""

    env_id: str = "Pendulum-v1"
    critic_learning_rate: float = 1e-3
    """Adam step size of the critic."""
    polyak: float = 0.005
    """Target networks move this share towards the online networks after each update."""
    exploring_starts: float = 0.0
    """Share of training episodes (after the first) that start from a state drawn uniformly
    in the observation box, through ``reset(options={"state": ...})``, instead of the
    environment's initial set; evaluation always uses the initial set. 0 turns it off."""
    action_tau: float = 0.0
    """Certificates treat actions within this l_inf distance as the same (stored in the
    checkpoint's action spec); the robust term pushes only cells beyond it."""
    eval_episodes: int = 5

    def _check(self, positive=(), non_negative=()) -> None:
        super()._check(("critic_learning_rate", *positive), ("action_tau", *non_negative))
        if not 0.0 < self.polyak <= 1.0:
            raise ConfigError(f"polyak must lie in (0, 1], got {self.polyak}")
        check_exploring_share(self.exploring_starts)
