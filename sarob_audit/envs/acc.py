"""ACC, adaptive cruise control (the ARCH-COMP / Verisig / NNV benchmark), as a gymnasium env.

Two cars drive in one lane. Each has position ``x``, speed ``v`` and acceleration ``g``, and its
acceleration follows the commanded one with a lag and a drag term:

    dx/dt = v
    dv/dt = g
    dg/dt = -2 g + 2 a - MU v**2,          MU = 1e-4

The lead car always commands ``a_lead = -2`` (it brakes); the controller commands the ego car's
``a_ego``. The 6-D state is ``(x_lead, v_lead, g_lead, x_ego, v_ego, g_ego)``. One action holds
for a control period of ``DT = 0.1`` s, integrated with ``SUBSTEPS = 10`` explicit Euler
sub-steps of 0.01 s (the lag's time constant is 0.5 s, so the error is small).

**Action**: ``Box(-1, 1, (1,))``, scaled to ``a_ego = A_MAX * clip(u, -1, 1)`` with
``A_MAX = 3`` m/s^2.

**Observation**: the classic ACC controller inputs without their two constants
(``v_set = 30``, ``T_gap = 1.4``), i.e. the 3-D float64 vector

    (v_ego, D_rel, v_rel),     D_rel = x_lead - x_ego,  v_rel = v_lead - v_ego

clipped to the box ``[10, 50] x [0, 150] x [-25, 25]``. Within the 50-step horizon every
admissible action keeps the state inside it (``v_ego`` moves at most 15 m/s from 30, the gap
starts in ``[79, 100]`` and an episode ends before it shrinks below ``10 + 1.4 v_ego``, and
``|v_rel| <= 25``), so clipping only guards longer runs.

**Safety**: the state is safe while ``D_rel >= D_safe = 10 + 1.4 v_ego``.

**Reward** of a step, judged on the state after it:

    r = -min(|D_rel - D_goal| / 50, 1) - 0.1 u**2,      D_goal = D_safe + 10

i.e. follow the lead 10 m outside the safe distance without wasting effort; every step costs
between 0 and -1.1. A step that ends unsafe instead costs ``-100`` and **terminates**, which is
worse than any safe episode (at most ``50 * 1.1 = 55`` of penalties). Episodes start uniformly
in ``x_lead in [90, 110], v_lead in [32, 32.2], x_ego in [10, 11], v_ego in [30, 30.2]``,
``g = 0``, and are **truncated** after ``MAX_EPISODE_STEPS = 50`` steps (5 s) by the
registered time limit.

>>> env = AccEnv()
>>> obs, info = env.reset(seed=0)
>>> obs.shape, bool(obs[1] >= safe_distance(obs[0]))
((3,), True)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from sarob_audit.envs.control import ControlEnv
from sarob_audit.errors import ConfigError

#: Registered gymnasium id of this environment.
ENV_ID = "sarob_audit/ACC-v0"
#: Seconds one action is held.
DT = 0.1
#: Explicit Euler sub-steps per control period.
SUBSTEPS = 10
#: Episode length the registration's TimeLimit enforces (5 s).
MAX_EPISODE_STEPS = 50
#: The lead car's commanded acceleration, m/s^2.
A_LEAD = -2.0
#: Drag coefficient of the ``-MU v^2`` term.
MU = 1e-4
#: ``a_ego = A_MAX * u`` for an action ``u`` in ``[-1, 1]``, m/s^2.
A_MAX = 3.0
#: Standstill distance and time gap of the safety rule ``D_rel >= D_DEFAULT + T_GAP v_ego``.
D_DEFAULT = 10.0
T_GAP = 1.4
#: The reward's target gap lies this far outside the safe distance, metres.
GOAL_MARGIN = 10.0
#: A gap error of this many metres costs the full per-step penalty of 1.
DEVIATION_SCALE = 50.0
#: Weight of the effort term ``u^2``.
EFFORT_WEIGHT = 0.1
#: Reward of the step that makes the state unsafe.
UNSAFE_REWARD = -100.0
#: Initial set of the 6-D state, sampled uniformly.
INIT_LOW = (90.0, 32.0, 0.0, 10.0, 30.0, 0.0)
INIT_HIGH = (110.0, 32.2, 0.0, 11.0, 30.2, 0.0)
#: Observation bounds of ``(v_ego, D_rel, v_rel)``.
OBS_LOW = (10.0, 0.0, -25.0)
OBS_HIGH = (50.0, 150.0, 25.0)


def acc_derivative(state: np.ndarray, a_ego: float) -> np.ndarray:
    """Time derivative of the 6-D state for ego command ``a_ego`` (lead command ``A_LEAD``)."""
    _, v_l, g_l, _, v_e, g_e = (float(v) for v in state)
    return np.array(
        [
            v_l,
            g_l,
            -2.0 * g_l + 2.0 * A_LEAD - MU * v_l * v_l,
            v_e,
            g_e,
            -2.0 * g_e + 2.0 * a_ego - MU * v_e * v_e,
        ],
        dtype=np.float64,
    )


def acc_step(
    state: np.ndarray, a_ego: float, dt: float = DT, substeps: int = SUBSTEPS
) -> np.ndarray:
    """Integrate one control period with ``substeps`` explicit Euler steps of ``dt / substeps``.

    Args:
        state: ``(6,)`` state ``(x_lead, v_lead, g_lead, x_ego, v_ego, g_ego)``.
        a_ego: Ego command in m/s^2, held for the whole period.
        dt: Control period in seconds.
        substeps: Number of Euler sub-steps.

    Returns:
        The state after ``dt`` seconds, a new float64 array.
    """
    s = np.array(state, dtype=np.float64)
    h = dt / substeps
    for _ in range(substeps):
        s = s + h * acc_derivative(s, a_ego)
    return s


def safe_distance(v_ego: float) -> float:
    """Smallest safe gap ``D_DEFAULT + T_GAP * v_ego``, metres."""
    return D_DEFAULT + T_GAP * float(v_ego)


def observe(state: np.ndarray) -> np.ndarray:
    """Unclipped controller inputs ``(v_ego, D_rel, v_rel)`` of a 6-D state."""
    x_l, v_l, _, x_e, v_e, _ = (float(v) for v in state)
    return np.array([v_e, x_l - x_e, v_l - v_e], dtype=np.float64)


def is_unsafe(state: np.ndarray) -> bool:
    """Whether ``x_lead - x_ego < 10 + 1.4 v_ego`` (non-finite states count as unsafe)."""
    v_e, d_rel, _ = observe(state)
    return bool(not np.all(np.isfinite(state)) or d_rel < safe_distance(v_e))


def step_reward(state: np.ndarray, u: float) -> float:
    """Reward of a safe step that ends in ``state`` after action ``u`` (see the module doc)."""
    v_e, d_rel, _ = observe(state)
    d_goal = safe_distance(v_e) + GOAL_MARGIN
    return -min(abs(d_rel - d_goal) / DEVIATION_SCALE, 1.0) - EFFORT_WEIGHT * u * u


class AccEnv(ControlEnv):
    """Adaptive cruise control with a braking lead car (rules in the module docstring).

    Observation: ``Box([10, 0, -25], [50, 150, 25], float64)``, ``(v_ego, D_rel, v_rel)``.
    Action: ``Box(-1, 1, (1,), float32)``, ego acceleration ``3 u`` m/s^2; values outside are
    clipped. ``reset(options={"state": [6 numbers]})`` starts from a given 6-D state.

    Args:
        render_mode: Must be ``None`` (no rendering).
        substeps: Euler sub-steps per 0.1 s control period.
    """

    name = "ACC"
    state_text = "six finite numbers (x_lead, v_lead, g_lead, x_ego, v_ego, g_ego)"
    init_low, init_high = INIT_LOW, INIT_HIGH

    def __init__(self, render_mode: str | None = None, substeps: int = SUBSTEPS) -> None:
        box = spaces.Box(np.array(OBS_LOW), np.array(OBS_HIGH), shape=(3,), dtype=np.float64)
        super().__init__(render_mode, box)
        if not isinstance(substeps, int) or substeps < 1:
            raise ConfigError(f"ACC substeps must be a positive integer, got {substeps!r}")
        self.substeps = substeps

    def _observation(self) -> np.ndarray:
        return np.clip(observe(self._state), OBS_LOW, OBS_HIGH)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        u = self.control_of(action)
        self._state = acc_step(self.state, A_MAX * u, substeps=self.substeps)
        unsafe = is_unsafe(self._state)
        reward = UNSAFE_REWARD if unsafe else step_reward(self._state, u)
        v_e, d_rel, _ = observe(self._state)
        info = {"unsafe": unsafe, "safety_margin": d_rel - safe_distance(v_e)}
        # Truncation at the horizon is the registered TimeLimit's job.
        return self._observation(), reward, unsafe, False, info
