"""Import a torch ``state_dict`` of an MLP trained on abstract observations (CleanRL and others).

A state dict records tensors, not the architecture, so the import reads the layer widths from
the tensor shapes and takes the activation from the caller (or from the layout CleanRL's scripts
use). The file is read with ``torch.load(weights_only=True)``.

The network is one ``nn.Sequential`` of linear layers with a parameter-free activation between
each, whose keys are ``<prefix><index>.weight`` and ``<prefix><index>.bias`` at indices 0, 2, 4, ...
They map onto the checkpoint's MLP as ``<prefix>0.* -> net.0.*``, ``<prefix>2.* -> net.2.*``, ...:

* CleanRL ``dqn.py`` saves ``q_network.state_dict()``: keys ``network.0.*``, ``network.2.*``,
  ``network.4.*``; ReLU.
* CleanRL ``ppo.py`` saves ``agent.state_dict()``: keys ``actor.0.*``, ``actor.2.*``,
  ``actor.4.*``; Tanh. The ``critic.*`` keys are ignored.
* A bare ``nn.Sequential`` saves ``0.*``, ``2.*``, ...; its activation must be given.

The action is the ``argmax`` of the network's outputs (the Q values, or the logits of a
categorical policy), so only Discrete action spaces are imported: CleanRL's continuous PPO acts
with a clipped Gaussian mean, which sarob-audit's tanh-squashed actions cannot represent exactly.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import torch

from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import AbstractPolicy, Activation, build_network, mlp_arch
from sarob_audit.errors import CheckpointError, ConfigError
from sarob_audit.integrations.common import (
    check_input_width,
    check_widths,
    discrete_action_spec,
    env_spaces,
    linear_chain,
    read_tensor_file,
    sequential_state,
)
from sarob_audit.integrations.wrapper import resolve_grid

#: Known network prefixes: who writes them, and the activation those scripts use.
KNOWN_PREFIXES: dict[str, tuple[str, Activation]] = {
    "network.": ("CleanRL dqn.py (QNetwork.network)", Activation.RELU),
    "actor.": ("CleanRL ppo.py (Agent.actor)", Activation.TANH),
}
#: Networks a file may carry beside the policy, which the import leaves out.
IGNORED_PREFIXES = ("critic.", "target_network.")

_LAYER_KEY = re.compile(r"^(.*?)(\d+)\.(weight|bias)$")


@dataclass(frozen=True)
class StateDictNetwork:
    """The policy MLP found in a state dict."""

    prefix: str
    """Key prefix of the network's ``nn.Sequential`` (``""`` for a bare one)."""
    sizes: tuple[int, ...]
    """MLP widths ``(in, h_1, ..., out)``."""
    layers: tuple[tuple[torch.Tensor, torch.Tensor], ...]
    """``(weight, bias)`` of each linear layer, first to last."""
    ignored: tuple[str, ...]
    """Keys of the file that are not part of the policy network."""


def _prefixes(tensors: dict[str, torch.Tensor]) -> list[str]:
    found = {m.group(1) for k in tensors if (m := _LAYER_KEY.match(k))}
    return sorted(found)


def find_network(
    tensors: dict[str, torch.Tensor], path: Path, prefix: str | None
) -> StateDictNetwork:
    """The policy MLP under ``prefix``, or under the one candidate prefix when ``None``.

    Raises:
        ConfigError: If no prefix or several fit, or the keys under it are not an MLP.
    """
    if prefix is None:
        candidates = [p for p in _prefixes(tensors) if not p.startswith(IGNORED_PREFIXES)]
        if len(candidates) != 1:
            shown = ", ".join(repr(p.rstrip(".")) for p in candidates) or "none"
            raise ConfigError(
                f"{path.name}: cannot tell which network is the policy (linear layers under "
                f"{shown}): pass --prefix"
            )
        prefix = candidates[0]
    elif prefix and not prefix.endswith("."):
        prefix += "."
    layers = linear_chain(tensors, prefix, path)
    if not layers:
        raise ConfigError(
            f"{path.name} has no linear layers under the prefix {prefix!r} (keys like "
            f"{prefix}0.weight): prefixes found: {', '.join(map(repr, _prefixes(tensors))) or 'none'}"
        )
    for name, tensor in sorted(tensors.items()):
        if name.startswith(prefix) and (
            not torch.is_floating_point(tensor) or not torch.isfinite(tensor).all()
        ):
            raise CheckpointError(
                f"{path.name}: tensor {name!r} is not finite floating point ({tensor.dtype})"
            )
    ignored = tuple(sorted(k for k in tensors if not k.startswith(prefix))) if prefix else ()
    sizes = check_widths(layers, path)
    return StateDictNetwork(prefix, tuple(sizes), tuple(layers), ignored)


