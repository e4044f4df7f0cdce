"""What the imports share: reading MLP weights safely, and the environment's spaces.

Used by the stable-baselines3 and the state-dict (CleanRL) imports. A torch file is read with
``torch.load(weights_only=True)`` and must be a flat dict of named tensors; an MLP is an
``nn.Sequential`` whose linear layers sit at indices 0, 2, 4, ... with a parameter-free
activation between each, so its keys are ``<prefix>0.weight``, ``<prefix>0.bias``,
``<prefix>2.weight``, ...
"""

from __future__ import annotations

import io
import pickle
import re
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import torch

from sarob_audit.core.grid import Grid
from sarob_audit.core.observation import ObservationBox
from sarob_audit.core.policy import ActionSpec
from sarob_audit.errors import CheckpointError, ConfigError

Layers = list[tuple[torch.Tensor, torch.Tensor]]


def read_weights_only(raw: bytes, path: Path, entry: str | None = None):
    """Whatever ``torch.load(weights_only=True)`` reads from ``raw`` (tensors and containers).

    Raises:
        CheckpointError: If it is not a torch file or holds a pickled Python object.
    """
    what = f"{path}: its {entry}" if entry else str(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(exc))
        if found is None:
            raise CheckpointError(
                f"{what} is not a readable torch file (corrupt, or not written by torch.save)"
            ) from None
        held = f"its {entry} holds" if entry else "it holds"
        raise CheckpointError(
            f"refusing to import {path}: {held} pickled Python objects ({found.group(1)}), "
            "which sarob-audit never unpickles"
        ) from None
    except Exception as exc:  # any other failure of the restricted loader
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{what} is not a readable torch file: {first}") from None


def is_state_dict(value) -> bool:
    """Whether ``value`` is a flat dict of named tensors."""
    return isinstance(value, dict) and all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in value.items()
    )


def read_tensor_file(raw: bytes, path: Path, entry: str | None = None) -> dict[str, torch.Tensor]:
    """The state dict in ``raw`` (the file ``path``, or its zip entry ``entry``).

    Raises:
        CheckpointError: If it is not a torch file, holds a pickled Python object, or is not a
            flat dict of named tensors.
    """
    state = read_weights_only(raw, path, entry)
    if not is_state_dict(state):
        what = f"{path}: its {entry}" if entry else str(path)
        raise CheckpointError(f"{what} is not a state dict of named tensors")
    return dict(state)


def linear_chain(tensors: dict, prefix: str, path: Path) -> Layers:
    """The ``(weight, bias)`` pairs of an ``nn.Sequential`` of linear layers and activations.

    The linear layers sit at indices 0, 2, 4, ... (a parameter-free activation between each).
    """
    found: dict[int, dict[str, torch.Tensor]] = {}
    for name, tensor in tensors.items():
        if not name.startswith(prefix):
            continue
        index, _, param = name[len(prefix) :].partition(".")
        if not index.isdigit() or param not in ("weight", "bias"):
            raise ConfigError(f"{path.name}: unexpected tensor {name!r} in {prefix.rstrip('.')}")
        found.setdefault(int(index), {})[param] = tensor
    indices = sorted(found)
    if indices != list(range(0, 2 * len(indices), 2)):
        raise ConfigError(
            f"{path.name}: {prefix.rstrip('.')} has layers at {indices}, not the linear layers "
            "at 0, 2, 4, ... of an MLP with parameter-free activations"
        )
    layers = []
    for i in indices:
        if set(found[i]) != {"weight", "bias"} or found[i]["weight"].ndim != 2:
            raise ConfigError(f"{path.name}: layer {prefix}{i} is not a linear layer with a bias")
        layers.append((found[i]["weight"], found[i]["bias"]))
    return layers


def check_widths(layers: Layers, path: Path) -> list[int]:
    """MLP widths ``[in, h_1, ..., out]`` of consecutive linear layers, checked to chain."""
    sizes = [int(layers[0][0].shape[1])]
    for j, (w, b) in enumerate(layers):
        if w.shape[1] != sizes[-1] or b.shape != (w.shape[0],):
            raise ConfigError(
                f"{path.name}: linear layer {j} has weight {tuple(w.shape)} and bias "
                f"{tuple(b.shape)}, which do not follow from the previous width {sizes[-1]}"
            )
        sizes.append(int(w.shape[0]))
    return sizes


