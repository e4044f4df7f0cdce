"""Per-environment defaults: the grid a policy's abstraction layer uses, and how to make the env.

A grid needs finite bounds for every observation dimension. Where gymnasium's observation
space is finite (Mountain Car, Pendulum, and this package's B1 and ACC) the default grid uses
those bounds. Where it is not (CartPole's two velocities), the bounds were **chosen from
observed states**, and each entry's ``bounds_source`` says how. States outside a grid are not
an error: the abstraction layer clamps them into the edge cells.

Every default grid has between about 500 and 100,000 cells, small enough for the global
certificate sweep.

=========================  =========================================  ===============  ======
environment                bounds                                     cells            algo
=========================  =========================================  ===============  ======
MountainCar-v0             [-1.2, 0.6] x [-0.07, 0.07]                36x28 = 1,008    dqn
MountainCarContinuous-v0   [-1.2, 0.6] x [-0.07, 0.07]                36x28 = 1,008    sac
CartPole-v1                +-[2.4, 2.5, 0.21, 3.0]                    12x10x14x24      dqn
Pendulum-v1                +-[1, 1, 8]                                20x20x32         ddpg
sarob_audit/B1-v0          [-2.5, 2.5]^2                              100x100          ddpg
sarob_audit/ACC-v0         [10, 50] x [0, 150] x [-25, 25]            20x60x50         ddpg
=========================  =========================================  ===============  ======

>>> default_grid("MountainCar-v0").describe()
'2-D grid 36x28 = 1,008 cells'
>>> default_grid("MountainCar-v0", granularity=[0.1, 0.01]).shape
(18, 14)
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium

from sarob_audit.core.grid import Grid
from sarob_audit.envs import acc, b1
from sarob_audit.errors import ConfigError

#: Training algorithms a default may name (the train package maps them to trainers).
AlgorithmName = Literal["dqn", "ppo", "ddpg", "sac"]


@dataclass(frozen=True)
class EnvDefaults:
    """What sarob-audit assumes about one environment unless told otherwise."""

    env_id: str
    """The gymnasium id, for example ``"MountainCar-v0"``."""
    low: tuple[float, ...]
    """Lower grid bound of each observation dimension."""
    high: tuple[float, ...]
    """Upper grid bound of each observation dimension."""
    granularity: tuple[float, ...]
    """Cell width of each dimension; it divides ``high - low`` into a whole number of cells."""
    bounds_source: str
    """One sentence saying where the bounds came from (the observation space, or observed
    states and how they were summarised)."""
    algorithm: AlgorithmName
    """Default training algorithm: ``"dqn"`` for discrete actions, ``"ddpg"``, ``"sac"`` or
    ``"ppo"`` for continuous ones (the one that solves the task with its preset)."""
    action_labels: tuple[str, ...] | None = None
    """Names of the discrete actions in index order, for reports; ``None`` when continuous."""
    state_labels: tuple[str, ...] | None = None
    """Names of the observation dimensions in order, for figure axes and reports."""

    @property
    def grid(self) -> Grid:
        """The default grid, ``Grid(low, high, granularity)``."""
        return Grid(self.low, self.high, self.granularity)


_CARTPOLE_SOURCE = (
    "x and theta from the termination thresholds (|x| > 2.4, |theta| > 12 deg = 0.2094 rad, "
    "rounded out to 0.21); the unbounded velocities from 100 seeded episodes each of a random, "
    "a noisy and two balancing heuristic policies, taking the largest per-policy 99.9th "
    "percentile of |x_dot| (2.2) and |theta_dot| (2.73) and rounding up to a multiple of 0.5"
)

_MOUNTAIN_CAR_SOURCE = "the gymnasium observation space (position and velocity limits)"

_ENTRIES = (
    EnvDefaults(
        env_id="MountainCar-v0",
        low=(-1.2, -0.07),
        high=(0.6, 0.07),
        granularity=(0.05, 0.005),
        bounds_source=_MOUNTAIN_CAR_SOURCE,
        algorithm="dqn",
        action_labels=("left", "none", "right"),
        state_labels=("position", "velocity"),
    ),
    EnvDefaults(
        env_id="MountainCarContinuous-v0",
        low=(-1.2, -0.07),
        high=(0.6, 0.07),
        granularity=(0.05, 0.005),
        bounds_source=_MOUNTAIN_CAR_SOURCE,
        algorithm="sac",
        state_labels=("position", "velocity"),
    ),
    EnvDefaults(
        env_id="CartPole-v1",
        low=(-2.4, -2.5, -0.21, -3.0),
        high=(2.4, 2.5, 0.21, 3.0),
        granularity=(0.4, 0.5, 0.03, 0.25),
        bounds_source=_CARTPOLE_SOURCE,
        algorithm="dqn",
        action_labels=("left", "right"),
        state_labels=("x", "x_dot", "theta", "theta_dot"),
    ),
    EnvDefaults(
        env_id="Pendulum-v1",
        low=(-1.0, -1.0, -8.0),
        high=(1.0, 1.0, 8.0),
        granularity=(0.1, 0.1, 0.5),
        bounds_source="the gymnasium observation space (cos and sin in [-1, 1], speed in [-8, 8])",
        algorithm="ddpg",
        state_labels=("cos_theta", "sin_theta", "theta_dot"),
    ),
    EnvDefaults(
        env_id=b1.ENV_ID,
        low=(-2.5, -2.5),
        high=(2.5, 2.5),
        granularity=(0.05, 0.05),
        bounds_source=(
            "the grid of the abstraction-training B1 variant, [-2.5, 2.5]^2, which covers the "
            "observation space [-2, 2]^2 with margin"
        ),
        algorithm="ppo",
        state_labels=("x1", "x2"),
    ),
    EnvDefaults(
        env_id=acc.ENV_ID,
        low=acc.OBS_LOW,
        high=acc.OBS_HIGH,
        granularity=(2.0, 2.5, 1.0),
        bounds_source=(
            "the ACC observation space, chosen to hold every state reachable within the 50-step "
            "horizon under any admissible action (v_ego within 15 m/s of 30, gaps up to about "
            "120 m, |v_rel| up to about 22 m/s)"
        ),
        algorithm="ddpg",
        state_labels=("v_ego", "d_rel", "v_rel"),
    ),
)

#: Defaults by gymnasium id.
DEFAULTS: dict[str, EnvDefaults] = {d.env_id: d for d in _ENTRIES}


def has_defaults(env_id: str) -> bool:
    """Whether ``env_id`` has defaults (a default grid).

    Raises:
        ConfigError: If the id is not registered in gymnasium at all.
    """
    _check_registered(env_id)
    return env_id in DEFAULTS


def env_defaults(env_id: str) -> EnvDefaults:
    """The defaults of ``env_id``.

    Raises:
        ConfigError: If the id is unknown, or registered in gymnasium but has no defaults.
    """
    _check_registered(env_id)
    if env_id not in DEFAULTS:
        raise ConfigError(
            f"no default grid for environment {env_id!r}: pass the grid bounds and granularity "
            f"explicitly (defaults exist for {_known()})"
        )
    return DEFAULTS[env_id]


def action_labels(env_id: str) -> tuple[str, ...] | None:
    """The names of ``env_id``'s discrete actions, where its defaults give them."""
    return DEFAULTS[env_id].action_labels if env_id in DEFAULTS else None