def _activation(prefix: str, activation: str | Activation | None, path: Path):
    if activation is not None:
        try:
            return Activation(activation), "given by the caller (--activation)"
        except ValueError:
            names = ", ".join(a.value for a in Activation)
            raise ConfigError(f"unknown activation {activation!r}: use one of {names}") from None
    if prefix in KNOWN_PREFIXES:
        script, act = KNOWN_PREFIXES[prefix]
        return act, f"the {act.value} of {script}, whose layout the keys follow"
    raise ConfigError(
        f"{path.name}: a state dict does not record its activation and {prefix.rstrip('.')!r} "
        "is not a known layout: pass --activation (relu, tanh, elu, gelu or silu)"
    )


def import_state_dict(
    path: str | Path,
    env_id: str,
    grid: Grid | None = None,
    *,
    prefix: str | None = None,
    hidden: list[int] | None = None,
    activation: str | Activation | None = None,
    command: str | None = None,
) -> AbstractPolicy:
    """Turn a torch ``state_dict`` of a discrete-action MLP into an :class:`AbstractPolicy`.

    Args:
        path: The ``torch.save`` file of the state dict (for CleanRL, ``*.cleanrl_model``).
        env_id: The gymnasium id it was trained on (gives the action space and default grid).
        grid: The abstraction grid of training; default ``default_grid(env_id)``.
        prefix: Key prefix of the policy network (``"network"``, ``"actor"``, ``""``); found
            automatically when one network is present besides a critic.
        hidden: The hidden widths, checked against the tensors when given.
        activation: The activation between layers; default from a known layout.
        command: The command line to record in the provenance.

    Raises:
        CheckpointError: If the file is unreadable, unsafe or its tensors malformed.
        ConfigError: If the network does not fit the environment, the grid or ``hidden``.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"state dict not found: {path}")
    raw = path.read_bytes()
    tensors = read_tensor_file(raw, path)
    grid = grid if grid is not None else resolve_grid(env_id)
    _, action_space = env_spaces(env_id, grid)
    if not isinstance(action_space, gymnasium.spaces.Discrete):
        raise ConfigError(
            f"{env_id} has a {type(action_space).__name__} action space: the state-dict import "
            "takes argmax policies on Discrete actions only (a clipped Gaussian mean cannot be "
            "represented exactly)"
        )
    network = find_network(tensors, path, prefix)
    check_input_width(network.sizes[0], grid, path.name)
    if hidden is not None and list(hidden) != list(network.sizes[1:-1]):
        raise ConfigError(
            f"{path.name}: --hidden is {list(hidden)} but the tensors have hidden widths "
            f"{list(network.sizes[1:-1])}"
        )
    if network.sizes[-1] != action_space.n:
        raise ConfigError(
            f"{path.name}: the network has {network.sizes[-1]} outputs but the action space "
            f"{action_space} needs {action_space.n}: pass the --env the model was trained on"
        )
    act, source = _activation(network.prefix, activation, path)
    arch = mlp_arch(network.sizes, act)
    net = build_network(arch).to(torch.float32)  # float32 whatever the default dtype
    net.load_state_dict(sequential_state(list(network.layers)), strict=True)
    info = {
        "command": command or f"sarob_audit.integrations.import_state_dict({path.name!r})",
        "imported_from": "torch state dict",
        "source_file": path.name,
        "source_sha256": hashlib.sha256(raw).hexdigest(),
        "layout": KNOWN_PREFIXES.get(network.prefix, ("given by the prefix",))[0],
        "network_prefix": network.prefix,
        "key_mapping": {
            f"{network.prefix}{2 * j}.{p}": f"net.{2 * j}.{p}"
            for j in range(len(network.layers))
            for p in ("weight", "bias")
        },
        "ignored_keys": list(network.ignored),
        "activation": act.value,
        "activation_source": source,
        "action_rule": "argmax of the network outputs",
        "observation_bounds": "not checked (a state dict records no observation space)",
    }
    policy = AbstractPolicy(
        grid,
        net.eval(),
        discrete_action_spec(env_id, int(action_space.n)),
        arch=arch,
        env_id=env_id,
        info=info,
    )
    return policy.eval()
