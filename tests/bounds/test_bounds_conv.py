"""Convolutions bounded without unfolding, against the unfolded dense matrix and by sampling.

The oracle is the ``(O Ho Wo, C H W)`` matrix of the convolution, built here from the
convolution of every unit input: the :class:`~sarob_audit.bounds.network.Conv` step's
``conv2d`` / ``conv_transpose2d`` must give the products of that matrix, a float64 network must
get the same bounds as the same network with each convolution replaced by a ``Linear`` of its
matrix, and a float32 network's bounds must contain its sampled outputs and margins.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from sarob_audit.bounds import Box, NetworkBounds, Relaxation, margin_bounds, propagate
from sarob_audit.bounds.network import Conv, network_ops
from sarob_audit.core.image import ImageGrid
from sarob_audit.core.policy import AbstractPolicy, FrameConv2d

# (in_shape, out channels, kernel, stride): strides that do not divide the input leave rows and
# columns unread (the transpose's output padding).
SHAPES = [((2, 7, 6), 3, (3, 2), (2, 1)), ((3, 9, 9), 4, (4, 4), (3, 2)), ((1, 5, 5), 2, (5, 5), 1)]


def unfolded(conv: nn.Conv2d, in_shape) -> torch.Tensor:
    """The dense matrix of ``conv`` (without bias), from its response to every unit input."""
    n_in = int(np.prod(in_shape))
    basis = torch.eye(n_in, dtype=torch.float64).reshape(n_in, *in_shape)
    w = conv.weight.detach().to(torch.float64) * getattr(conv, "input_scale", 1.0)
    out = F.conv2d(basis, w, stride=conv.stride)
    return out.reshape(n_in, -1).T


def dense_twin(net: nn.Sequential) -> nn.Sequential:
    """``net`` with every FrameConv2d replaced by a Linear of its unfolded matrix (float64)."""
    layers = []
    for m in net:
        if isinstance(m, FrameConv2d):
            mat = unfolded(m, (m.in_channels, *m.in_hw))
            lin = nn.Linear(mat.shape[1], mat.shape[0], dtype=torch.float64)
            with torch.no_grad():
                lin.weight.copy_(mat)
                lin.bias.copy_(m.bias.detach().repeat_interleave(m.out_hw[0] * m.out_hw[1]))
            layers.append(lin)
        else:
            layers.append(m)
    return nn.Sequential(*layers)


def small_cnn(dtype=torch.float32, seed=0) -> nn.Sequential:
    """Two convolutions (stride 2 over 11x11 leaves a column unread), a dense layer, 4 outputs."""
    torch.manual_seed(seed)
    c1 = FrameConv2d(3, 4, 3, 2, (11, 11), input_scale=1 / 4)
    c2 = FrameConv2d(4, 5, 2, 1, c1.out_hw)
    n = 5 * c2.out_hw[0] * c2.out_hw[1]
    net = nn.Sequential(c1, nn.ReLU(), c2, nn.ReLU(), nn.Flatten(), nn.Linear(n, 8), nn.ReLU())
    net.append(nn.Linear(8, 4))
    return net.to(dtype).eval()


@pytest.mark.parametrize("in_shape, out_ch, kernel, stride", SHAPES)
def test_conv_step_is_the_unfolded_matrix(in_shape, out_ch, kernel, stride):
    torch.manual_seed(1)
    m = FrameConv2d(in_shape[0], out_ch, kernel, stride, in_shape[1:]).double()
    (op,) = network_ops(nn.Sequential(m))
    assert isinstance(op, Conv)
    mat = unfolded(m, in_shape)
    assert (op.n_out, op.n_in) == tuple(mat.shape)
    x = torch.randn(5, op.n_in, dtype=torch.float64)
    a = torch.randn(2, 3, op.n_out, dtype=torch.float64)
    torch.testing.assert_close(op.apply(x), x @ mat.T, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(op.apply_abs(x.abs()), x.abs() @ mat.abs().T, rtol=1e-12, atol=0)
    torch.testing.assert_close(op.pullback(a), a @ mat, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(op.pullback(a[0]), a[0] @ mat, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("relaxation", list(Relaxation))
def test_float64_conv_bounds_equal_the_unfolded_network(relaxation):
    net = small_cnn(torch.float64)
    twin = dense_twin(net)
    rng = np.random.default_rng(3)
    centre = rng.uniform(0, 4, (4, 3 * 11 * 11))
    box = Box(centre - rng.uniform(0, 0.3, centre.shape), centre + 0.1)
    lo, hi = NetworkBounds(net).output_bounds(box, relaxation)
    dlo, dhi = NetworkBounds(twin).output_bounds(box, relaxation)
    np.testing.assert_allclose(lo, dlo, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(hi, dhi, rtol=1e-9, atol=1e-9)
    acts = np.array([0, 1, 2, 3])
    np.testing.assert_allclose(
        margin_bounds(net, box, acts, relaxation),
        margin_bounds(twin, box, acts, relaxation),
        rtol=1e-9,
        atol=1e-9,
    )


def _samples(box: Box, rng, n: int) -> np.ndarray:
    """``(B, n, k)`` float32 points of each box: random, and random vertices."""
    lo, hi = box.lower[:, None], box.upper[:, None]
    inside = rng.uniform(lo, hi, (len(box.lower), n, box.lower.shape[1]))
    vertex = np.where(rng.random(inside.shape) < 0.5, lo, hi)
    pts = np.concatenate([inside, vertex], axis=1).astype(np.float32)  # corners are float32
    return np.clip(pts, box.lower[:, None], box.upper[:, None]).astype(np.float32)


@pytest.mark.parametrize("truncate", [False, True])
@pytest.mark.parametrize("relaxation", list(Relaxation))
def test_conv_bounds_contain_sampled_outputs_and_margins(relaxation, truncate, monkeypatch):
    if truncate:  # intermediate backward passes stop early, as on a Nature CNN at 84x84
        monkeypatch.setattr(propagate, "MAX_BACKWARD_ENTRIES", 2000)
    net = small_cnn(torch.float32, seed=2)
    rng = np.random.default_rng(4)
    centre = rng.uniform(0, 4, (3, 3 * 11 * 11))
    box = Box(centre - 0.2, centre + 0.2).float32_hull()
    lo, hi = NetworkBounds(net).output_bounds(box, relaxation)
    x = _samples(box, rng, 300)
    with torch.no_grad():
        out = net(torch.as_tensor(x.reshape(-1, 3, 11, 11))).numpy().astype(np.float64)
    out = out.reshape(3, -1, 4)
    assert (lo[:, None] <= out).all() and (out <= hi[:, None]).all()
    acts = out[:, 0].argmax(axis=1)
    margins = margin_bounds(net, box, acts, relaxation)
    own = np.take_along_axis(out, acts[:, None, None], axis=2)  # (B, n, 1)
    gaps = own - out  # (B, n, m), zero in column a where the margin bound is +inf
    gaps[np.arange(3), :, acts] = np.inf
    assert (margins[:, None] <= gaps).all()


def test_truncated_backward_is_between_ibp_and_full_crown(monkeypatch):
    net = small_cnn(torch.float32, seed=5)
    rng = np.random.default_rng(6)
    centre = rng.uniform(0, 4, (3, 3 * 11 * 11))
    box = Box(centre - 0.1, centre + 0.1).float32_hull()
    width = {}
    for name, limit in (("full", 2**23), ("truncated", 1500), ("none", 0)):
        monkeypatch.setattr(propagate, "MAX_BACKWARD_ENTRIES", limit)
        lo, hi = NetworkBounds(net).output_bounds(box, Relaxation.CROWN)
        width[name] = hi - lo
    ops = network_ops(net)
    monkeypatch.setattr(propagate, "MAX_BACKWARD_ENTRIES", 1500)
    starts = [propagate._backward_start(ops, i) for i in (2, 4)]
    assert starts == [2, 3]  # the second conv keeps IBP, the dense layer starts at its input
    ibp_lo, ibp_hi = NetworkBounds(net).output_bounds(box, Relaxation.IBP)
    tol = 1e-9
    assert (width["full"] <= width["truncated"] + tol).all()
    assert (width["truncated"] <= width["none"] + tol).all()
    assert (width["none"] <= ibp_hi - ibp_lo + tol).all()
    assert (width["full"] < width["none"] - tol).any()


def test_nature_cnn_at_84x84_is_bounded():
    pol = AbstractPolicy.cnn(ImageGrid((4, 84, 84)), 3, seed=0)
    bounds = NetworkBounds(pol.net)  # no dense 12800 x 56448 matrix
    assert isinstance(bounds.ops[0], Conv)
    frame = np.random.default_rng(0).integers(0, 256, (1, 4, 84, 84)).astype(np.float64)
    feats = pol.grid.features(pol.grid.cell_index(frame)).reshape(1, -1).astype(np.float64)
    box = Box(feats, feats + 8 * (np.arange(feats.shape[1]) % 97 == 0))
    for relaxation in Relaxation:
        lo, hi = bounds.output_bounds(box, relaxation)
        with torch.no_grad():
            for x in (box.lower, box.upper):
                out = pol.net(torch.as_tensor(x, dtype=torch.float32).reshape(1, 8, 84, 84))
                assert (lo <= out.numpy()).all() and (out.numpy() <= hi).all()
