"""Each activation's interval image and lines hold at dense samples of random intervals."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from sarob_audit.bounds.network import network_ops

MODULES = {
    "relu": nn.ReLU(),
    "leaky": nn.LeakyReLU(0.2),
    "elu": nn.ELU(),
    "elu_half": nn.ELU(0.5),
    "tanh": nn.Tanh(),
    "sigmoid": nn.Sigmoid(),
    "silu": nn.SiLU(),
    "gelu": nn.GELU(),
}

#: Points where a relaxation changes case: kinks, inflections, minima.
SPECIAL = [
    0.0,
    2.3993572805154677,
    -2.3993572805154677,
    -1.2784645427610738,
    math.sqrt(2.0),
    -math.sqrt(2.0),
    -0.7517915246935645,
]


def _activation(name):
    ops = network_ops(nn.Sequential(nn.Linear(1, 1), MODULES[name]))
    return ops[1].act


def _intervals(rng, count):
    """Random ``[l, u]``: wide, narrow, zero-width, and hugging the special points."""
    centre = np.concatenate(
        [
            rng.normal(0, 3, count),
            rng.choice(SPECIAL, count) + rng.normal(0, 1e-3, count),
        ]
    )
    scale = rng.choice([0.0, 1e-12, 1e-6, 0.01, 0.5, 3.0, 30.0], centre.size)
    half = rng.uniform(0, 1, centre.size) * scale
    return centre - half, centre + half


def _samples(zl, zu, rng, k=400):
    t = rng.uniform(size=(zl.size, k))
    z = zl[:, None] + t * (zu - zl)[:, None]
    extra = np.broadcast_to(np.asarray(SPECIAL), (zl.size, len(SPECIAL)))
    extra = np.clip(extra, zl[:, None], zu[:, None])
    return np.concatenate([z, zl[:, None], zu[:, None], extra], axis=1)  # (N, k + 2 + s)


@pytest.mark.parametrize("name", list(MODULES))
def test_lines_and_image_contain_the_function(name):
    rng = np.random.default_rng(1)
    act = _activation(name)
    zl, zu = _intervals(rng, 1500)
    z = _samples(zl, zu, rng)
    lt, ut = torch.as_tensor(zl), torch.as_tensor(zu)
    with torch.no_grad():
        f = MODULES[name](torch.as_tensor(z)).numpy()  # float64 reference
    sl, bl, su, bu = (t.numpy()[:, None] for t in act.lines(lt, ut))
    lo, hi = (t.numpy()[:, None] for t in act.ibp(lt, ut))
    assert (sl * z + bl <= f).all(), name
    assert (f <= su * z + bu).all(), name
    assert (lo <= f).all() and (f <= hi).all(), name


@pytest.mark.parametrize("name", list(MODULES))
def test_lines_are_tight_on_narrow_intervals(name):
    """Informative floor: on an interval of width 1e-3 the lines are within 1e-3 of each other."""
    act = _activation(name)
    zl = torch.linspace(-5, 5, 101, dtype=torch.float64)
    zu = zl + 1e-3
    sl, bl, su, bu = act.lines(zl, zu)
    gap = torch.maximum((su - sl) * zl + bu - bl, (su - sl) * zu + bu - bl)
    assert gap.max() < 1e-3


@settings(max_examples=200, deadline=None)
@given(
    name=st.sampled_from(list(MODULES)),
    a=st.floats(-60, 60, allow_nan=False),
    b=st.floats(-60, 60, allow_nan=False),
)
def test_lines_hold_for_any_interval(name, a, b):
    zl, zu = min(a, b), max(a, b)
    act = _activation(name)
    lt, ut = torch.tensor([zl], dtype=torch.float64), torch.tensor([zu], dtype=torch.float64)
    z = torch.as_tensor(np.unique(np.r_[np.linspace(zl, zu, 513), zl, zu]))
    sl, bl, su, bu = act.lines(lt, ut)
    with torch.no_grad():
        f = MODULES[name](z)
    assert (sl * z + bl <= f).all()
    assert (f <= su * z + bu).all()
