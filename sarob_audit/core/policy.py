"""Abstract policies: the abstraction layer followed by any torch network.

A *policy* is anything with the :class:`Policy` interface: a grid, an action spec and
``act(states) -> actions``. :class:`AbstractPolicy` is the concrete torch implementation that
checkpoints store. Because the network only ever sees cell bounds, the policy is constant on
every cell, which is what makes exact certificates possible.

Action semantics:

* discrete: ``action = argmax_j output_j``; ties go to the lowest index (``torch.argmax``).
* continuous: ``action = low + (tanh(output) + 1) / 2 * (high - low)``, one value per action
  dimension (``squash="tanh"``), or ``clip(output, low, high)`` (``squash="clip"``: the
  deterministic action of stable-baselines3's PPO without ``squash_output``, imported as a plain
  policy). Two actions count as the same when ``||a' - a||_inf <= tau``.

:class:`PlainPolicy` is a network with no abstraction layer (an SB3 or CleanRL policy as
trained); it reads raw observations and has an
:class:`~sarob_audit.core.observation.ObservationBox` instead of a grid. Both kinds expose
``observation`` (the grid itself for a layer policy) and ``kind`` (``"layer"`` or ``"plain"``);
code that needs cells calls :func:`require_grid`.

>>> from sarob_audit.core.grid import Grid
>>> pol = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.25), hidden=(8,), n_actions=3, seed=0)
>>> pol.act([[0.1, 0.9], [0.6, 0.2]]).shape
(2,)
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn

from sarob_audit.core.grid import Grid
from sarob_audit.core.layer import AbstractionLayer
from sarob_audit.core.observation import ObservationBox
from sarob_audit.core.threat import DefaultThreat
from sarob_audit.errors import CheckpointError, ConfigError, NeedsGridError

#: How a continuous action is made from the network output.
SQUASHES = ("tanh", "clip")

#: The dtype every network is built and run in, whatever ``torch.get_default_dtype()`` is: the
#: layer emits float32 features and checkpoints store float32 tensors.
NETWORK_DTYPE = torch.float32


class ActionKind(str, Enum):
    """Whether a policy picks one of finitely many actions or a real vector."""

    DISCRETE = "discrete"
    CONTINUOUS = "continuous"


@dataclass(frozen=True)
class ActionSpec:
    """How network outputs become actions, and when two actions count as the same."""

    kind: ActionKind
    """Discrete (argmax) or continuous (tanh-squashed into ``[low, high]``)."""
    size: int
    """Number of discrete actions, or the dimension of a continuous action."""
    low: tuple[float, ...] | None = None
    """Lower action bounds (continuous only)."""
    high: tuple[float, ...] | None = None
    """Upper action bounds (continuous only)."""
    tau: float = 0.0
    """Continuous only: actions within this l_inf distance are the same action."""
    labels: tuple[str, ...] | None = None
    """Optional names of the discrete actions, for reports."""
    squash: str = "tanh"
    """Continuous only: ``"tanh"`` (``low + (tanh(out) + 1) / 2 (high - low)``) or ``"clip"``
    (``clip(out, low, high)``)."""

    @classmethod
    def discrete(cls, n: int, labels=None) -> ActionSpec:
        return cls(ActionKind.DISCRETE, int(n), labels=tuple(labels) if labels else None)

    @classmethod
    def continuous(cls, low, high, tau: float = 0.0, squash: str = "tanh") -> ActionSpec:
        lo = tuple(float(v) for v in np.atleast_1d(low))
        hi = tuple(float(v) for v in np.atleast_1d(high))
        if len(lo) != len(hi) or not all(a < b for a, b in zip(lo, hi)):
            raise ConfigError(
                f"continuous action bounds must satisfy low < high, got {lo} and {hi}"
            )
        if not tau >= 0:
            raise ConfigError(f"tau must be >= 0, got {tau}")
        if squash not in SQUASHES:
            raise ConfigError(f"unknown action squash {squash!r}: use one of {SQUASHES}")
        return cls(ActionKind.CONTINUOUS, len(lo), lo, hi, float(tau), squash=squash)

    @property
    def is_discrete(self) -> bool:
        return self.kind is ActionKind.DISCRETE

    def with_tau(self, tau: float) -> ActionSpec:
        if self.is_discrete:
            return self
        return ActionSpec.continuous(self.low, self.high, tau, self.squash)

    def to_actions(self, outputs: torch.Tensor) -> torch.Tensor:
        """Map network outputs ``(B, m)`` to actions: ``(B,)`` int64 or ``(B, m)`` float."""
        if self.is_discrete:
            return outputs.argmax(dim=1)
        lo = torch.as_tensor(self.low, dtype=outputs.dtype)
        hi = torch.as_tensor(self.high, dtype=outputs.dtype)
        if self.squash == "clip":
            return torch.minimum(torch.maximum(outputs, lo), hi)
        return lo + (torch.tanh(outputs) + 1) / 2 * (hi - lo)

    def differs(self, actions: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Which actions are not the same as ``reference`` (broadcast against it).

        Discrete actions ``(...)`` differ when unequal; continuous actions ``(..., m)`` when
        ``||a - a_ref||_inf > tau`` over the last (action) axis. The result is boolean ``(...)``.
        """
        if self.is_discrete:
            return np.asarray(actions) != np.asarray(reference)
        gap = np.abs(np.asarray(actions) - np.asarray(reference))  # (..., m)
        return gap.max(axis=-1) > self.tau

    def describe(self) -> str:
        if self.is_discrete:
            names = f" ({', '.join(self.labels)})" if self.labels else ""
            return f"discrete, {self.size} actions{names}, argmax (ties to the lowest index)"
        how = "clipped to the bounds" if self.squash == "clip" else "tanh-squashed"
        return (
            f"continuous, {self.size}-D in [{list(self.low)}, {list(self.high)}], "
            f"{how}; same action within tau={self.tau:g} (l_inf)"
        )

    def to_dict(self) -> dict:
        extra = {"squash": self.squash} if self.squash != "tanh" else {}
        return {
            **extra,
            "kind": self.kind.value,
            "size": self.size,
            "low": list(self.low) if self.low else None,
            "high": list(self.high) if self.high else None,
            "tau": self.tau,
            "labels": list(self.labels) if self.labels else None,
        }

    @classmethod
    def from_dict(cls, data: dict) -> ActionSpec:
        try:
            kind = ActionKind(data["kind"])
            if kind is ActionKind.DISCRETE:
                return cls.discrete(data["size"], data.get("labels"))
            return cls.continuous(
                data["low"], data["high"], data.get("tau", 0.0), data.get("squash", "tanh")
            )
        except (KeyError, ValueError, TypeError, ConfigError) as exc:
            raise CheckpointError(f"invalid action description {data!r}: {exc}") from None


