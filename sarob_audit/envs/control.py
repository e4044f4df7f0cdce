"""What the control benchmarks (B1, ACC) share: one control value in ``[-1, 1]``, a true state
that ``reset(options={"state": ...})`` may set, and a uniformly sampled initial set."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sarob_audit.errors import ConfigError


class ControlEnv(gym.Env[np.ndarray, np.ndarray]):
    """A benchmark with action ``Box(-1, 1, (1,), float32)`` and a hidden true state.

    A subclass sets ``name`` (for errors), ``state_text`` (what a reset state must be), its
    initial set ``init_low``/``init_high`` and ``reset_info``, and implements ``_observation()``
    and ``step()``.
    """

    metadata = {"render_modes": []}
    name: str
    state_text: str
    init_low: tuple[float, ...]
    init_high: tuple[float, ...]
    reset_info: dict[str, Any] = {}

    def __init__(self, render_mode: str | None, observation_space: spaces.Box) -> None:
        if render_mode is not None:
            raise ConfigError(
                f"{self.name} has no render modes, got render_mode={render_mode!r}: omit it"
            )
        self.observation_space = observation_space
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._state: np.ndarray | None = None

    @property
    def state(self) -> np.ndarray:
        """A copy of the true state."""
        if self._state is None:
            raise ConfigError(f"{self.name} has no state yet: call reset() first")
        return self._state.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options and "state" in options:
            self._state = self._given_state(options["state"])
        else:
            self._state = self.np_random.uniform(self.init_low, self.init_high).astype(np.float64)
        return self._observation(), dict(self.reset_info)

    def control_of(self, action: Any) -> float:
        """The control ``u = clip(a, -1, 1)`` of a one-element action.

        Raises:
            ConfigError: If the action is not one finite number.
        """
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.size != 1 or not np.isfinite(a[0]):
            raise ConfigError(
                f"{self.name} expects one finite action value in [-1, 1], got {action!r}"
            )
        return float(np.clip(a[0], -1.0, 1.0))

    def _given_state(self, value: Any) -> np.ndarray:
        s = np.asarray(value, dtype=np.float64).reshape(-1)
        if s.size != len(self.init_low) or not np.all(np.isfinite(s)):
            raise ConfigError(f"{self.name} reset state must be {self.state_text}, got {value!r}")
        return s.copy()
