"""Bridges to other RL libraries: train anywhere on abstract observations, audit here.

* :class:`AbstractionWrapper` (:mod:`~sarob_audit.integrations.wrapper`): a gymnasium wrapper
  that hands any training library the abstraction layer's ``2n`` cell bounds as observations.
* :func:`import_sb3` (:mod:`~sarob_audit.integrations.sb3`): turn a stable-baselines3 DQN or PPO
  ``.zip`` trained on those observations into a sarob-audit checkpoint, without unpickling
  anything (stable-baselines3 itself is not needed for the import).
* :func:`import_state_dict` (:mod:`~sarob_audit.integrations.state_dict`): the same for a torch
  ``state_dict`` of an MLP, such as the files CleanRL's DQN and PPO scripts save.
"""

from sarob_audit.integrations.sb3 import Sb3Algorithm, Sb3Archive, import_sb3, read_archive
from sarob_audit.integrations.state_dict import import_state_dict
from sarob_audit.integrations.wrapper import (
    AbstractionWrapper,
    abstract_observation_bounds,
    grid_from_cells,
    resolve_grid,
)

__all__ = [
    "AbstractionWrapper",
    "Sb3Algorithm",
    "Sb3Archive",
    "abstract_observation_bounds",
    "grid_from_cells",
    "import_sb3",
    "import_state_dict",
    "read_archive",
    "resolve_grid",
]