@runtime_checkable
class Policy(Protocol):
    """What attacks, certificates and reports need from a policy.

    ``observation`` is the grid of a layer policy or the observation box of a plain one; a
    layer policy also has ``grid`` (see :func:`require_grid`).
    """

    observation: Grid | ObservationBox
    action: ActionSpec

    def act(self, states) -> np.ndarray:
        """Actions of ``(B, *observation.obs_shape)`` states (``(B, n)`` for vectors): ``(B,)``
        ints or ``(B, m)`` floats."""
        ...


def observation_of(policy):
    """``policy.observation``, or the grid of a policy object that only has ``grid``."""
    obs = getattr(policy, "observation", None)
    return obs if obs is not None else policy.grid


def is_plain(policy) -> bool:
    """Whether ``policy`` has no abstraction layer (no grid, no cells)."""
    return getattr(policy, "kind", "layer") == "plain"


def is_image(policy) -> bool:
    """Whether ``policy`` observes image frames: through an image abstraction layer, or raw
    (a plain CNN, whose observation box has a frame shape)."""
    return bool(getattr(observation_of(policy), "is_image", False))


#: CPU float32 matrix products round a row differently in batches of 1 to 3 rows than in larger
#: ones (another kernel path; measured on single-threaded MKL/oneDNN). Every policy and critic
#: evaluation pads a smaller batch to this many rows, so that a state's outputs never depend on
#: the batch it came in: a lockstep block of episodes, a shard on another worker, the last
#: chunk of a sweep.
MIN_ROWS = 4


