"""Bounds contain every sampled output of random networks over random boxes.

For each supported activation and both relaxations: 10^5 sampled float32 outputs (the network as
a policy executes it) over random boxes of random networks, box vertices included, lie inside the
output bounds; the same samples respect the margin bounds and the continuous-action bounds.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest
import torch
from torch import nn

from sarob_audit.bounds import (
    Box,
    Relaxation,
    action_bounds,
    margin_bounds,
    margin_lower_bound,
    output_bounds,
    proves_argmax,
)
from sarob_audit.core.policy import ActionSpec

ACTIVATIONS = {
    "relu": nn.ReLU,
    "leaky": lambda: nn.LeakyReLU(0.05),
    "elu": nn.ELU,
    "tanh": nn.Tanh,
    "sigmoid": nn.Sigmoid,
    "silu": nn.SiLU,
    "gelu": nn.GELU,
}
BOXES, PER_BOX = 100, 1000  # 10^5 samples per network


def random_net(rng: np.random.Generator, activation, n_in: int, n_out: int) -> nn.Sequential:
    sizes = [n_in, *rng.integers(3, 24, size=rng.integers(1, 4)), n_out]
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        lin = nn.Linear(int(a), int(b))
        with torch.no_grad():
            scale = rng.uniform(0.3, 2.0) / np.sqrt(a)
            lin.weight.copy_(torch.as_tensor(rng.normal(0, scale, (b, a))))
            lin.bias.copy_(torch.as_tensor(rng.normal(0, 0.5, b)))
        layers.append(lin)
        if i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


def random_boxes(rng: np.random.Generator, n: int) -> Box:
    """Float32-representable corners (so float32 samples stay inside), some of zero width."""
    centre = rng.normal(0, 2, (BOXES, n))
    radius = rng.uniform(0, 1, (BOXES, n)) * rng.choice([0.0, 1e-4, 0.1, 1.0, 3.0], (BOXES, 1))
    lo = (centre - radius).astype(np.float32).astype(np.float64)
    hi = np.maximum(lo, (centre + radius).astype(np.float32).astype(np.float64))
    return Box(lo, hi)


def samples(rng: np.random.Generator, box: Box) -> np.ndarray:
    """``(BOXES, PER_BOX, n)`` float32 points of each box: uniform ones and vertices."""
    lo, hi = box.lower[:, None, :], box.upper[:, None, :]
    t = rng.uniform(size=(BOXES, PER_BOX, box.lower.shape[1]))
    t[:, : PER_BOX // 4] = rng.integers(0, 2, size=(BOXES, PER_BOX // 4, box.lower.shape[1]))
    x = (lo + t * (hi - lo)).astype(np.float32)
    return np.clip(x, lo.astype(np.float32), hi.astype(np.float32))


def executed(net: nn.Module, x: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return net(torch.as_tensor(x)).to(torch.float64).numpy()


CASES = [(a, r) for a in ACTIVATIONS for r in Relaxation]


@pytest.mark.parametrize(("activation", "relaxation"), CASES)
def test_output_bounds_contain_samples(activation, relaxation):
    rng = np.random.default_rng(zlib.crc32(f"{activation}-{relaxation.value}".encode()))
    for _ in range(2):
        n = int(rng.integers(1, 6))
        net = random_net(rng, ACTIVATIONS[activation], n, 3)
        box = random_boxes(rng, n)
        lo, hi = output_bounds(net, box, relaxation)
        y = executed(net, samples(rng, box))  # (B, S, 3)
        assert (y >= lo[:, None, :]).all() and (y <= hi[:, None, :]).all()


@pytest.mark.parametrize(("activation", "relaxation"), CASES)
def test_margin_bounds_contain_sampled_margins(activation, relaxation):
    rng = np.random.default_rng(7 + zlib.crc32(f"{activation}-{relaxation.value}".encode()))
    n, m = 3, 4
    net = random_net(rng, ACTIVATIONS[activation], n, m)
    box = random_boxes(rng, n)
    x = samples(rng, box)
    y = executed(net, x)  # (B, S, m)
    actions = y[:, 0].argmax(axis=1)  # the action of one point of each box
    margins = margin_bounds(net, box, actions, relaxation)  # (B, m)
    sampled = y[np.arange(BOXES), :, actions][:, :, None] - y  # (B, S, m)
    others = np.arange(m)[None, :] != actions[:, None]
    assert (np.where(others[:, None, :], sampled, np.inf) >= margins[:, None, :]).all()
    assert np.array_equal(margin_lower_bound(net, box, actions, relaxation), margins.min(axis=1))
    # A proof means every sample takes the action.
    proved = proves_argmax(margins, actions)
    taken = executed(net, x).argmax(axis=2)  # (B, S)
    assert (taken[proved] == actions[proved, None]).all()


@pytest.mark.parametrize("relaxation", list(Relaxation))
@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_action_bounds_contain_sampled_actions(activation, relaxation):
    rng = np.random.default_rng(11)
    spec = ActionSpec.continuous([-2.0, 0.0], [2.0, 1.0], tau=0.1)
    net = random_net(rng, ACTIVATIONS[activation], 3, 2)
    box = random_boxes(rng, 3)
    x = samples(rng, box)
    with torch.no_grad():
        a = spec.to_actions(net(torch.as_tensor(x.reshape(-1, 3)))).double().numpy()
    a = a.reshape(BOXES, PER_BOX, 2)
    lo, hi = action_bounds(net, box, spec, relaxation)
    assert (a >= lo[:, None]).all() and (a <= hi[:, None]).all()


@pytest.mark.parametrize("activation", list(ACTIVATIONS))
def test_zero_width_boxes_contain_the_executed_output(activation):
    """At a point the bounds are a hair around the float32 output, for both relaxations."""
    rng = np.random.default_rng(3)
    net = random_net(rng, ACTIVATIONS[activation], 4, 3)
    x = rng.normal(0, 2, (500, 4)).astype(np.float32)
    y = executed(net, x)
    for relaxation in Relaxation:
        lo, hi = output_bounds(net, Box(x.astype(np.float64), x.astype(np.float64)), relaxation)
        assert (lo <= y).all() and (y <= hi).all()
        assert (hi - lo).max() < 1e-4 * (1 + np.abs(y).max())


def test_crown_is_tighter_than_ibp_on_average():
    """Informative, not a theorem per box: CROWN's median width is well below IBP's."""
    rng = np.random.default_rng(5)
    net = random_net(rng, nn.ReLU, 4, 2)
    box = random_boxes(rng, 4)
    widths = {r: np.subtract(*output_bounds(net, box, r)[::-1]) for r in Relaxation}
    assert np.median(widths[Relaxation.CROWN]) <= np.median(widths[Relaxation.IBP])


def test_float32_hull_holds_the_rounded_states():
    """Float64 states cast to float32 stay in the hull, and its bounds hold their outputs."""
    rng = np.random.default_rng(9)
    centre = rng.normal(0, 1, (BOXES, 3))
    box = Box(centre - 0.01, centre + 0.01)
    hull = box.float32_hull()
    assert (hull.lower <= box.lower).all() and (hull.upper >= box.upper).all()
    x64 = box.lower[:, None] + rng.uniform(size=(BOXES, PER_BOX, 3)) * 0.02
    x64[:, :2] = np.stack([box.lower, box.upper], axis=1)
    x32 = x64.astype(np.float32)
    assert (x32 >= hull.lower[:, None]).all() and (x32 <= hull.upper[:, None]).all()
    net = random_net(rng, nn.Tanh, 3, 2)
    lo, hi = output_bounds(net, hull, Relaxation.CROWN)
    y = executed(net, x32)
    assert (y >= lo[:, None]).all() and (y <= hi[:, None]).all()
