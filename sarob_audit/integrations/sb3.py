"""Import stable-baselines3 DQN and PPO models, never unpickling anything.

A stable-baselines3 model file (what ``model.save("x.zip")`` writes) is a zip archive with

* ``policy.pth``: the policy's ``state_dict``, a torch file of plain tensors. It is read with
  ``torch.load(weights_only=True)``, whose restricted unpickler refuses any Python object.
* ``data``: a JSON document of the model's settings. stable-baselines3 stores each value that
  JSON cannot hold (classes, spaces, schedules) as ``{":type:": ..., ":serialized:": <base64
  cloudpickle>, <readable copy of its first-level fields>}``. The ``":serialized:"`` payloads are
  never decoded; only plain JSON values and the readable copies are used.
* other entries (optimizer state, ``pytorch_variables.pth``, system info), which are not read,
  except the plain-text ``_stable_baselines3_version``.

The deterministic policy of a model trained on
:class:`~sarob_audit.integrations.wrapper.AbstractionWrapper` observations becomes the network of
an :class:`~sarob_audit.core.policy.AbstractPolicy` on the same grid:

=====================  ===========================================  ==========================
model                  network (linear layers, activation between)  action
=====================  ===========================================  ==========================
DQN, Discrete          ``q_net.q_net.*``                            ``argmax Q``
PPO, Discrete          ``mlp_extractor.policy_net.*, action_net``   ``argmax`` of the logits
PPO, Box, gSDE with    ``mlp_extractor.policy_net.*, action_net``   ``low + (tanh(mean) + 1) / 2
``squash_output``                                                   * (high - low)``
=====================  ===========================================  ==========================

PPO on a Box action space *without* ``squash_output`` acts with its Gaussian mean clipped to
the action bounds; an abstraction-layer policy's continuous actions are tanh-squashed, which
cannot represent a clip exactly, so such a model on abstract observations is refused rather than
imported approximately.

A model trained on the **raw** observations (its network reads the ``n`` observation values, not
the layer's ``2n``) becomes a :class:`~sarob_audit.core.policy.PlainPolicy` (no abstraction
layer, no grid) with the same action rules, plus the clipped mean: PPO on a Box without
``squash_output`` acts with ``clip(mean, low, high)`` (``ActionSpec.squash == "clip"``), as
``model.predict(obs, deterministic=True)`` does. Its observation box is the environment's
(unbounded where it sets none). Architectures are
read from the tensor shapes (and checked against a readable ``net_arch``); the activation comes
from sb3's readable copy of ``policy_kwargs["activation_fn"]`` or, when none is recorded, from
the algorithm's default (ReLU for DQN, Tanh for PPO), and the provenance says which.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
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
    linear_chain,
    observation_box,
    raw_spaces,
    read_tensor_file,
    sequential_state,
)
from sarob_audit.integrations.observation_box import check_declared_box
from sarob_audit.integrations.wrapper import resolve_grid

#: Key under which stable-baselines3 stores a base64 cloudpickle payload (never decoded here).
SERIALIZED = ":serialized:"
#: Key holding the ``str(type(value))`` of a pickled value.
TYPE = ":type:"

#: torch.nn activation class names an import accepts, and what they become.
TORCH_ACTIVATIONS: dict[str, Activation] = {
    "ReLU": Activation.RELU,
    "Tanh": Activation.TANH,
    "ELU": Activation.ELU,
    "GELU": Activation.GELU,
    "SiLU": Activation.SILU,
}

_FLATTEN = "stable_baselines3.common.torch_layers.FlattenExtractor"
_CLASS_TEXT = re.compile(r"<class '([\w.]+)'>")


class Sb3Algorithm(str, Enum):
    """The stable-baselines3 algorithms whose models can be imported."""

    DQN = "DQN"
    PPO = "PPO"

    @property
    def default_activation(self) -> Activation:
        """The activation sb3 uses when ``policy_kwargs`` names none."""
        return Activation.RELU if self is Sb3Algorithm.DQN else Activation.TANH


@dataclass(frozen=True)
class Sb3Archive:
    """The safely readable contents of a stable-baselines3 model zip."""

    path: Path
    """The zip file."""
    sha256: str
    """SHA-256 of the zip file's bytes."""
    data: dict[str, Any]
    """The ``data`` entry as JSON; pickled values stay undecoded base64 text."""
    tensors: dict[str, torch.Tensor]
    """The ``policy.pth`` state dict, read with ``weights_only=True``."""
    sb3_version: str | None
    """The ``_stable_baselines3_version`` entry, or ``None`` when absent."""

    def readable(self, key: str) -> dict[str, Any]:
        """The readable fields of a setting: the value itself if plain JSON, else sb3's copy."""
        value = self.data.get(key)
        if not isinstance(value, dict):
            return {}
        return {k: v for k, v in value.items() if k not in (SERIALIZED, TYPE)}

    def is_pickled(self, key: str) -> bool:
        """Whether the setting ``key`` is stored as a pickle (whose payload is never read)."""
        value = self.data.get(key)
        return isinstance(value, dict) and SERIALIZED in value

    def type_name(self, key: str) -> str | None:
        """Class name recorded for a pickled setting, e.g. ``"Discrete"``; ``None`` if absent."""
        value = self.data.get(key)
        text = value.get(TYPE) if isinstance(value, dict) else None
        match = _CLASS_TEXT.fullmatch(text.strip()) if isinstance(text, str) else None
        return match.group(1).rsplit(".", 1)[-1] if match else None


