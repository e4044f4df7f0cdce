"""Abstract observations for any RL library: a gymnasium wrapper around the grid.

:class:`AbstractionWrapper` replaces each observation ``s`` of an environment by the ``2n``
values the abstraction layer feeds the network,

    (L + k(s) g,  L + (k(s) + 1) g)          # all n lower bounds, then all n upper bounds

as float32, computed by :meth:`Grid.features` of :meth:`Grid.cell_index`, the same code the
abstraction layer, the certificates and the import use. A network trained on these
observations by any library (stable-baselines3, CleanRL, a hand-written loop) is therefore the
network part of an :class:`~sarob_audit.core.policy.AbstractPolicy` on the same grid.

>>> import gymnasium
>>> env = AbstractionWrapper(gymnasium.make("MountainCar-v0"))
>>> env.observation_space.shape
(4,)
>>> obs, _ = env.reset(seed=0)
>>> obs.dtype.name
'float32'
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium
import numpy as np

from sarob_audit.core.grid import Grid
from sarob_audit.errors import ConfigError


def abstract_observation_bounds(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Tightest float32 box holding every abstract observation of ``grid``, ``(2n,)`` each.

    A lower-bound feature takes the values ``e_0 .. e_{K-1}`` of its dimension's edges and an
    upper-bound feature ``e_1 .. e_K``, so the box is ``[e_0, e_{K-1}]`` for the first ``n``
    entries and ``[e_1, e_K]`` for the last ``n``.
    """
    lows = [e[0] for e in grid.edges] + [e[1] for e in grid.edges]
    highs = [e[-2] for e in grid.edges] + [e[-1] for e in grid.edges]
    return np.asarray(lows, dtype=np.float32), np.asarray(highs, dtype=np.float32)


def grid_from_cells(low, high, cells: int | Sequence[int]) -> Grid:
    """The grid of ``K_i`` cells per dimension over ``[L, U]``: :meth:`Grid.from_cells`.

    >>> grid_from_cells([-1.2, -0.07], [0.6, 0.07], [18, 14]).shape
    (18, 14)
    """
    return Grid.from_cells(low, high, cells)


def resolve_grid(
    env_id: str,
    granularity: float | Sequence[float] | None = None,
    low: Sequence[float] | None = None,
    high: Sequence[float] | None = None,
    *,
    cells: int | Sequence[int] | None = None,
) -> Grid:
    """The grid for ``env_id``: its default, with any of its parts overridden.

    ``cells`` (counts ``K_i``, see :func:`grid_from_cells`) replaces ``granularity``. When the
    bounds and one of the two are given the environment needs no defaults; otherwise the
    missing parts come from :func:`~sarob_audit.envs.env_defaults`.

    Raises:
        ConfigError: If a part is missing and the environment has no defaults, or both
            ``granularity`` and ``cells`` are given.
        GridError: If the resulting grid is invalid (bounds, granularity, divisibility).
    """
    from sarob_audit.envs.defaults import env_defaults

    if granularity is not None and cells is not None:
        raise ConfigError("give granularity or cells, not both")
    complete = granularity is not None or cells is not None
    if complete and low is not None and high is not None:
        d = None
    else:
        d = env_defaults(env_id)
    low = d.low if low is None else low
    high = d.high if high is None else high
    if cells is not None:
        return grid_from_cells(low, high, cells)
    return Grid(low, high, d.granularity if granularity is None else granularity)


class AbstractionWrapper(gymnasium.ObservationWrapper, gymnasium.utils.RecordConstructorArgs):
    """Observe the grid cell's ``2n`` interval bounds instead of the raw state.

    Args:
        env: An environment with a 1-D ``Box`` observation space of ``n`` dimensions.
        grid: The abstraction grid; default ``default_grid(env.spec.id)``.

    Raises:
        ConfigError: If the observation space is not a 1-D Box, the grid's dimension differs
            from it, or no grid is given and the environment has no default one.
    """

    def __init__(self, env: gymnasium.Env, grid: Grid | None = None) -> None:
        # Recording the arguments lets gymnasium rebuild the wrapped env from its spec.
        gymnasium.utils.RecordConstructorArgs.__init__(self, grid=grid)
        gymnasium.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        if not isinstance(space, gymnasium.spaces.Box) or len(space.shape) != 1:
            raise ConfigError(
                f"AbstractionWrapper needs a 1-D Box observation space, got {space}: "
                "flatten the observations first"
            )
        if grid is None:
            env_id = env.spec.id if env.spec is not None else None
            if env_id is None:
                raise ConfigError("this environment has no gymnasium id: pass grid= explicitly")
            from sarob_audit.envs.defaults import default_grid

            grid = default_grid(env_id)
        if grid.n != space.shape[0]:
            raise ConfigError(
                f"the grid has {grid.n} dimensions but the observations have {space.shape[0]}: "
                "use a grid with one (low, high, granularity) per observation dimension"
            )
        #: The grid observations are snapped to.
        self.grid = grid
        low, high = abstract_observation_bounds(grid)
        self.observation_space = gymnasium.spaces.Box(low=low, high=high, dtype=np.float32)

    def observation(self, observation) -> np.ndarray:
        """The ``(2n,)`` float32 cell bounds of one raw observation."""
        return self.grid.features(self.grid.cell_index(observation))[0]
