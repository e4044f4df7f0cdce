"""Import a torch ``state_dict`` of an MLP trained on abstract observations (CleanRL and others).

An MLP that reads the ``n`` raw observation values (not the layer's ``2n``) and is imported
without a grid becomes a :class:`~sarob_audit.core.policy.PlainPolicy` (no abstraction layer)
whose observation box is the environment's.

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

On a Discrete action space the action is the ``argmax`` of the outputs (the Q values, or the
logits of a categorical policy). On a Box action space only CleanRL's deterministic actor is
imported: ``ddpg_continuous_action.py`` and ``td3_continuous_action.py`` save
``(actor.state_dict(), qf1.state_dict()[, qf2.state_dict()])``, whose actor has the keys
``fc1.*, fc2.*, fc_mu.*`` (ReLU between them, mapped to ``net.0.*, net.2.*, net.4.*``) and the
buffers ``action_scale = (high - low) / 2`` and ``action_bias = (high + low) / 2``. Its action
``tanh(fc_mu(.)) * action_scale + action_bias`` is sarob-audit's tanh-squashed action
``low + (tanh(out) + 1) / 2 * (high - low)`` (equal up to float32 rounding); the buffers are
checked against the environment's bounds. CleanRL's continuous PPO acts with a clipped Gaussian
mean, which tanh-squashed actions cannot represent exactly, so it is refused.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import torch

from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import (
    AbstractPolicy,
    ActionSpec,
    Activation,
    PlainPolicy,
    build_network,
    mlp_arch,
)
from sarob_audit.errors import CheckpointError, ConfigError
from sarob_audit.integrations.common import (
    check_input_width,
    check_widths,
    discrete_action_spec,
    env_spaces,
    input_kind,
    is_state_dict,
    linear_chain,
    observation_box,
    raw_spaces,
    read_weights_only,
    sequential_state,
)
from sarob_audit.integrations.wrapper import resolve_grid

#: The layout of CleanRL's DDPG/TD3 actor: its linear layers in order, and its two buffers.
ACTOR_LAYOUT = "CleanRL ddpg/td3_continuous_action.py (Actor)"
_ACTOR_BUFFERS = ("action_scale", "action_bias")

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
    sources: tuple[str, ...] = ()
    """Key stem of each layer (``"fc1"``) when the layers are named, not indexed."""
    layout: str | None = None
    """The script whose layout the keys follow, when known."""

    @property
    def key_mapping(self) -> dict[str, str]:
        """Each source key and the checkpoint key it becomes."""
        stems = self.sources or tuple(f"{self.prefix}{2 * j}" for j in range(len(self.layers)))
        return {
            f"{stem}.{p}": f"net.{2 * j}.{p}"
            for j, stem in enumerate(stems)
            for p in ("weight", "bias")
        }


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


def find_actor(tensors: dict[str, torch.Tensor], path: Path) -> StateDictNetwork:
    """CleanRL's DDPG/TD3 actor: ``fc1, fc2, ..., fc_mu`` in order (the buffers are checked later)."""
    stems = sorted(
        {k.rsplit(".", 1)[0] for k in tensors if re.fullmatch(r"fc\d+\.(weight|bias)", k)},
        key=lambda stem: int(stem[2:]),
    )
    stems.append("fc_mu")
    extra = set(tensors) - {f"{s}.{p}" for s in stems for p in ("weight", "bias")}
    if extra - set(_ACTOR_BUFFERS) or not all(b in tensors for b in _ACTOR_BUFFERS):
        raise ConfigError(
            f"{path.name}: fc_mu without exactly the fc1, fc2, ... layers and the action_scale "
            f"and action_bias buffers of CleanRL's DDPG/TD3 actor (extra: {sorted(extra)})"
        )
    layers = []
    for stem in stems:
        w, b = tensors.get(f"{stem}.weight"), tensors.get(f"{stem}.bias")
        if w is None or b is None or w.ndim != 2:
            raise ConfigError(f"{path.name}: {stem} is not a linear layer with a bias")
        layers.append((w, b))
    sizes = check_widths(layers, path)
    return StateDictNetwork("", tuple(sizes), tuple(layers), (), tuple(stems), ACTOR_LAYOUT)


def _actor_action(tensors, action_space: gymnasium.spaces.Box, path: Path) -> ActionSpec:
    """The tanh-squashed action of the actor, once its buffers match the environment's bounds."""
    low = torch.as_tensor(action_space.low, dtype=torch.float64)
    high = torch.as_tensor(action_space.high, dtype=torch.float64)
    for name, want in (("action_scale", (high - low) / 2), ("action_bias", (high + low) / 2)):
        got = tensors[name].detach().to(torch.float64).reshape(-1)
        if got.shape != want.shape or not torch.allclose(got, want, rtol=1e-6, atol=1e-7):
            raise ConfigError(
                f"{path.name}: the actor's {name} is {got.tolist()} but the environment's action "
                f"bounds {action_space.low.tolist()}..{action_space.high.tolist()} give "
                f"{want.tolist()}: pass the --env the model was trained on"
            )
    return ActionSpec.continuous(action_space.low, action_space.high)


