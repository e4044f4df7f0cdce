"""Atari games under the field's standard evaluation protocol, and a tiny image environment.

**Protocol** (as in SA-DQN, RADIAL-RL and WocaR; gymnasium's own wrappers, nothing re-implemented):
``gymnasium.make("ALE/<Game>-v5", frameskip=1, repeat_action_probability=0.0)`` (the
NoFrameskip equivalent: the wrappers do the skipping), then
``AtariPreprocessing(noop_max=30, frame_skip=4, screen_size=84, grayscale_obs=True,
terminal_on_life_loss=training, scale_obs=False)`` (up to 30 no-op starts, frame skip 4 with
max-pooling of the last two frames, 84x84 grayscale uint8), then
``FrameStackObservation(stack_size=4)``: observations are ``(4, 84, 84)`` uint8 frames, the
image grid's ``(C, H, W)`` with the stacked frames as channels. Terminal on life loss is for
training only; evaluation plays whole games. Reward clipping is a training choice
(:mod:`sarob_audit.train.dqn` clips to ``[-1, 1]`` for Atari), never applied to reported returns.

ALE needs the optional extra: ``pip install -e ".[atari]"`` (``ale-py``, ROMs included, and
OpenCV, which ``AtariPreprocessing`` resizes with).

``sarob_audit/Pixels-v0`` is a tiny image game for tests (no extra needed): a 12x12 board, a
block falling one row per step and a 3-wide paddle on the bottom row moving left, staying or
right; reward +1 for a catch and -1 for a miss, 3 drops per episode; observations are the last 2
frames, ``(2, 12, 12)`` uint8 with the block and paddle at 203 on a background of 100 (both off
the edges of the 8-wide cells, 3 to 5 levels away, so budgets of 1 to 5 move pixels across).
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from sarob_audit.errors import ConfigError

#: The extra that installs ALE.
ATARI_EXTRA = 'pip install -e ".[atari]"'
#: The protocol's settings, recorded with every checkpoint trained on Atari.
PROTOCOL = {
    "frameskip": 1,
    "repeat_action_probability": 0.0,
    "noop_max": 30,
    "frame_skip": 4,
    "screen_size": 84,
    "grayscale_obs": True,
    "stack_size": 4,
    "terminal_on_life_loss": "training only",
}
#: Observation shape under the protocol.
ATARI_OBS_SHAPE = (4, 84, 84)

PIXELS_ID = "sarob_audit/Pixels-v0"


def is_atari(env_id: str | None) -> bool:
    return bool(env_id) and str(env_id).startswith("ALE/")


def is_image_env(env_id: str | None) -> bool:
    """Atari games and the tiny image game: the environments with image observations."""
    return is_atari(env_id) or env_id == PIXELS_ID


def image_obs_shape(env_id: str) -> tuple[int, int, int]:
    """The ``(C, H, W)`` observations of an image environment (under the protocol for ALE)."""
    env = make_image_env(env_id)
    try:
        return tuple(int(v) for v in env.observation_space.shape)
    finally:
        env.close()


def _ale():
    try:
        import ale_py
    except ImportError:
        raise ConfigError(f"Atari games need the atari extra: {ATARI_EXTRA}") from None
    try:
        import cv2  # noqa: F401  (AtariPreprocessing resizes with OpenCV)
    except ImportError:
        raise ConfigError(
            f"Atari preprocessing needs OpenCV from the atari extra: {ATARI_EXTRA}"
        ) from None
    gymnasium.register_envs(ale_py)
    return ale_py


def make_atari(env_id: str, *, training: bool = False, max_episode_steps: int | None = None):
    """``env_id`` (``ALE/<Game>-v5``) wrapped with the protocol above.

    Raises :class:`ConfigError` in one line for a missing extra or an unknown game.
    """
    _ale()
    if env_id not in gymnasium.registry:
        raise ConfigError(
            f"unknown Atari game {env_id!r}: expected an id such as 'ALE/Freeway-v5' "
            f"(ALE ids come with the atari extra: {ATARI_EXTRA})"
        )
    from gymnasium.wrappers import AtariPreprocessing, FrameStackObservation

    kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    env = gymnasium.make(env_id, frameskip=1, repeat_action_probability=0.0, **kwargs)
    env = AtariPreprocessing(
        env,
        noop_max=PROTOCOL["noop_max"],
        frame_skip=PROTOCOL["frame_skip"],
        screen_size=PROTOCOL["screen_size"],
        grayscale_obs=True,
        terminal_on_life_loss=training,
        scale_obs=False,
    )
    return FrameStackObservation(env, stack_size=PROTOCOL["stack_size"])


class PixelsEnv(gymnasium.Env):
    """The tiny catch game described in the module docstring."""

    metadata = {"render_modes": []}
    SIZE = 12
    DROPS = 3
    BACKGROUND, OBJECT = 100, 203

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0, 255, (2, self.SIZE, self.SIZE), dtype=np.uint8)
        self.action_space = spaces.Discrete(3)
        self._rng = np.random.default_rng(0)

    def _frame(self) -> np.ndarray:
        f = np.full((self.SIZE, self.SIZE), self.BACKGROUND, dtype=np.uint8)
        f[self._row, self._col] = self.OBJECT
        f[-1, max(0, self._pad - 1) : self._pad + 2] = self.OBJECT
        return f

    def _obs(self) -> np.ndarray:
        return np.stack([self._last, self._frame()])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._drops, self._pad = 0, self.SIZE // 2
        self._new_block()
        self._last = self._frame()
        return self._obs(), {}

    def _new_block(self) -> None:
        self._row, self._col = 0, int(self._rng.integers(0, self.SIZE))

    def step(self, action):
        self._last = self._frame()
        self._pad = int(np.clip(self._pad + int(action) - 1, 1, self.SIZE - 2))
        self._row += 1
        reward, done = 0.0, False
        if self._row == self.SIZE - 1:
            reward = 1.0 if abs(self._col - self._pad) <= 1 else -1.0
            self._drops += 1
            done = self._drops >= self.DROPS
            self._new_block()
        return self._obs(), reward, done, False, {}


def register_pixels() -> None:
    if PIXELS_ID not in gymnasium.registry:
        gymnasium.register(
            id=PIXELS_ID, entry_point="sarob_audit.envs.atari:PixelsEnv", max_episode_steps=100
        )


def make_image_env(env_id: str, *, training: bool = False):
    """An image environment by id: an ALE game under the protocol, or a registered one."""
    if is_atari(env_id):
        return make_atari(env_id, training=training)
    register_pixels()
    return gymnasium.make(env_id)