# ---------------------------------------------------------------------------- reading the zip
def read_archive(path: str | Path) -> Sb3Archive:
    """Read a stable-baselines3 model zip without unpickling anything.

    Raises:
        CheckpointError: If the file is missing, not a zip, lacks ``data`` or ``policy.pth``,
            or ``policy.pth`` holds anything but tensors.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"stable-baselines3 model not found: {path}")
    raw = path.read_bytes()
    try:
        archive = zipfile.ZipFile(io.BytesIO(raw))
    except zipfile.BadZipFile:
        raise CheckpointError(
            f"{path} is not a zip archive: a stable-baselines3 model is the .zip that "
            "model.save() writes"
        ) from None
    with archive:
        names = set(archive.namelist())
        for entry in ("data", "policy.pth"):
            if entry not in names:
                raise CheckpointError(
                    f"{path} has no '{entry}' entry: not a stable-baselines3 model archive"
                )
        data = _read_data(archive, path)
        tensors = read_tensor_file(archive.read("policy.pth"), path, "policy.pth")
        version = None
        if "_stable_baselines3_version" in names:
            version = archive.read("_stable_baselines3_version").decode("utf-8", "replace").strip()
    return Sb3Archive(path, hashlib.sha256(raw).hexdigest(), data, tensors, version or None)


def _read_data(archive: zipfile.ZipFile, path: Path) -> dict:
    try:
        data = json.loads(archive.read("data").decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: its 'data' entry is not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: its 'data' entry is not a JSON object")
    return data


# --------------------------------------------------------------------------- what the model is
def detect_algorithm(archive: Sb3Archive) -> Sb3Algorithm:
    """DQN or PPO, from the tensor names and the model's plain settings.

    Raises:
        ConfigError: For any other algorithm or policy family.
    """
    module = archive.readable("policy_class").get("__module__")
    if isinstance(module, str) and not module.startswith("stable_baselines3."):
        raise ConfigError(
            f"{archive.path.name}: its policy class comes from {module!r}; only "
            "stable-baselines3's own DQN and PPO policies can be imported"
        )
    names = archive.tensors.keys()
    if any(k.startswith("q_net.") for k in names):
        return Sb3Algorithm.DQN
    if any(k.startswith("action_net.") for k in names):
        if "clip_range" in archive.data and "n_epochs" in archive.data:
            return Sb3Algorithm.PPO
        raise ConfigError(
            f"{archive.path.name} is an actor-critic model without PPO's clip_range and n_epochs "
            "settings (A2C?): only DQN and PPO models can be imported"
        )
    if any(k.startswith(("actor.", "critic.")) for k in names):
        raise ConfigError(
            f"{archive.path.name} has actor/critic tensors (SAC, TD3 or DDPG): only DQN and PPO "
            "models can be imported"
        )
    sample = ", ".join(sorted(names)[:3]) or "none"
    raise ConfigError(
        f"{archive.path.name}: unrecognised policy tensors ({sample}): only DQN and PPO "
        "MlpPolicy models can be imported"
    )


#: Tensor name prefixes per algorithm: those the policy is built from, and those it ignores
#: (the target network, the value function and the exploration noise).
_PREFIXES: dict[Sb3Algorithm, tuple[tuple[str, ...], tuple[str, ...]]] = {
    Sb3Algorithm.DQN: (("q_net.q_net.",), ("q_net_target.q_net.",)),
    Sb3Algorithm.PPO: (
        ("mlp_extractor.policy_net.", "action_net."),
        ("mlp_extractor.value_net.", "value_net.", "log_std"),
    ),
}


def _check_tensor_names(archive: Sb3Archive, algorithm: Sb3Algorithm) -> None:
    used, ignored = _PREFIXES[algorithm]
    for name, tensor in sorted(archive.tensors.items()):
        if "features_extractor" in name:
            raise ConfigError(
                f"{archive.path.name} has a features extractor with weights ({name}): only "
                "MlpPolicy models on flat Box observations can be imported, not CNN or custom "
                "extractors"
            )
        if not name.startswith(used + ignored):
            raise ConfigError(
                f"{archive.path.name}: unexpected tensor {name!r} for a {algorithm.value} "
                "MlpPolicy: only the default MLP policy can be imported"
            )
        if not torch.is_floating_point(tensor) or not torch.isfinite(tensor).all():
            raise CheckpointError(
                f"{archive.path.name}: tensor {name!r} is not finite floating point "
                f"({tensor.dtype})"
            )


def _single_linear(tensors: dict, prefix: str, path: Path) -> tuple[torch.Tensor, torch.Tensor]:
    w, b = tensors.get(f"{prefix}weight"), tensors.get(f"{prefix}bias")
    extra = [
        k for k in tensors if k.startswith(prefix) and k not in (f"{prefix}weight", f"{prefix}bias")
    ]
    if w is None or b is None or w.ndim != 2 or extra:
        raise ConfigError(
            f"{path.name}: {prefix.rstrip('.')} is not a single linear layer with a bias"
        )
    return w, b


# ------------------------------------------------------------------------- settings of the MLP
@dataclass(frozen=True)
class Sb3Network:
    """The deterministic policy network found in an archive, in sarob-audit's terms."""

    algorithm: Sb3Algorithm
    """Which algorithm trained it."""
    sizes: tuple[int, ...]
    """MLP widths ``(in, h_1, ..., out)``."""
    activation: Activation
    """Activation between the linear layers."""
    activation_source: str
    """Where the activation was read from (or that it is the algorithm's default)."""
    layers: tuple[tuple[torch.Tensor, torch.Tensor], ...]
    """``(weight, bias)`` of each linear layer, first to last."""
    continuous: bool
    """Whether the output is a continuous action (PPO on a Box)."""
    action_rule: str
    """How an output becomes the action, in words."""
    squashed: bool = True
    """Continuous: tanh-squashed (gSDE with ``squash_output``) rather than clipped."""

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The layers as the state dict of :func:`build_network` of :attr:`arch`."""
        return sequential_state(list(self.layers))

    @property
    def arch(self) -> dict:
        return mlp_arch(self.sizes, self.activation)


def _policy_kwargs(archive: Sb3Archive) -> tuple[dict, bool]:
    """The readable ``policy_kwargs`` and whether they are stored as a pickle."""
    raw = archive.data.get("policy_kwargs")
    if raw is None:
        return {}, False
    if not isinstance(raw, dict):
        return {}, True
    return archive.readable("policy_kwargs"), archive.is_pickled("policy_kwargs")


def _activation(archive: Sb3Archive, algorithm: Sb3Algorithm) -> tuple[Activation, str]:
    kwargs, pickled = _policy_kwargs(archive)
    text = kwargs.get("activation_fn")
    if text is not None:
        match = _CLASS_TEXT.fullmatch(str(text).strip())
        qualname = match.group(1) if match else ""
        name = qualname.rsplit(".", 1)[-1]
        if not qualname.startswith("torch.nn.") or name not in TORCH_ACTIVATIONS:
            raise ConfigError(
                f"{archive.path.name}: activation_fn {text!r} is not supported: use one of "
                f"{', '.join(f'nn.{n}' for n in TORCH_ACTIVATIONS)}"
            )
        return TORCH_ACTIVATIONS[name], "sb3's readable copy of policy_kwargs['activation_fn']"
    default = algorithm.default_activation
    if pickled:
        return default, (
            f"assumed to be the {algorithm.value} default: policy_kwargs is stored pickled with "
            "no readable activation_fn"
        )
    return default, f"the {algorithm.value} default; policy_kwargs sets no activation_fn"


def _check_kwargs(archive: Sb3Archive, algorithm: Sb3Algorithm, hidden: list[int]) -> None:
    kwargs, _ = _policy_kwargs(archive)
    extractor = kwargs.get("features_extractor_class")
    if extractor is not None and _FLATTEN not in str(extractor):
        raise ConfigError(
            f"{archive.path.name}: features extractor {extractor!r} is not supported: only the "
            "default FlattenExtractor of MlpPolicy can be imported"
        )
    net_arch = kwargs.get("net_arch")
    if algorithm is Sb3Algorithm.PPO and isinstance(net_arch, dict):
        net_arch = net_arch.get("pi")
    if isinstance(net_arch, list) and all(isinstance(v, int) for v in net_arch):
        if list(net_arch) != hidden:
            raise CheckpointError(
                f"{archive.path.name}: policy_kwargs.net_arch is {net_arch} but the tensors have "
                f"hidden widths {hidden}"
            )


def _setting(archive: Sb3Archive, kwargs: dict, key: str):
    value = kwargs.get(key, archive.data.get(key))
    return value if isinstance(value, bool) else None


def extract_network(
    archive: Sb3Archive, action_space: gymnasium.Space, *, allow_clip: bool = False
) -> Sb3Network:
    """The deterministic policy network of a DQN or PPO archive acting in ``action_space``.

    ``allow_clip`` accepts a continuous PPO without ``squash_output`` (its action is the clipped
    mean), which only a plain policy can represent.

    Raises:
        ConfigError: For an unsupported algorithm, policy, action space or activation.
        CheckpointError: For tensors that do not form the expected MLP.
    """
    algorithm = detect_algorithm(archive)
    _check_action_space_type(archive, action_space)
    _check_tensor_names(archive, algorithm)
    t, path = archive.tensors, archive.path
    if algorithm is Sb3Algorithm.DQN:
        layers = linear_chain(t, "q_net.q_net.", path)
        if not layers:
            raise ConfigError(f"{path.name}: the DQN has no q_net.q_net layers")
        continuous, rule = False, "argmax of the Q values"
    else:
        layers = linear_chain(t, "mlp_extractor.policy_net.", path)
        layers.append(_single_linear(t, "action_net.", path))
        continuous = isinstance(action_space, gymnasium.spaces.Box)
        if continuous and _is_squashed(archive):
            rule = "low + (tanh(mean) + 1) / 2 * (high - low) (gSDE with squash_output)"
        elif continuous:
            if not allow_clip:
                _check_squashed(archive, path)
            rule = "clip(mean, low, high) (sb3's deterministic action without squash_output)"
        else:
            rule = "argmax of the action logits (sb3: argmax of their softmax)"
    sizes = check_widths(layers, path)
    _check_kwargs(archive, algorithm, sizes[1:-1])
    _check_outputs(algorithm, sizes[-1], action_space, continuous, "log_std" in t, path)
    activation, source = _activation(archive, algorithm)
    squashed = not continuous or _is_squashed(archive)
    return Sb3Network(
        algorithm, tuple(sizes), activation, source, tuple(layers), continuous, rule, squashed
    )


def _is_squashed(archive: Sb3Archive) -> bool:
    kwargs, _ = _policy_kwargs(archive)
    return bool(_setting(archive, kwargs, "use_sde") and _setting(archive, kwargs, "squash_output"))


def _check_squashed(archive: Sb3Archive, path: Path) -> None:
    if _is_squashed(archive):
        return
    raise ConfigError(
        f"{path.name}: PPO on a continuous action space acts with its Gaussian mean clipped to "
        "the action bounds, which an abstraction-layer policy's tanh-squashed actions cannot "
        "represent exactly: train with use_sde=True and policy_kwargs=dict(squash_output=True) "
        "(imported exactly), or on raw observations (imported as a plain policy)"
    )


def _check_action_space_type(archive: Sb3Archive, action_space: gymnasium.Space) -> None:
    recorded = archive.type_name("action_space")
    actual = type(action_space).__name__
    if recorded is not None and recorded != actual:
        raise ConfigError(
            f"{archive.path.name} acts in a {recorded} action space but the environment's is "
            f"{actual}: pass the --env the model was trained on"
        )
    if not isinstance(action_space, (gymnasium.spaces.Discrete, gymnasium.spaces.Box)):
        raise ConfigError(
            f"action space {action_space} is not supported: only Discrete (DQN, PPO) and "
            "1-D Box (PPO) actions can be imported"
        )


def _check_outputs(algorithm, width, action_space, continuous, has_log_std, path) -> None:
    if isinstance(action_space, gymnasium.spaces.Discrete):
        expected = int(action_space.n)
        if has_log_std:
            raise ConfigError(
                f"{path.name} has a Gaussian log_std but the action space is Discrete"
            )
    else:
        if len(action_space.shape) != 1 or not has_log_std or algorithm is Sb3Algorithm.DQN:
            raise ConfigError(f"{path.name} does not match the 1-D Box action space {action_space}")
        expected = int(action_space.shape[0])
    if width != expected:
        raise ConfigError(
            f"{path.name}: the network has {width} outputs but the action space {action_space} "
            f"needs {expected}: pass the --env the model was trained on"
        )


# --------------------------------------------------------------------------------- the import
def _parse_array_text(text) -> np.ndarray | None:
    """``"[-1.2  0.5]"`` (numpy's ``str`` of a 1-D array) -> array; ``None`` if not that form."""
    if not isinstance(text, str) or "..." in text:
        return None
    try:
        return np.asarray([float(v) for v in text.strip().strip("[]").split()], dtype=np.float64)
    except ValueError:
        return None


def _check_observations(archive: Sb3Archive, grid: Grid, width: int) -> str:
    """Check the network input against the grid; return how the bounds were checked.

    The declared observation box may be looser than the wrapper's (see
    :mod:`~sarob_audit.integrations.observation_box`); only a contradiction is refused.
    """
    n = grid.n
    check_input_width(width, grid, archive.path.name)
    kind = archive.type_name("observation_space")
    if kind is not None and kind != "Box":
        raise ConfigError(
            f"{archive.path.name} was trained on a {kind} observation space, not a Box"
        )
    space = archive.readable("observation_space")
    low, high = _parse_array_text(space.get("low")), _parse_array_text(space.get("high"))
    if low is None or high is None or low.shape != (2 * n,) or high.shape != (2 * n,):
        return "not checked (the model records no readable observation bounds)"
    return check_declared_box(low, high, grid, archive.path.name).describe()


def import_sb3(
    path: str | Path,
    env_id: str,
    grid: Grid | None = None,
    *,
    command: str | None = None,
) -> AbstractPolicy | PlainPolicy:
    """Turn a stable-baselines3 DQN or PPO model zip into a sarob-audit policy.

    Args:
        path: The ``.zip`` written by ``model.save``, of a default ``MlpPolicy``. A model
            trained on :class:`~sarob_audit.integrations.wrapper.AbstractionWrapper`
            observations of ``grid`` becomes an :class:`AbstractPolicy`; one trained on the raw
            observations becomes a :class:`PlainPolicy` (give no ``grid`` then).
        env_id: The gymnasium id it was trained on (gives the action space and default grid).
        grid: The abstraction grid of training; default ``default_grid(env_id)``.
        command: The command line to record in the provenance.

    Raises:
        CheckpointError: If the file is unreadable, unsafe or its tensors malformed.
        ConfigError: If the model is not an importable DQN/PPO MLP for this env and grid.
    """
    archive = read_archive(path)
    obs_space, action_space = raw_spaces(env_id)
    network = extract_network(archive, action_space, allow_clip=True)
    if input_kind(network.sizes[0], obs_space.shape[0], grid, archive.path.name) == "plain":
        return _import_plain(archive, env_id, obs_space, action_space, network, command)
    if not network.squashed:
        _check_squashed(archive, archive.path)
    grid = grid if grid is not None else resolve_grid(env_id)
    _, action_space = env_spaces(env_id, grid)
    bounds_check = _check_observations(archive, grid, network.sizes[0])
    # float32 whatever torch's default dtype: the abstraction layer emits float32 features.
    net = build_network(network.arch).to(torch.float32)
    net.load_state_dict(network.state_dict(), strict=True)
    info = _provenance(archive, network, bounds_check, command)
    policy = AbstractPolicy(
        grid,
        net.eval(),
        _action_spec(env_id, action_space, network),
        arch=network.arch,
        env_id=env_id,
        info=info,
    )
    return policy.eval()


def _import_plain(archive, env_id, obs_space, action_space, network, command) -> PlainPolicy:
    """A model of raw observations as a plain policy (no abstraction layer)."""
    kind = archive.type_name("observation_space")
    if kind is not None and kind != "Box":
        raise ConfigError(
            f"{archive.path.name} was trained on a {kind} observation space, not a Box"
        )
    net = build_network(network.arch).to(torch.float32)
    net.load_state_dict(network.state_dict(), strict=True)
    bounds = "the environment's observation space (unbounded where it sets none); used only by --weights range"
    info = {
        **_provenance(archive, network, bounds, command),
        "observations": "raw (no abstraction layer)",
    }
    policy = PlainPolicy(
        observation_box(obs_space),
        net.eval(),
        _action_spec(env_id, action_space, network),
        arch=network.arch,
        env_id=env_id,
        info=info,
    )
    return policy.eval()


def _action_spec(env_id: str, action_space, network: Sb3Network) -> ActionSpec:
    if network.continuous:
        squash = "tanh" if network.squashed else "clip"
        return ActionSpec.continuous(action_space.low, action_space.high, squash=squash)
    return discrete_action_spec(env_id, int(action_space.n))


def _provenance(archive: Sb3Archive, network: Sb3Network, bounds_check: str, command) -> dict:
    plain = {}
    for key in ("num_timesteps", "seed", "learning_rate", "gamma"):
        value = archive.data.get(key)
        if key in archive.data and (value is None or type(value) in (int, float)):
            plain[key] = value
    return {
        "command": command or f"sarob_audit.integrations.import_sb3({archive.path.name!r})",
        "imported_from": "stable-baselines3",
        "source_file": archive.path.name,
        "source_sha256": archive.sha256,
        "algorithm": network.algorithm.value,
        "sb3_version": archive.sb3_version or "unknown",
        "activation": network.activation.value,
        "activation_source": network.activation_source,
        "action_rule": network.action_rule,
        "observation_bounds": bounds_check,
        "sb3_settings": plain,
    }