def _read_state(raw: bytes, path: Path) -> tuple[dict[str, torch.Tensor], str | None]:
    """The state dict of the file; for a tuple of them (CleanRL's DDPG/TD3), the first."""
    state = read_weights_only(raw, path)
    if is_state_dict(state):
        return dict(state), None
    if isinstance(state, (tuple, list)) and state and all(is_state_dict(d) for d in state):
        return dict(
            state[0]
        ), f"the first of {len(state)} state dicts (the actor; critics left out)"
    raise CheckpointError(
        f"{path} is not a state dict of named tensors (nor a tuple of them, as CleanRL's DDPG "
        "and TD3 save)"
    )


def _activation(prefix: str, layout, activation: str | Activation | None, path: Path):
    if activation is not None:
        try:
            return Activation(activation), "given by the caller (--activation)"
        except ValueError:
            names = ", ".join(a.value for a in Activation)
            raise ConfigError(f"unknown activation {activation!r}: use one of {names}") from None
    if layout == ACTOR_LAYOUT:
        return Activation.RELU, f"the relu of {ACTOR_LAYOUT}, whose layout the keys follow"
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
) -> AbstractPolicy | PlainPolicy:
    """Turn a torch ``state_dict`` of an MLP (or CleanRL's DDPG/TD3 actor) into a policy (a
    :class:`PlainPolicy` when it reads raw observations and no ``grid`` is given).

    Args:
        path: The ``torch.save`` file of the state dict (for CleanRL, ``*.cleanrl_model``).
        env_id: The gymnasium id it was trained on (gives the action space and default grid).
        grid: The abstraction grid of training; default ``default_grid(env_id)``.
        prefix: Key prefix of the policy network (``"network"``, ``"actor"``, ``""``); found
            automatically when one network is present besides a critic, or when the keys are
            those of CleanRL's DDPG/TD3 actor (``fc1, fc2, fc_mu``).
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
    tensors, picked = _read_state(raw, path)
    obs_space, action_space = raw_spaces(env_id)
    actor = prefix is None and "fc_mu.weight" in tensors
    network = find_actor(tensors, path) if actor else find_network(tensors, path, prefix)
    plain = input_kind(network.sizes[0], obs_space.shape[0], grid, path.name) == "plain"
    if not plain:
        grid = grid if grid is not None else resolve_grid(env_id)
        _, action_space = env_spaces(env_id, grid)
    action = _action_spec(env_id, action_space, network, tensors, path)
    if not plain:
        check_input_width(network.sizes[0], grid, path.name)
    if hidden is not None and list(hidden) != list(network.sizes[1:-1]):
        raise ConfigError(
            f"{path.name}: --hidden is {list(hidden)} but the tensors have hidden widths "
            f"{list(network.sizes[1:-1])}"
        )
    act, source = _activation(network.prefix, network.layout, activation, path)
    arch = mlp_arch(network.sizes, act)
    net = build_network(arch).to(torch.float32)  # float32 whatever the default dtype
    net.load_state_dict(sequential_state(list(network.layers)), strict=True)
    info = {
        "command": command or f"sarob_audit.integrations.import_state_dict({path.name!r})",
        "imported_from": "torch state dict",
        "source_file": path.name,
        "source_sha256": hashlib.sha256(raw).hexdigest(),
        "read": picked or "the file's state dict",
        "layout": network.layout or KNOWN_PREFIXES.get(network.prefix, ("given by the prefix",))[0],
        "network_prefix": network.prefix,
        "key_mapping": network.key_mapping,
        "ignored_keys": list(network.ignored),
        "activation": act.value,
        "activation_source": source,
        "action_rule": (
            "argmax of the network outputs"
            if action.is_discrete
            else "low + (tanh(out) + 1) / 2 * (high - low) = tanh(fc_mu) * action_scale + "
            "action_bias"
        ),
        "observation_bounds": "not checked (a state dict records no observation space)",
    }
    if plain:
        info["observations"] = "raw (no abstraction layer)"
        info["observation_bounds"] = (
            "the environment's observation space (unbounded where it sets none); used only by "
            "--weights range"
        )
    build = PlainPolicy if plain else AbstractPolicy
    policy = build(
        observation_box(obs_space) if plain else grid,
        net.eval(),
        action,
        arch=arch,
        env_id=env_id,
        info=info,
    )
    return policy.eval()


def _action_spec(env_id, action_space, network: StateDictNetwork, tensors, path) -> ActionSpec:
    """Argmax actions on Discrete spaces; the actor's tanh-squashed action on a Box."""
    width = network.sizes[-1]
    if isinstance(action_space, gymnasium.spaces.Discrete) and network.layout != ACTOR_LAYOUT:
        if width != action_space.n:
            raise ConfigError(
                f"{path.name}: the network has {width} outputs but the action space "
                f"{action_space} needs {action_space.n}: pass the --env the model was trained on"
            )
        return discrete_action_spec(env_id, int(action_space.n))
    if network.layout == ACTOR_LAYOUT and isinstance(action_space, gymnasium.spaces.Box):
        if action_space.shape != (width,):
            raise ConfigError(
                f"{path.name}: the actor has {width} outputs but the action space "
                f"{action_space} needs {action_space.shape}: pass the --env the model was "
                "trained on"
            )
        return _actor_action(tensors, action_space, path)
    raise ConfigError(
        f"{path.name}: a {network.layout or 'Sequential'} network cannot act in {env_id}'s "
        f"{type(action_space).__name__} action space: argmax networks need Discrete actions, "
        "and on a Box only CleanRL's DDPG/TD3 actor (fc1, fc2, fc_mu) is imported (a clipped "
        "Gaussian mean cannot be represented exactly)"
    )
