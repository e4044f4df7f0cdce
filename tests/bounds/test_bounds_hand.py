"""Hand-checkable bounds, the argmax tie rule, and the errors for networks the bounds refuse."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from sarob_audit.bounds import (
    Box,
    Relaxation,
    check_supported,
    margin_bounds,
    output_bounds,
    proves_argmax,
    proves_same_action,
)
from sarob_audit.bounds.specs import tau_threshold
from sarob_audit.core.policy import Activation, build_network, mlp_arch
from sarob_audit.errors import BoundsError, ConfigError, StateError


def one_neuron() -> nn.Sequential:
    """``out = 0.5 - 3 relu(2 x - 1)``: on ``x in [0, 1]`` exactly ``[-2.5, 0.5]``."""
    net = nn.Sequential(nn.Linear(1, 1), nn.ReLU(), nn.Linear(1, 1))
    with torch.no_grad():
        net[0].weight.fill_(2.0)
        net[0].bias.fill_(-1.0)
        net[2].weight.fill_(-3.0)
        net[2].bias.fill_(0.5)
    return net


@pytest.mark.parametrize("relaxation", list(Relaxation))
def test_one_relu_neuron(relaxation):
    lo, hi = output_bounds(one_neuron(), Box([[0.0]], [[1.0]]), relaxation)
    assert lo[0, 0] <= -2.5 and hi[0, 0] >= 0.5
    assert lo[0, 0] == pytest.approx(-2.5, abs=1e-5) and hi[0, 0] == pytest.approx(0.5, abs=1e-5)


def test_crown_chord_by_hand():
    """Over ``x in [0, 1]`` CROWN bounds ``relu(2x - 1) - x`` with the chord: the upper line of
    ``relu`` on ``[-1, 1]`` is ``(z + 1) / 2 = x``, so the upper bound is 0 (IBP gives 1)."""
    net = nn.Sequential(nn.Linear(1, 2), nn.ReLU(), nn.Linear(2, 1))
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([[2.0], [1.0]]))
        net[0].bias.copy_(torch.tensor([-1.0, 0.0]))
        net[2].weight.copy_(torch.tensor([[1.0, -1.0]]))
        net[2].bias.zero_()
    box = Box([[0.0]], [[1.0]])
    _, ibp_hi = output_bounds(net, box, Relaxation.IBP)
    _, crown_hi = output_bounds(net, box, Relaxation.CROWN)
    assert ibp_hi[0, 0] == pytest.approx(1.0, abs=1e-5)
    assert 0.0 <= crown_hi[0, 0] < 1e-5


def test_margin_of_a_linear_net_by_hand():
    """``out = (x, -x)``: the margin of action 0 over ``[0.5, 1]`` is ``2x >= 1``."""
    net = nn.Sequential(nn.Linear(1, 2))
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([[1.0], [-1.0]]))
        net[0].bias.zero_()
    m = margin_bounds(net, Box([[0.5]], [[1.0]]), [0], Relaxation.CROWN)
    assert m[0, 0] == np.inf
    assert m[0, 1] <= 1.0 and m[0, 1] == pytest.approx(1.0, abs=1e-6)


def test_ties_go_to_the_lowest_index():
    # Action 1 with a zero margin against action 0 is not proved (a tie picks 0) ...
    assert not proves_argmax(np.array([[0.0, np.inf, 1.0]]), np.array([1]))[0]
    # ... but a zero margin against action 2 is (a tie picks 1).
    assert proves_argmax(np.array([[1.0, np.inf, 0.0]]), np.array([1]))[0]
    assert proves_argmax(np.array([[np.inf, 0.0, 0.0]]), np.array([0]))[0]
    assert not proves_argmax(np.array([[np.inf, -1e-300, 0.0]]), np.array([0]))[0]


def test_tau_threshold_is_a_float32_not_above_tau():
    for tau in [0.0, 0.1, 1e-3, 0.3, 1.0]:
        t = tau_threshold(tau)
        assert t <= tau and t <= float(np.float32(tau)) and float(np.float32(t)) == t
    ref = np.array([[0.0]])
    assert proves_same_action([[-0.05]], [[0.05]], ref, 0.05) == [float(np.float32(0.05)) <= 0.05]
    assert not proves_same_action([[-0.05]], [[0.2]], ref, 0.1)[0]


@pytest.mark.parametrize("activation", [a.value for a in Activation])
def test_every_built_mlp_is_supported(activation):
    check_supported(build_network(mlp_arch([4, 8, 8, 2], activation)))


def test_unsupported_layer_message_is_pinned():
    net = nn.Sequential(nn.Linear(2, 2), nn.Softplus())
    with pytest.raises(BoundsError) as info:
        check_supported(net)
    assert str(info.value) == (
        "bounds do not support layer Softplus(beta=1.0, threshold=20.0): supported are Linear, "
        "ReLU, LeakyReLU (slope in [0, 1]), ELU (alpha in (0, 1]), Tanh, Sigmoid, SiLU, GELU, "
        "Identity, Flatten, FrameConv2d (a convolution that knows its input size); "
        "--strategy global still works where the grid can be swept"
    )
    assert isinstance(info.value, ConfigError)


@pytest.mark.parametrize(
    ("layer", "why"),
    [
        (nn.LeakyReLU(2.0), "negative slope outside [0, 1]"),
        (nn.ELU(2.0), "alpha outside (0, 1]"),
        (nn.GELU(approximate="tanh"), "only the exact erf form"),
        (nn.Conv2d(1, 1, 3), ""),
        (nn.Flatten(0), "only Flatten(1, -1)"),
    ],
)
def test_unsupported_variants_name_the_layer(layer, why):
    with pytest.raises(BoundsError, match="--strategy global still works") as info:
        check_supported(nn.Sequential(nn.Linear(2, 2), layer))
    assert type(layer).__name__ in str(info.value) and why in str(info.value)
    assert "\n" not in str(info.value)


def test_flatten_and_nested_sequentials_are_lowered():
    """An SB3-style stack: Flatten, then a nested Sequential of Linear and Tanh."""
    torch.manual_seed(0)
    net = nn.Sequential(nn.Flatten(), nn.Sequential(nn.Linear(3, 8), nn.Tanh()), nn.Linear(8, 2))
    x = torch.randn(50, 3)
    lo, hi = output_bounds(net, Box(x.double().numpy(), x.double().numpy()), Relaxation.CROWN)
    with torch.no_grad():
        y = net(x).double().numpy()
    assert (lo <= y).all() and (y <= hi).all()


def test_a_network_must_start_with_linear():
    with pytest.raises(BoundsError, match="starts with a Linear layer"):
        check_supported(nn.Sequential(nn.ReLU(), nn.Linear(2, 2)))


def test_bad_boxes_are_refused():
    with pytest.raises(StateError, match="lower <= upper"):
        Box([[1.0]], [[0.0]])
    with pytest.raises(StateError, match="finite"):
        Box([[0.0]], [[np.inf]])
    with pytest.raises(StateError, match="one shape"):
        Box([[0.0, 1.0]], [[0.0]])