def batch_stable(net, x: torch.Tensor) -> torch.Tensor:
    """``net(x)``, with a batch of fewer than :data:`MIN_ROWS` rows padded by copies of its first
    row and the padding dropped from the output (its gradient is zero)."""
    b = x.shape[0]
    if not 0 < b < MIN_ROWS:
        return net(x)
    pad = x[:1].expand(MIN_ROWS - b, *x.shape[1:])
    return net(torch.cat([x, pad]))[:b]


def require_grid(policy, what: str) -> Grid:
    """The policy's grid, or a one-line :class:`NeedsGridError` saying that ``what`` needs one.

    >>> require_grid(PlainPolicy.mlp(ObservationBox.vector(2), (4,), 2, seed=0), "--granularity")
    Traceback (most recent call last):
    ...
    sarob_audit.errors.NeedsGridError: --granularity needs a policy with an abstraction layer (a grid); this is a plain policy (no layer): its certificates are certified intervals from bounds and attacks
    """
    if is_plain(policy):
        raise NeedsGridError(
            f"{what} needs a policy with an abstraction layer (a grid); this is a plain policy "
            "(no layer): its certificates are certified intervals from bounds and attacks"
        )
    return policy.grid


class Activation(str, Enum):
    """Activations an MLP architecture spec may name."""

    RELU = "relu"
    TANH = "tanh"
    ELU = "elu"
    GELU = "gelu"
    SILU = "silu"

    def module(self) -> nn.Module:
        return {
            Activation.RELU: nn.ReLU,
            Activation.TANH: nn.Tanh,
            Activation.ELU: nn.ELU,
            Activation.GELU: nn.GELU,
            Activation.SILU: nn.SiLU,
        }[self]()


def _build_mlp(arch: dict) -> nn.Module:
    """``{"type": "mlp", "sizes": [in, h1, ..., out], "activation": "relu"}``: linear layers
    with the activation between them, on the layer's flat ``(B, 2n)`` features."""
    try:
        sizes = [int(v) for v in arch["sizes"]]
        act = Activation(arch.get("activation", "relu"))
    except (KeyError, ValueError, TypeError) as exc:
        raise CheckpointError(f"invalid MLP architecture {arch!r}: {exc}") from None
    if len(sizes) < 2 or min(sizes) < 1:
        raise CheckpointError(f"MLP sizes must be at least [in, out] and positive, got {sizes}")
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b, dtype=NETWORK_DTYPE))
        if i < len(sizes) - 2:
            layers.append(act.module())
    return nn.Sequential(*layers)


