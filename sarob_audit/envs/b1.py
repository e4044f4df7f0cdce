"""B1, the two-dimensional ReachNN benchmark, as a gymnasium environment.

B1 is a nonlinear oscillator whose damping term the controller sets:

    dx1/dt = x2
    dx2/dt = u * x2**2 - x1

This module ships the **"Euler 0.2 s, |u| <= 1" variant** used by abstraction-training work,
and only that one. One action is applied for one explicit Euler step of ``DT = 0.2`` seconds:

    x1' = x1 + DT * x2
    x2' = x2 + DT * (u * x2**2 - x1),        u = clip(a, -1, 1)

Explicit Euler adds energy to an undamped oscillator (``|x|`` grows by ``sqrt(1 + DT**2)`` per
step when ``u = 0``), so a policy must damp the system, with ``u`` of the opposite sign to
``x2``, to stay safe. An episode

* starts uniformly in the initial set ``x1 in [0.8, 0.9], x2 in [0.5, 0.6]``;
* costs ``-2`` per step, so reaching the goal sooner is better;
* **terminates** when the state reaches the goal ``x1 in [0, 0.2], x2 in [0.05, 0.3]``
  (that step still costs ``-2``), or when it becomes unsafe, ``|x1| > 1.5`` or ``|x2| > 1.5``
  (that step costs ``-600`` instead);
* is **truncated** after ``MAX_EPISODE_STEPS = 100`` steps by the registered time limit.

ReachNN's horizon is 35 steps, but under this Euler step the goal cannot be reached that fast
with ``|u| <= 1``: damping controllers need about 60 steps (a return near ``-120``), so the
horizon is 100 steps. The observation is the state clipped to ``[-2, 2]`` in float64; states
beyond ``1.5`` are unsafe and end the episode, so only a terminal observation is ever clipped.

>>> env = B1Env()
>>> obs, info = env.reset(options={"state": [0.85, 0.55]})
>>> obs.tolist()
[0.85, 0.55]
>>> obs, reward, terminated, truncated, info = env.step(np.array([0.0], dtype=np.float32))
>>> [round(v, 4) for v in obs.tolist()], reward, terminated
([0.96, 0.38], -2.0, False)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from sarob_audit.envs.control import ControlEnv

#: Registered gymnasium id of this environment.
ENV_ID = "sarob_audit/B1-v0"
#: Name of the shipped dynamics variant (also in each step's ``info``).
VARIANT = "euler-0.2s-u1"
#: Seconds of one explicit Euler step (one action).
DT = 0.2
#: Episode length the registration's TimeLimit enforces.
MAX_EPISODE_STEPS = 100
#: A state with ``|x1|`` or ``|x2|`` above this is unsafe.
UNSAFE_LIMIT = 1.5
#: Observations are clipped to ``[-OBS_LIMIT, OBS_LIMIT]``.
OBS_LIMIT = 2.0
#: Initial set, sampled uniformly.
INIT_LOW = (0.8, 0.5)
INIT_HIGH = (0.9, 0.6)
#: Goal set (closed box); reaching it ends the episode.
GOAL_LOW = (0.0, 0.05)
GOAL_HIGH = (0.2, 0.3)
#: Reward of every step that does not end unsafe.
STEP_REWARD = -2.0
#: Reward of the step that makes the state unsafe.
UNSAFE_REWARD = -600.0


def b1_step(state: np.ndarray, u: float, dt: float = DT) -> np.ndarray:
    """One explicit Euler step of the B1 dynamics.

    Args:
        state: ``(2,)`` state ``(x1, x2)``.
        u: Control, already clipped to ``[-1, 1]``.
        dt: Step length in seconds.

    Returns:
        The next state ``(x1 + dt x2, x2 + dt (u x2^2 - x1))`` as a new float64 array.
    """
    x1, x2 = float(state[0]), float(state[1])
    return np.array([x1 + dt * x2, x2 + dt * (u * x2 * x2 - x1)], dtype=np.float64)


def is_unsafe(state: np.ndarray) -> bool:
    """Whether ``|x1| > 1.5`` or ``|x2| > 1.5`` (non-finite states count as unsafe)."""
    s = np.asarray(state, dtype=np.float64)
    return bool(not np.all(np.isfinite(s)) or np.any(np.abs(s) > UNSAFE_LIMIT))


def in_goal(state: np.ndarray) -> bool:
    """Whether the state lies in the closed goal box."""
    s = np.asarray(state, dtype=np.float64)
    return bool(np.all(s >= GOAL_LOW) and np.all(s <= GOAL_HIGH))


class B1Env(ControlEnv):
    """B1 oscillator, variant ``euler-0.2s-u1`` (see the module docstring for the rules).

    Observation: ``Box(-2, 2, (2,), float64)``, the state ``(x1, x2)`` clipped.
    Action: ``Box(-1, 1, (1,), float32)``, the control ``u``; values outside are clipped.
    ``reset(options={"state": [x1, x2]})`` starts from a given state instead of sampling.
    """

    name = "B1"
    state_text = "two finite numbers (x1, x2)"
    init_low, init_high = INIT_LOW, INIT_HIGH
    reset_info = {"variant": VARIANT}

    def __init__(self, render_mode: str | None = None) -> None:
        box = spaces.Box(-OBS_LIMIT, OBS_LIMIT, shape=(2,), dtype=np.float64)
        super().__init__(render_mode, box)

    def _observation(self) -> np.ndarray:
        return np.clip(self._state, -OBS_LIMIT, OBS_LIMIT)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        u = self.control_of(action)
        self._state = b1_step(self.state, u)
        unsafe = is_unsafe(self._state)
        goal = in_goal(self._state)
        reward = UNSAFE_REWARD if unsafe else STEP_REWARD
        info = {"variant": VARIANT, "unsafe": unsafe, "goal": goal}
        # Truncation at the horizon is the registered TimeLimit's job.
        return self._observation(), reward, unsafe or goal, False, info