def sequential_state(layers: Layers) -> dict[str, torch.Tensor]:
    """The layers as the float32 state dict of ``build_network`` (keys ``0.weight``, ...)."""
    state = {}
    for j, (w, b) in enumerate(layers):
        state[f"{2 * j}.weight"] = w.detach().to(torch.float32).clone()
        state[f"{2 * j}.bias"] = b.detach().to(torch.float32).clone()
    return state


#: Observation bounds at or beyond this magnitude count as unbounded (gymnasium writes
#: ``finfo(float32).max`` for "no bound", as CartPole's velocities do).
UNBOUNDED = 1e30


def raw_spaces(env_id: str) -> tuple[gymnasium.spaces.Box, gymnasium.Space]:
    """The observation and action space of ``env_id``; the observations must be a 1-D Box."""
    from sarob_audit.envs.defaults import make_env

    env = make_env(env_id)
    try:
        obs_space, action_space = env.observation_space, env.action_space
    finally:
        env.close()
    if not isinstance(obs_space, gymnasium.spaces.Box) or len(obs_space.shape) != 1:
        raise ConfigError(f"{env_id} observes {obs_space}: only 1-D Box observations are supported")
    return obs_space, action_space


def observation_box(obs_space: gymnasium.spaces.Box) -> ObservationBox:
    """The :class:`ObservationBox` of a 1-D Box space (``None`` where it sets no bound)."""
    low = [None if abs(v) >= UNBOUNDED else float(v) for v in np.asarray(obs_space.low, float)]
    high = [None if abs(v) >= UNBOUNDED else float(v) for v in np.asarray(obs_space.high, float)]
    return ObservationBox.vector(obs_space.shape[0], low, high)


def input_kind(width: int, n: int, grid, source: str) -> str:
    """``"plain"`` for a network on the ``n`` raw observation values, ``"layer"`` for one on the
    abstraction layer's ``2n``; refuses a grid given for a raw-observation network."""
    if width == n:
        if grid is not None:
            raise ConfigError(
                f"{source} reads the {n} raw observation values, so it is imported as a plain "
                "policy (no abstraction layer): drop --granularity, --cells, --low and --high"
            )
        return "plain"
    return "layer"


def env_spaces(env_id: str, grid: Grid) -> tuple[gymnasium.spaces.Box, gymnasium.Space]:
    """The observation and action space of ``env_id``, its observations checked against ``grid``.

    Raises:
        ConfigError: If the environment does not observe a 1-D Box of ``grid.n`` values.
    """
    from sarob_audit.envs.defaults import make_env

    env = make_env(env_id)
    try:
        obs_space, action_space = env.observation_space, env.action_space
    finally:
        env.close()
    if not isinstance(obs_space, gymnasium.spaces.Box) or obs_space.shape != (grid.n,):
        raise ConfigError(
            f"{env_id} observes {obs_space}, which does not match the {grid.n}-D grid: pass "
            "a grid with one dimension per observation"
        )
    return obs_space, action_space


def discrete_action_spec(env_id: str, n: int) -> ActionSpec:
    """``n`` argmax actions, named as the environment's defaults name them (if they do)."""
    from sarob_audit.envs.defaults import DEFAULTS

    labels = DEFAULTS[env_id].action_labels if env_id in DEFAULTS else None
    return ActionSpec.discrete(n, labels if labels is not None and len(labels) == n else None)


def check_input_width(width: int, grid: Grid, source: str) -> None:
    """The network must read the layer's ``2n`` values (``n`` means raw observations)."""
    n = grid.n
    if width != 2 * n:
        hint = (
            ": it was trained on raw observations, import it without a grid (a plain policy)"
            if width == n
            else ""
        )
        raise ConfigError(
            f"{source}: the network takes {width} inputs but the grid's abstraction "
            f"layer gives 2n = {2 * n} (n = {n}){hint}"
        )


def record_state_std(policy, env_id: str, *, episodes: int = 10, seed: int = 0) -> dict | None:
    """The ``policy.info["state_std"]`` entry from seeded greedy rollouts of ``policy``.

    Episode ``i`` is reset with ``seed + i``; the std is per dimension over every visited
    state (what ``--weights std`` measures in). ``None`` for ``episodes = 0``.
    """
    import numpy as np

    from sarob_audit.envs.rollout import collect_states

    if episodes <= 0:
        return None
    roll = collect_states(policy, env_id, episodes=episodes, seed=seed)
    states = np.asarray(roll.states, dtype=np.float64).reshape(len(roll.states), -1)
    return {
        "values": [float(v) for v in states.std(axis=0)],
        "states": int(len(states)),
        "source": f"seeded greedy rollouts at import: {episodes} episodes, seeds {seed}-"
        f"{seed + episodes - 1}",
    }
