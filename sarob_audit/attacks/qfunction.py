"""Critics ``Q(s, a)`` as the critic-based attacks use them.

Critic, RS and RS+MAD attacks minimise ``Q(s, pi(s~))``: the value, at the *true* state ``s``, of
the action the policy takes at the perturbed state ``s~``. To differentiate through the action:

* continuous policies feed the tanh-squashed action ``pi(s~)`` (straight-through) to the critic;
* discrete policies feed ``softmax(Q_pi(s~))``, a relaxed one-hot action (the RS critic is trained
  with a smoothness term on its action input, so it is defined between one-hot vectors); the
  judge uses the exact one-hot action.

Two network layouts are understood (from the architecture's input and output sizes, or the
extra's ``info["state_input"]``):

* state-action: ``net(concat(state_repr, action_repr)) -> (B, 1)``;
* per-action (discrete only): ``net(state_repr) -> (B, k)``, valued as ``sum_a p_a Q(s, a)``.

``state_repr`` is the raw state (``n`` values), the abstraction layer's output (``2n``), or the
state scaled to ``[-1, 1]`` over the grid (RS critics). ``action_repr`` is the raw action, the
action scaled to ``[-1, 1]`` (RS critics), or a one-hot / relaxed one-hot vector (discrete).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import torch
from torch import nn

from sarob_audit.core.policy import AbstractPolicy, ActionSpec, batch_stable, is_plain
from sarob_audit.errors import ConfigError


class StateInput(str, Enum):
    """What a critic receives for the state."""

    RAW = "raw"
    FEATURES = "features"
    SCALED = "scaled"


class Layout(str, Enum):
    """How a critic's network is called."""

    STATE_ACTION = "state-action"
    PER_ACTION = "per-action"


@dataclass
class QFunction:
    """A critic network plus how to feed it."""

    net: nn.Module
    """The network (kept in eval mode, weights frozen)."""
    policy: AbstractPolicy
    """The victim, for its grid, layer and action spec."""
    state_input: StateInput
    """Raw state, layer features, or scaled state."""
    layout: Layout
    """State-action (scalar output) or per-action (one output per discrete action)."""
    scaled_actions: bool = False
    """Continuous: feed actions scaled to ``[-1, 1]`` instead of raw."""

    def __post_init__(self) -> None:
        self.net.eval()
        for p in self.net.parameters():
            p.requires_grad_(False)

    @property
    def spec(self) -> ActionSpec:
        return self.policy.action

    def state_repr(self, states: torch.Tensor) -> torch.Tensor:
        """``(B, n)`` float64 true states -> the network's state input, float32."""
        if self.state_input is StateInput.FEATURES:
            return self.policy.layer(states)
        if self.state_input is StateInput.SCALED:
            low = torch.as_tensor(self.policy.observation.low, dtype=torch.float64)
            high = torch.as_tensor(self.policy.observation.high, dtype=torch.float64)
            return ((states - (low + high) / 2) / ((high - low) / 2)).to(torch.float32)
        return states.to(torch.float32)

    def action_repr(self, actions: torch.Tensor) -> torch.Tensor:
        """Continuous ``(B, m)`` actions (raw units) -> network input; discrete probs pass as is."""
        if self.spec.is_discrete or not self.scaled_actions:
            return actions
        low = torch.as_tensor(self.spec.low, dtype=actions.dtype)
        high = torch.as_tensor(self.spec.high, dtype=actions.dtype)
        return (actions - (low + high) / 2) / ((high - low) / 2)

    def value(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``Q(s, a)`` ``(B,)``; discrete ``actions`` are ``(B, k)`` (relaxed) one-hot vectors."""
        srep = self.state_repr(states)
        if self.layout is Layout.PER_ACTION:
            return (batch_stable(self.net, srep) * actions).sum(dim=1)
        pair = torch.cat([srep, self.action_repr(actions)], dim=1)
        return batch_stable(self.net, pair).squeeze(1)

    def policy_action(self, outputs: torch.Tensor) -> torch.Tensor:
        """The differentiable action the critic is fed for policy outputs ``(B, m)``."""
        if self.spec.is_discrete:
            return torch.softmax(outputs, dim=1)
        return self.spec.to_actions(outputs)

    def exact_action(self, outputs: torch.Tensor) -> torch.Tensor:
        """The policy's true action as the critic sees it (one-hot for discrete)."""
        if self.spec.is_discrete:
            return nn.functional.one_hot(outputs.argmax(dim=1), self.spec.size).to(outputs.dtype)
        return self.spec.to_actions(outputs)


def from_extra(policy: AbstractPolicy, name: str = "critic") -> QFunction:
    """The checkpoint's own critic ``policy.extras[name]``, with its layout worked out."""
    if name not in policy.extras:
        raise ConfigError(
            f"--critic needs a checkpoint with a critic network (policy.extras['{name}']); "
            f"this model has {sorted(policy.extras) or 'no extras'}: use --rs to learn one"
        )
    extra = policy.extras[name]
    n, m = policy.observation.n, policy.action.size
    sizes = list(extra.arch.get("sizes", [])) if isinstance(extra.arch, dict) else []
    if len(sizes) < 2:
        raise ConfigError(f"critic architecture {extra.arch!r} has no input/output sizes")
    given = extra.info.get("state_input")
    inputs = {StateInput.RAW: n, StateInput.FEATURES: 2 * n}
    if given is not None:
        candidates = [StateInput(given)]
    elif is_plain(policy):  # no layer, so no layer features
        candidates = [StateInput.RAW]
    else:
        candidates = [StateInput.RAW, StateInput.FEATURES]
    for state_input in candidates:
        width = inputs.get(state_input, n)
        if sizes[0] == width + m and sizes[-1] == 1:
            return QFunction(extra.module, policy, state_input, Layout.STATE_ACTION)
        if policy.action.is_discrete and sizes[0] == width and sizes[-1] == m:
            return QFunction(extra.module, policy, state_input, Layout.PER_ACTION)
    raise ConfigError(
        f"cannot tell how to call the critic with sizes {sizes[0]} -> {sizes[-1]}: expected "
        f"(state {n} or layer {2 * n}) + action {m} -> 1"
        + (f", or state -> {m} values" if policy.action.is_discrete else "")
    )
