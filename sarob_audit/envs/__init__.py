"""Environments: the paper's benchmark systems, default grids, and seeded state collection.

Importing this package registers two gymnasium environments that gymnasium itself lacks, the
classic verification benchmarks of the paper's Table I:

* ``sarob_audit/B1-v0``: the ReachNN B1 oscillator (:mod:`sarob_audit.envs.b1`);
* ``sarob_audit/ACC-v0``: adaptive cruise control (:mod:`sarob_audit.envs.acc`).

Beside them live the per-environment defaults a user would otherwise have to invent (grid
bounds and granularity, training algorithm, action names; :mod:`sarob_audit.envs.defaults`) and
:func:`collect_states`, which runs a policy greedily over seeded episodes and keeps every state
it acted on (:mod:`sarob_audit.envs.rollout`).

>>> import gymnasium
>>> env = gymnasium.make("sarob_audit/B1-v0")
>>> env.spec.max_episode_steps
100
"""

from __future__ import annotations

import gymnasium

from sarob_audit.envs import acc, atari, b1
from sarob_audit.envs.defaults import (
    DEFAULTS,
    EnvDefaults,
    default_grid,
    env_defaults,
    make_env,
)
from sarob_audit.envs.rollout import Rollout, collect_states

#: Registered id of the B1 benchmark.
B1_ID = b1.ENV_ID
#: Registered id of the ACC benchmark.
ACC_ID = acc.ENV_ID


def register_envs() -> None:
    """Register B1 and ACC with gymnasium; calling it again does nothing."""
    entries = (
        (b1.ENV_ID, "sarob_audit.envs.b1:B1Env", b1.MAX_EPISODE_STEPS),
        (acc.ENV_ID, "sarob_audit.envs.acc:AccEnv", acc.MAX_EPISODE_STEPS),
    )
    for env_id, entry_point, horizon in entries:
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, max_episode_steps=horizon)


register_envs()
atari.register_pixels()

__all__ = [
    "ACC_ID",
    "B1_ID",
    "DEFAULTS",
    "EnvDefaults",
    "Rollout",
    "collect_states",
    "default_grid",
    "env_defaults",
    "make_env",
    "register_envs",
]
