"""A torch network as the chain of affine maps and activations that the bounds propagate.

:func:`network_ops` lowers an ``nn.Sequential`` (what :func:`~sarob_audit.core.policy.build_network`
builds; nested ``Sequential`` are flattened; the boxes are ``(B, n)`` vectors, on which ``Flatten``
is the identity) into a list of :class:`Affine` and
:class:`Elementwise` steps, with weights cast to float64. Each layer type has one entry in
``LAYERS``, a function from the module to its steps, so another layer (a ``Conv2d`` lowered to
the affine map of its unfolded matrix, say) is one more entry.

>>> from torch import nn
>>> [type(op).__name__ for op in network_ops(nn.Sequential(nn.Linear(2, 3), nn.ReLU()))]
['Affine', 'Elementwise']
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import torch
from torch import nn

from sarob_audit.bounds.activations import ELU, Activation, PiecewiseLinear, SShaped, Swish
from sarob_audit.bounds.rounding import exec_tiny, exec_unit, gamma
from sarob_audit.core.policy import FrameConv2d
from sarob_audit.errors import BoundsError


@dataclass(frozen=True)
class Affine:
    """``y = W x + b`` in float64, with what its float execution may add.

    The policy executes ``W_exec f + b`` on the executed input ``f``; ``|f| <= P |x|`` for the
    non-negative matrix ``P = exec_input`` (identity when ``None``). That differs from the map
    propagated here only when the first layer is folded over a box of cells (see
    :mod:`sarob_audit.bounds.cells`).
    """

    weight: torch.Tensor
    """``(m, k)`` float64."""
    bias: torch.Tensor
    """``(m,)`` float64."""
    exec_weight_abs: torch.Tensor
    """``(m, k_exec)`` absolute values of the weights as executed."""
    exec_bias_abs: torch.Tensor
    """``(m,)`` absolute values of the bias as executed."""
    exec_input: torch.Tensor | None
    """``(k_exec, k)`` non-negative: bounds the executed input's magnitude from ``|x|``."""
    unit: float
    """Unit roundoff of the executed matmul."""
    tiny: float
    """Smallest normal number of the executed dtype."""

    def exec_error(self, x_max: torch.Tensor) -> torch.Tensor:
        """``(B, m)`` bound on ``|executed y - (W x + b)|`` given ``|x| <= x_max`` ``(B, k)``."""
        f_max = x_max if self.exec_input is None else x_max @ self.exec_input.T
        k = self.exec_weight_abs.shape[1]
        mag = f_max @ self.exec_weight_abs.T + self.exec_bias_abs  # (B, m)
        return gamma(k + 1, self.unit) * mag + 2 * (k + 1) * self.tiny


@dataclass(frozen=True)
class Elementwise:
    """An activation applied to every element.

    ``unit`` is the roundoff of the dtype the network executes in (set by :func:`network_ops`).
    """

    act: Activation
    unit: float


Op = Affine | Elementwise

SUPPORTED = (
    "Linear, ReLU, LeakyReLU (slope in [0, 1]), ELU (alpha in (0, 1]), Tanh, Sigmoid, SiLU, "
    "GELU, Identity, Flatten, FrameConv2d (a convolution that knows its input size)"
)


def _unsupported(module: nn.Module, why: str = "") -> BoundsError:
    detail = f" ({why})" if why else ""
    return BoundsError(
        f"bounds do not support layer {module!r}{detail}: supported are {SUPPORTED}; "
        "--strategy global still works where the grid can be swept"
    )


def _linear(m: nn.Linear) -> list[Op]:
    w = m.weight.detach()
    b = m.bias.detach() if m.bias is not None else torch.zeros(w.shape[0], dtype=w.dtype)
    return [
        Affine(
            weight=w.to(torch.float64),
            bias=b.to(torch.float64),
            exec_weight_abs=w.to(torch.float64).abs(),
            exec_bias_abs=b.to(torch.float64).abs(),
            exec_input=None,
            unit=exec_unit(w.dtype),
            tiny=exec_tiny(w.dtype),
        )
    ]


def _elementwise(act: Activation) -> Callable[[nn.Module], list[Op]]:
    return lambda m: [Elementwise(act, 0.0)]


def _leaky(m: nn.LeakyReLU) -> list[Op]:
    if not 0.0 <= m.negative_slope <= 1.0:
        raise _unsupported(m, "negative slope outside [0, 1]")
    act = PiecewiseLinear(float(m.negative_slope), name="LeakyReLU", exec_rel=1.0)
    return [Elementwise(act, 0.0)]


def _elu(m: nn.ELU) -> list[Op]:
    if not 0.0 < m.alpha <= 1.0:
        raise _unsupported(m, "alpha outside (0, 1]")
    return [Elementwise(ELU(float(m.alpha)), 0.0)]


def _flatten(m: nn.Flatten) -> list[Op]:
    if (m.start_dim, m.end_dim) != (1, -1):
        raise _unsupported(
            m, "only Flatten(1, -1), the identity on (B, n) vectors and on C-order flattened images"
        )
    return []


#: Largest unfolded convolution (entries of its dense matrix) the bounds build: 2^25 float64
#: entries is 256 MiB. The Nature CNN's first layer on 84x84 frames (12800 x 56448) is far above.
MAX_CONV_ENTRIES = 2**25