class FrameConv2d(nn.Conv2d):
    """A ``Conv2d`` that knows the ``(H, W)`` of its input and may scale it by a power of two.

    The bounds run a convolution on flattened boxes (``conv2d`` forward, ``conv_transpose2d``
    backward), which needs the input size; the scale (``1/256`` maps raw 0-256 cell bounds to ``[0, 1]``) is a power of two
    so that ``x * scale`` is exact in float32 and the executed map is ``(scale W) x + b``.
    """

    def __init__(self, in_channels, out_channels, kernel, stride, in_hw, input_scale=1.0):
        super().__init__(in_channels, out_channels, kernel, stride)
        scale = float(input_scale)
        mantissa, _ = np.frexp(scale)
        if not (scale > 0 and mantissa == 0.5):
            raise CheckpointError(f"a CNN's input scale must be a power of two, got {scale}")
        self.in_hw = (int(in_hw[0]), int(in_hw[1]))
        self.input_scale = scale
        h, w = self.in_hw
        k, st = self.kernel_size, self.stride
        self.out_hw = ((h - k[0]) // st[0] + 1, (w - k[1]) // st[1] + 1)
        if min(self.out_hw) < 1:
            raise CheckpointError(
                f"a {k[0]}x{k[1]} stride-{st[0]} convolution does not fit a {h}x{w} input"
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.input_scale != 1.0:
            x = x * self.input_scale
        return super().forward(x)


def _build_cnn(arch: dict) -> nn.Module:
    """``{"type": "cnn", "in_shape": [2C, H, W], "convs": [[out, kernel, stride], ...],
    "hidden": [512], "n_out": m, "activation": "relu", "input_scale": 1/256}``: convolutions
    (no padding) with the activation after each, a flatten, then an MLP, on the image layer's
    ``(B, 2C, H, W)`` features. The Nature CNN is :func:`nature_cnn_arch`."""
    try:
        ch, h, w = (int(v) for v in arch["in_shape"])
        convs = [tuple(int(v) for v in c) for c in arch["convs"]]
        hidden = [int(v) for v in arch.get("hidden", [])]
        n_out = int(arch["n_out"])
        act = Activation(arch.get("activation", "relu"))
        scale = float(arch.get("input_scale", 1.0))
    except (KeyError, ValueError, TypeError) as exc:
        raise CheckpointError(f"invalid CNN architecture {arch!r}: {exc}") from None
    if not convs or any(len(c) != 3 or min(c) < 1 for c in convs) or n_out < 1:
        raise CheckpointError(
            f"a CNN needs convolutions [out, kernel, stride] and n_out >= 1: {arch!r}"
        )
    layers: list[nn.Module] = []
    hw = (h, w)
    for i, (out, kernel, stride) in enumerate(convs):
        conv = FrameConv2d(ch, out, kernel, stride, hw, scale if i == 0 else 1.0)
        layers += [conv, act.module()]
        ch, hw = out, conv.out_hw
    layers.append(nn.Flatten())
    sizes = [ch * hw[0] * hw[1], *hidden, n_out]
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(act.module())
    return nn.Sequential(*layers)


def cnn_arch(
    in_shape, convs, hidden, n_out: int, activation="relu", input_scale: float = 1 / 256
) -> dict:
    """Architecture spec of a CNN on ``(2C, H, W)`` layer features."""
    return {
        "type": "cnn",
        "in_shape": [int(v) for v in in_shape],
        "convs": [[int(v) for v in c] for c in convs],
        "hidden": [int(v) for v in hidden],
        "n_out": int(n_out),
        "activation": Activation(activation).value,
        "input_scale": float(input_scale),
    }


#: The Nature CNN's convolutions (Mnih et al. 2015): 32x8x8 s4, 64x4x4 s2, 64x3x3 s1.
NATURE_CONVS = ((32, 8, 4), (64, 4, 2), (64, 3, 1))


def nature_cnn_arch(obs_shape, n_out: int) -> dict:
    """The Nature CNN (three convolutions, dense 512) on the layer's ``(2C, H, W)`` output."""
    c, h, w = obs_shape
    return cnn_arch((2 * c, h, w), NATURE_CONVS, (512,), n_out)


def tiny_cnn_arch(obs_shape, n_out: int) -> dict:
    """A small CNN for tests and quick checks: 4x3x3 s2, 8x3x3 s1, dense 16."""
    c, h, w = obs_shape
    return cnn_arch((2 * c, h, w), ((4, 3, 2), (8, 3, 1)), (16,), n_out)


#: Architecture type -> builder of a network from its spec. A new kind of network (a CNN for
#: image observations, say) is one more entry: checkpoints name their type, and
#: :func:`build_network` is the only code path that turns a spec into a module.
ARCHITECTURES: dict[str, Callable[[dict], nn.Module]] = {"mlp": _build_mlp, "cnn": _build_cnn}


def build_network(arch: dict) -> nn.Module:
    """Build a network from its architecture spec (the only code path checkpoints use).

    The spec's ``"type"`` picks the builder in :data:`ARCHITECTURES`: ``"mlp"`` (see
    :func:`mlp_arch`) or ``"cnn"`` (see :func:`cnn_arch`, :func:`nature_cnn_arch`).
    """
    kind = arch.get("type") if isinstance(arch, dict) else None
    if kind not in ARCHITECTURES:
        supported = ", ".join(repr(k) for k in ARCHITECTURES)
        raise CheckpointError(f"unsupported architecture type {kind!r} (supported: {supported})")
    return ARCHITECTURES[kind](arch)


def mlp_arch(sizes, activation: str | Activation = "relu") -> dict:
    """Architecture spec of an MLP with the given layer sizes."""
    return {
        "type": "mlp",
        "sizes": [int(s) for s in sizes],
        "activation": Activation(activation).value,
    }


@dataclass
class Extra:
    """A further network a checkpoint carries beside the policy (for example a critic)."""

    arch: dict
    """Architecture spec, as for the policy network."""
    module: nn.Module
    """The network itself."""
    info: dict = field(default_factory=dict)
    """JSON-safe description of its inputs and outputs."""


def _keep_metadata(policy: nn.Module, info, extras) -> None:
    """What every checkpointed policy carries beside its network: ``info``, the extra networks
    (registered as submodules), where it was loaded from and its recorded default threat model."""
    policy.info = dict(info or {})
    policy.extras = dict(extras or {})
    #: Set by :func:`sarob_audit.load`: the file and tensor hash this policy came from.
    policy.source = None
    #: The threat model the checkpoint records as its default (None: the commands' built-in
    #: default, l_inf with unit weights).
    policy.default_threat: DefaultThreat | None = None
    for name, extra in policy.extras.items():
        policy.add_module(f"extra_{name}", extra.module)


def _fresh_network(arch: dict, seed: int | None) -> nn.Module:
    """A newly initialised network of ``arch``: from ``seed`` without touching torch's global
    generator, or from the global generator when ``seed`` is None."""
    if seed is None:
        return build_network(arch)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return build_network(arch)


def _action_spec(n_actions: int | None, action: ActionSpec | None) -> ActionSpec:
    """``action``, or ``n_actions`` discrete actions."""
    if action is not None:
        return action
    if n_actions is None:
        raise ConfigError("give n_actions (discrete) or an ActionSpec")
    return ActionSpec.discrete(n_actions)


class AbstractPolicy(nn.Module):
    """Abstraction layer + network + action semantics, with the metadata a checkpoint keeps."""

    def __init__(
        self,
        grid: Grid,
        net: nn.Module,
        action: ActionSpec,
        *,
        arch: dict | None = None,
        env_id: str | None = None,
        info: dict[str, Any] | None = None,
        extras: dict[str, Extra] | None = None,
    ) -> None:
        super().__init__()
        self.grid = grid
        self.layer = AbstractionLayer(grid)
        self.net = net
        self.action = action
        self.arch = arch
        self.env_id = env_id
        _keep_metadata(self, info, extras)

    #: The checkpoint kind: a network behind the abstraction layer.
    kind = "layer"

    @property
    def observation(self) -> Grid:
        """The observations' shape and bounds: for a layer policy, its grid."""
        return self.grid

    # ------------------------------------------------------------ builders
    @classmethod
    def mlp(
        cls,
        grid: Grid,
        hidden=(64, 64),
        n_actions: int | None = None,
        activation: str = "relu",
        *,
        action: ActionSpec | None = None,
        env_id: str | None = None,
        seed: int | None = None,
    ) -> AbstractPolicy:
        """A fresh MLP policy; give ``n_actions`` for discrete or ``action`` for any spec."""
        action = _action_spec(n_actions, action)
        arch = mlp_arch([2 * grid.n, *hidden, action.size], activation)
        return cls(grid, _fresh_network(arch, seed), action, arch=arch, env_id=env_id)

    @classmethod
    def cnn(
        cls,
        grid: Grid,
        n_actions: int,
        *,
        arch: dict | None = None,
        env_id: str | None = None,
        seed: int | None = None,
    ) -> AbstractPolicy:
        """A fresh discrete CNN policy on an image grid (the Nature CNN unless ``arch``)."""
        if not grid.is_image:
            raise ConfigError("a CNN policy needs an image grid (ImageGrid)")
        arch = arch or nature_cnn_arch(grid.obs_shape, n_actions)
        with torch.random.fork_rng(devices=[]):
            if seed is not None:
                torch.manual_seed(seed)
            net = build_network(arch)
        return cls(grid, net, ActionSpec.discrete(n_actions), arch=arch, env_id=env_id)

    @classmethod
    def from_network(
        cls,
        grid: Grid,
        net: nn.Module,
        action: ActionSpec,
        *,
        arch: dict | None = None,
        env_id=None,
    ) -> AbstractPolicy:
        """Wrap an existing network that takes the layer's ``2n`` values.

        Saving needs ``arch``, a spec that rebuilds ``net`` (see :func:`build_network`).
        """
        return cls(grid, net, action, arch=arch, env_id=env_id)

    def clone(self) -> AbstractPolicy:
        return copy.deepcopy(self)

    # ------------------------------------------------------------ evaluation
    def forward(self, states: torch.Tensor, straight_through: bool = False) -> torch.Tensor:
        """Network outputs ``(B, m)`` of concrete states ``(B, n)``."""
        return batch_stable(self.net, self.layer(states, straight_through=straight_through))

    def cell_outputs(self, idx: torch.Tensor) -> torch.Tensor:
        """Network outputs ``(B, m)`` of cells given by ``(B, n)`` int64 indices."""
        return batch_stable(self.net, self.layer.cell_features(idx))

    @torch.inference_mode()
    def cell_actions(self, idx: np.ndarray) -> np.ndarray:
        """Actions of cells given by ``(B, n)`` indices (numpy in, numpy out)."""
        out = self.cell_outputs(torch.as_tensor(np.asarray(idx), dtype=torch.int64))
        return self.action.to_actions(out).numpy()

    @torch.inference_mode()
    def act(self, states) -> np.ndarray:
        """Actions of ``(B, *grid.obs_shape)`` concrete states: ``(B,)`` int64 or ``(B, m)``."""
        return self.cell_actions(self._cells(states))

    @torch.inference_mode()
    def q_values(self, states) -> np.ndarray:
        """Raw network outputs ``(B, m)`` of concrete states (Q values for a DQN)."""
        return self.cell_outputs(torch.as_tensor(self._cells(states))).numpy()

    def _cells(self, states) -> np.ndarray:
        """The cells of concrete states; 8-bit frames (an environment's own ``uint8``
        observations) by table lookup, the same cells without a search per pixel."""
        grid = self.grid
        if (
            grid.is_image
            and isinstance(states, np.ndarray)
            and states.dtype == np.uint8
            and states.shape[1:] == grid.obs_shape
        ):
            return grid.byte_index(states)
        return grid.cell_index(grid.check_states(states))


class PlainPolicy(nn.Module):
    """A network that reads raw observations (no abstraction layer) + action semantics.

    It has the :class:`Policy` surface (``observation``, ``action``, ``act``) and, like
    :class:`AbstractPolicy`, ``forward(states, straight_through=False)`` for gradient attacks;
    ``straight_through`` changes nothing (there is no floor to see through). The network runs in
    float32 on ``float32(state)``.

    >>> pol = PlainPolicy.mlp(ObservationBox.vector(2), hidden=(8,), n_actions=3, seed=0)
    >>> pol.act([[0.1, 0.9], [0.6, 0.2]]).shape, pol.kind
    ((2,), 'plain')
    """

    #: The checkpoint kind: a network on raw observations.
    kind = "plain"

    def __init__(
        self,
        observation: ObservationBox,
        net: nn.Module,
        action: ActionSpec,
        *,
        arch: dict | None = None,
        env_id: str | None = None,
        info: dict[str, Any] | None = None,
        extras: dict[str, Extra] | None = None,
    ) -> None:
        super().__init__()
        self.observation = observation
        self.net = net
        self.action = action
        self.arch = arch
        self.env_id = env_id
        _keep_metadata(self, info, extras)

    @classmethod
    def mlp(
        cls,
        observation: ObservationBox,
        hidden=(64, 64),
        n_actions: int | None = None,
        activation: str = "relu",
        *,
        action: ActionSpec | None = None,
        env_id: str | None = None,
        seed: int | None = None,
    ) -> PlainPolicy:
        """A fresh MLP on raw observations; give ``n_actions`` (discrete) or ``action``."""
        action = _action_spec(n_actions, action)
        arch = mlp_arch([observation.n, *hidden, action.size], activation)
        return cls(observation, _fresh_network(arch, seed), action, arch=arch, env_id=env_id)

    def clone(self) -> PlainPolicy:
        return copy.deepcopy(self)

    def forward(self, states: torch.Tensor, straight_through: bool = False) -> torch.Tensor:
        """Network outputs ``(B, m)`` of states ``(B, n)`` (run in float32)."""
        return batch_stable(self.net, states.to(torch.float32))

    @torch.inference_mode()
    def act(self, states) -> np.ndarray:
        """Actions of ``(B, n)`` states: ``(B,)`` int64 or ``(B, m)`` float32."""
        s = self.observation.check_states(states)
        x = torch.tensor(s, dtype=torch.float32)
        return self.action.to_actions(batch_stable(self.net, x)).numpy()

    @torch.inference_mode()
    def q_values(self, states) -> np.ndarray:
        """Raw network outputs ``(B, m)`` (Q values for a DQN)."""
        s = self.observation.check_states(states)
        return batch_stable(self.net, torch.tensor(s, dtype=torch.float32)).numpy()