def default_grid(env_id: str, granularity: float | Sequence[float] | None = None) -> Grid:
    """The default grid of ``env_id``, optionally with another granularity.

    Args:
        env_id: A gymnasium id with defaults (see :data:`DEFAULTS`).
        granularity: ``None`` for the default cell widths, one number for every dimension, or
            one number per dimension. It must divide each dimension's bounds.

    Raises:
        ConfigError: If the id has no defaults.
        GridError: If the granularity is invalid or does not divide the bounds.
    """
    d = env_defaults(env_id)
    return Grid(d.low, d.high, d.granularity if granularity is None else granularity)


def make_env(env_id: str, **kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make(env_id, **kwargs)`` with one-line errors for unknown or broken ids.

    Any id registered in gymnasium works, with or without defaults; this package's B1 and ACC
    are registered on import.

    Raises:
        ConfigError: If the id is not registered, its dependencies are missing, or it rejects
            the keyword arguments.
    """
    _check_registered(env_id)
    try:
        return gymnasium.make(env_id, **kwargs)
    except gymnasium.error.Error as exc:
        raise ConfigError(f"cannot make environment {env_id!r}: {_one_line(exc)}") from None
    except TypeError as exc:
        raise ConfigError(
            f"environment {env_id!r} rejected the options {sorted(kwargs)}: {_one_line(exc)}"
        ) from None


def _check_registered(env_id: str) -> None:
    if isinstance(env_id, str) and env_id in gymnasium.registry:
        return
    hint = ""
    if isinstance(env_id, str):
        close = difflib.get_close_matches(env_id, list(gymnasium.registry), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ConfigError(
        f"unknown environment {env_id!r}{hint}: use a gymnasium id such as {_known()}"
    )


def _known() -> str:
    return ", ".join(DEFAULTS)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())