def _unfolded(w: torch.Tensor, in_hw, out_hw, stride) -> torch.Tensor:
    """The ``(O Ho Wo, C H W)`` matrix of a convolution without padding: row ``(o, y, x)`` holds
    ``w[o, c, i, j]`` at column ``(c, y s + i, x s + j)``, every other entry zero."""
    o_ch, c_ch, kh, kw = w.shape
    (h, wd), (ho, wo), (sy, sx) = in_hw, out_hw, stride
    o, y, x, c, i, j = torch.meshgrid(
        *(torch.arange(n) for n in (o_ch, ho, wo, c_ch, kh, kw)), indexing="ij"
    )
    rows = (o * ho + y) * wo + x
    cols = (c * h + y * sy + i) * wd + x * sx + j
    dense = torch.zeros(o_ch * ho * wo, c_ch * h * wd, dtype=torch.float64)
    dense[rows.reshape(-1), cols.reshape(-1)] = w[o, c, i, j].reshape(-1)
    return dense


def _conv(m: nn.Module) -> list[Op]:
    """A :class:`~sarob_audit.core.policy.FrameConv2d` as the affine map of its unfolded matrix.

    Each entry of the matrix is one weight (times the input scale, a power of two): exact;
    ``tests/images`` checks it against the convolution of every unit input. Inputs
    and outputs are flattened in C order, as ``Flatten(1, -1)`` and the image boxes are. The
    executed convolution is a dot product of ``C k k`` terms per output in some order, which the
    ``Affine`` error model (``gamma`` of the dense width, larger still) covers.
    """
    in_hw = getattr(m, "in_hw", None)
    if in_hw is None:
        raise _unsupported(m, "a plain Conv2d does not know its input size: use FrameConv2d")
    if m.groups != 1 or tuple(m.dilation) != (1, 1) or m.padding not in ((0, 0), "valid"):
        raise _unsupported(m, "only groups=1, dilation 1, no padding")
    n_in = m.in_channels * in_hw[0] * in_hw[1]
    n_out = m.out_channels * m.out_hw[0] * m.out_hw[1]
    if n_in * n_out > MAX_CONV_ENTRIES:
        raise BoundsError(
            f"the convolution {m.in_channels}x{in_hw[0]}x{in_hw[1]} -> "
            f"{m.out_channels}x{m.out_hw[0]}x{m.out_hw[1]} unfolds to {n_out} x {n_in} weights, "
            f"above the bounds' limit of {MAX_CONV_ENTRIES:,} entries: certify a smaller CNN"
        )
    w = m.weight.detach().to(torch.float64) * m.input_scale  # (O, C, kh, kw)
    dense = _unfolded(w, in_hw, m.out_hw, m.stride)
    b = m.bias.detach() if m.bias is not None else torch.zeros(m.out_channels)
    bias = b.to(torch.float64).repeat_interleave(m.out_hw[0] * m.out_hw[1])
    return [
        Affine(
            weight=dense,
            bias=bias,
            exec_weight_abs=dense.abs(),
            exec_bias_abs=bias.abs(),
            exec_input=None,
            unit=exec_unit(m.weight.dtype),
            tiny=exec_tiny(m.weight.dtype),
        )
    ]


def _gelu(m: nn.GELU) -> list[Op]:
    if m.approximate != "none":
        raise _unsupported(m, "only the exact erf form")
    return [Elementwise(Swish("gelu", name="GELU"), 0.0)]


#: Module type -> its lowering. One entry per supported layer.
LAYERS: dict[type[nn.Module], Callable[[nn.Module], list[Op]]] = {
    nn.Linear: _linear,
    nn.ReLU: _elementwise(PiecewiseLinear(0.0, name="ReLU", exec_rel=0.0)),
    nn.LeakyReLU: _leaky,
    nn.ELU: _elu,
    nn.Tanh: _elementwise(SShaped("tanh", name="Tanh")),
    nn.Sigmoid: _elementwise(SShaped("sigmoid", name="Sigmoid")),
    nn.SiLU: _elementwise(Swish("silu", name="SiLU", exec_pre=0.0)),
    nn.GELU: _gelu,
    nn.Identity: lambda m: [],
    nn.Flatten: _flatten,
    FrameConv2d: _conv,
}


def _modules(net: nn.Module):
    if type(net) is nn.Sequential:
        for child in net:
            yield from _modules(child)
    else:
        yield net


def network_ops(net: nn.Module) -> list[Op]:
    """Lower ``net`` to bound-propagation steps, or raise :class:`BoundsError` naming the layer."""
    ops: list[Op] = []
    for module in _modules(net):
        lower = LAYERS.get(type(module))
        if lower is None:
            raise _unsupported(module)
        ops.extend(lower(module))
    param = next(net.parameters(), None)
    unit = exec_unit(param.dtype if param is not None else torch.float32)
    ops = [replace(op, unit=unit) if isinstance(op, Elementwise) else op for op in ops]
    if not ops or not isinstance(ops[0], Affine):
        raise BoundsError(
            "bounds need a network that starts with a Linear layer (or a FrameConv2d); "
            "--strategy global still works where the grid can be swept"
        )
    return ops


def check_supported(net: nn.Module) -> None:
    """Raise :class:`BoundsError` if the bounds cannot handle ``net``."""
    network_ops(net)
