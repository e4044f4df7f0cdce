"""Per-environment defaults: the grid a policy's abstraction layer uses, and how to make the env.

A grid needs finite bounds for every observation dimension. Where gymnasium's observation
space is finite (Mountain Car, Pendulum, and this package's B1 and ACC) the default grid uses
those bounds. Where it is not (CartPole's two velocities), the bounds were **chosen from
observed states**, and each entry's ``bounds_source`` says how. States outside a grid are not
an error: the abstraction layer clamps them into the edge cells.

Every default grid of a system with at most four dimensions has between about 500 and
200,000 cells, small enough for the global certificate sweep.

=========================  =========================================  ===============  ======
environment                bounds                                     cells            algo
=========================  =========================================  ===============  ======
MountainCar-v0             [-1.2, 0.6] x [-0.07, 0.07]                36x28 = 1,008    dqn
MountainCarContinuous-v0   [-1.2, 0.6] x [-0.07, 0.07]                36x28 = 1,008    sac
CartPole-v1                +-[2.4, 2.5, 0.21, 3.0]                    12x10x14x24      dqn
Pendulum-v1                +-[1, 1, 8]                                20x20x32         ddpg
sarob_audit/B1-v0          [-2.5, 2.5]^2                              100x100          ddpg
sarob_audit/ACC-v0         [10, 50] x [0, 150] x [-25, 25]            20x60x50         ddpg
InvertedPendulum-v5        +-[1, 0.2, 2.5, 5]                         20^4 = 160,000   ddpg
Reacher-v5                 observed states (10-D)                     16^10            ddpg
Hopper-v5                  observed states (11-D)                     16^11            ddpg
Ant-v5 (27-D observation)  observed states (27-D)                     16^27            ddpg
=========================  =========================================  ===============  ======

The four MuJoCo systems (the paper's Table III) need the optional ``[mujoco]`` extra. Their
unbounded dimensions take bounds from observed states (``scripts/mujoco_bounds.py``); the
10-, 11- and 27-D grids have 16 cells a dimension and are far too large to sweep, so their
certificates come from the local search or branch and bound (the ``auto`` strategy picks).
Ant is made with ``include_cfrc_ext_in_observation=False`` (27-D instead of 105-D), recorded
in its ``make_kwargs`` so that :func:`make_env` applies it.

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
    make_kwargs: tuple[tuple[str, Any], ...] = ()
    """Keyword arguments :func:`make_env` passes to ``gymnasium.make`` unless told otherwise
    (Ant: ``include_cfrc_ext_in_observation=False``, the 27-D observation)."""
    extra: str | None = None
    """The optional dependency extra the environment needs (``"mujoco"``), if any."""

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

_MUJOCO_SOURCE = (
    "observed states: 30 seeded episodes (seeds 0-29) each of uniform random actions, small "
    "Gaussian actions (std 0.1 of the range) and random actions held for 10 steps{extra}; per "
    "dimension the smallest 0.1th and largest 99.9th percentile over the policies, rounded out "
    "so that 16 cells of a round width cover them (scripts/mujoco_bounds.py). A trained "
    "policy may visit states outside (a trained {name} can move faster than a random "
    "one): the layer clamps them into the edge cells"
)


def _mujoco(env_id, bounds, *, labels, extra_policies="", name="", cells=16, kwargs=()):
    """A MuJoCo entry from ``(low, width)`` pairs: ``cells`` cells of ``width`` from ``low``."""
    low = tuple(float(lo) for lo, _ in bounds)
    width = tuple(float(g) for _, g in bounds)
    high = tuple(round(lo + cells * g, 10) for lo, g in zip(low, width))
    return EnvDefaults(
        env_id=env_id,
        low=low,
        high=high,
        granularity=width,
        bounds_source=_MUJOCO_SOURCE.format(extra=extra_policies, name=name or env_id),
        algorithm="ddpg",
        state_labels=labels,
        make_kwargs=tuple(kwargs),
        extra="mujoco",
    )


#: Ant's (low, width) per dimension of its 27-D observation (z, the torso quaternion, eight
#: joint angles, six torso velocities, eight joint speeds).
ANT_BOUNDS = (
    (0.2, 0.05),
    (-1.2, 0.15),
    *[(-1.0, 0.125)] * 3,
    *[(-0.8, 0.1), (-0.2, 0.1), (-0.8, 0.1), (-1.4, 0.1)],  # legs 1 and 2
    *[(-0.8, 0.1), (-1.4, 0.1), (-0.8, 0.1), (-0.2, 0.1)],  # legs 3 and 4
    *[(-4.0, 0.5)] * 3,
    *[(-8.0, 1.0)] * 3,
    *[(-16.0, 2.0)] * 8,
)

_ENTRIES = _ENTRIES + (
    EnvDefaults(
        env_id="InvertedPendulum-v5",
        low=(-1.0, -0.2, -2.5, -5.0),
        high=(1.0, 0.2, 2.5, 5.0),
        granularity=(0.1, 0.02, 0.25, 0.5),
        bounds_source=(
            "cart position from the rail (|x| <= 1) and pole angle from the termination "
            "threshold (|theta| > 0.2 ends the episode); the two speeds from observed states: "
            "30 seeded episodes each of random, small-noise and held-random actions, a PD "
            "balancer and the balancer with a random action 30% of the time, whose largest "
            "99.9th percentiles (|x_dot| 1.99, |theta_dot| 4.41) were rounded up, x_dot to 2.5 "
            "rather than 2.0 because single states of random episodes go beyond 2.0 "
            "(scripts/mujoco_bounds.py)"
        ),
        algorithm="ddpg",
        state_labels=("cart_x", "pole_angle", "cart_velocity", "pole_angular_velocity"),
        extra="mujoco",
    ),
    _mujoco(
        "Reacher-v5",
        (
            (-1.0, 0.125),
            (-1.0, 0.125),
            (-1.0, 0.125),
            (-1.0, 0.125),
            (-0.2, 0.025),
            (-0.2, 0.025),
            (-80.0, 10.0),
            (-40.0, 5.0),
            (-0.4, 0.05),
            (-0.4, 0.05),
        ),
        labels=(
            "cos_q1",
            "cos_q2",
            "sin_q1",
            "sin_q2",
            "target_x",
            "target_y",
            "q1_dot",
            "q2_dot",
            "tip_minus_target_x",
            "tip_minus_target_y",
        ),
        extra_policies=", a fingertip-to-target controller and that controller with a random "
        "action 30% of the time",
        name="reacher",
    ),
    _mujoco(
        "Hopper-v5",
        (
            (0.7, 0.0625),
            (-0.2, 0.025),
            (-1.5, 0.1),
            (-1.5, 0.1),
            (-1.0, 0.125),
            (-2.4, 0.5),
            (-4.0, 0.5),
            (-8.0, 1.0),
            (-10.0, 1.25),
            (-10.0, 1.25),
            (-10.0, 1.25),
        ),
        labels=(
            "z",
            "torso_angle",
            "thigh_angle",
            "leg_angle",
            "foot_angle",
            "x_velocity",
            "z_velocity",
            "torso_angular_velocity",
            "thigh_angular_velocity",
            "leg_angular_velocity",
            "foot_angular_velocity",
        ),
        extra_policies=", the bundled hopper-ddpg-plain (a trained hopping policy without a layer) "
        "and that policy with a random action 30% of the time",
        name="hopper",
    ),
    _mujoco(
        "Ant-v5",
        ANT_BOUNDS,
        labels=(
            "z",
            "quat_w",
            "quat_x",
            "quat_y",
            "quat_z",
            *(f"{part}_{leg}_angle" for leg in (1, 2, 3, 4) for part in ("hip", "ankle")),
            "x_velocity",
            "y_velocity",
            "z_velocity",
            "x_angular_velocity",
            "y_angular_velocity",
            "z_angular_velocity",
            *(f"{part}_{leg}_speed" for leg in (1, 2, 3, 4) for part in ("hip", "ankle")),
        ),
        name="ant",
        kwargs=(("include_cfrc_ext_in_observation", False),),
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
    defaults = DEFAULTS.get(env_id)
    if defaults is not None:
        kwargs = {**dict(defaults.make_kwargs), **kwargs}
    try:
        return gymnasium.make(env_id, **kwargs)
    except gymnasium.error.DependencyNotInstalled as exc:
        extra = defaults.extra if defaults is not None else _extra_of(env_id)
        if extra is not None:
            raise ConfigError(
                f"environment {env_id!r} needs the optional {extra} dependencies: "
                f'pip install -e ".[{extra}]"'
            ) from None
        raise ConfigError(f"cannot make environment {env_id!r}: {_one_line(exc)}") from None
    except gymnasium.error.Error as exc:
        raise ConfigError(f"cannot make environment {env_id!r}: {_one_line(exc)}") from None
    except TypeError as exc:
        raise ConfigError(
            f"environment {env_id!r} rejected the options {sorted(kwargs)}: {_one_line(exc)}"
        ) from None


def _extra_of(env_id: str) -> str | None:
    """``"mujoco"`` for gymnasium's MuJoCo environments, else ``None``."""
    entry = str(gymnasium.registry[env_id].entry_point)
    return "mujoco" if "mujoco" in entry else None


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
