"""A torch network as the chain of affine maps and activations that the bounds propagate.

:func:`network_ops` lowers an ``nn.Sequential`` (what :func:`~sarob_audit.core.policy.build_network`
builds; nested ``Sequential`` are flattened; the boxes are ``(B, n)`` vectors, on which ``Flatten``
is the identity) into a list of :class:`Affine`, :class:`Conv` and
:class:`Elementwise` steps, with weights cast to float64. Each layer type has one entry in
``LAYERS``, a function from the module to its steps, so another layer is one more entry.
The two linear steps share one surface (``apply``, ``apply_abs``, ``pullback``, ``bias``,
``exec_error``, ``n_in``, ``n_out``, ``width``), which is all the propagation uses: a
:class:`Conv` runs ``conv2d`` forward and ``conv_transpose2d`` backward on the flattened boxes
and never forms its matrix.

>>> from torch import nn
>>> [type(op).__name__ for op in network_ops(nn.Sequential(nn.Linear(2, 3), nn.ReLU()))]
['Affine', 'Elementwise']
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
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

    @property
    def n_in(self) -> int:
        return self.weight.shape[1]

    @property
    def n_out(self) -> int:
        return self.weight.shape[0]

    @property
    def width(self) -> int:
        """Most terms of one float64 sum in :meth:`apply` or :meth:`pullback`."""
        return max(self.weight.shape)

    def apply(self, x: torch.Tensor) -> torch.Tensor:
        """``W x`` for rows ``x`` ``(..., k)`` -> ``(..., m)`` (no bias)."""
        return x @ self.weight.T

    def apply_abs(self, x: torch.Tensor) -> torch.Tensor:
        """``|W| x`` for rows ``x`` ``(..., k)`` -> ``(..., m)``."""
        return x @ self.weight.abs().T

    def pullback(self, a: torch.Tensor) -> torch.Tensor:
        """``A W`` for coefficients ``A`` ``(..., m)`` -> ``(..., k)``."""
        return a @ self.weight


@dataclass(frozen=True)
class Conv:
    """A convolution without padding, ``y = W * x + b``, on C-order flattened images, in float64.

    The same linear map as the unfolded ``(O Ho Wo, C H W)`` matrix of the convolution, without
    forming it: ``apply`` is ``conv2d``, ``apply_abs`` is ``conv2d`` with ``|W|`` (IBP's radius,
    ``|W| r``), ``pullback`` is ``conv_transpose2d`` (CROWN's ``A <- A W``, the adjoint of the
    convolution), with ``output_padding`` restoring the rows and columns a stride leaves unread.
    Each output of ``conv2d`` is a float64 sum of ``C kh kw`` products plus the bias, each entry of
    ``conv_transpose2d`` a sum of at most ``O kh kw`` products, both below :attr:`width` terms,
    which the propagation's float64 allowance (``rel64`` of the widest step) covers.

    **Execution.** The policy runs the convolution in float32 (oneDNN's direct algorithm or
    im2col and a GEMM on CPU): every output is a dot product of ``C kh kw`` products and the bias,
    summed in some order, so it is modelled as ``W * x + b + e`` with
    ``|e| <= gamma(C kh kw + 1) (|W| * |x| + |b|) + 2 (C kh kw + 1) tiny``, the :class:`Affine`
    model with the dot product's true length (the unfolded matrix's width ``C H W`` would be a
    hundred times looser). A convolution algorithm that does not sum products (Winograd, FFT) is
    outside this model; torch uses none on CPU for float32 unless asked.
    """

    weight: torch.Tensor
    """``(O, C, kh, kw)`` float64, the input scale folded in (a power of two: exact)."""
    bias_per_channel: torch.Tensor
    """``(O,)`` float64."""
    in_shape: tuple[int, int, int]
    """``(C, H, W)`` of the input."""
    out_shape: tuple[int, int, int]
    """``(O, Ho, Wo)`` of the output."""
    stride: tuple[int, int]
    unit: float
    """Unit roundoff of the executed convolution."""
    tiny: float
    """Smallest normal number of the executed dtype."""

    @property
    def n_in(self) -> int:
        c, h, w = self.in_shape
        return c * h * w

    @property
    def n_out(self) -> int:
        o, h, w = self.out_shape
        return o * h * w

    @property
    def width(self) -> int:
        return self.n_in + self.n_out

    @property
    def bias(self) -> torch.Tensor:
        """``(O Ho Wo,)`` the bias of every output, C order."""
        return self.bias_per_channel.repeat_interleave(self.out_shape[1] * self.out_shape[2])

    def _conv(self, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        y = F.conv2d(x.reshape(-1, *self.in_shape), w, stride=self.stride)
        return y.reshape(*lead, self.n_out)

    def apply(self, x: torch.Tensor) -> torch.Tensor:
        """``W * x`` for flattened images ``(..., C H W)`` -> ``(..., O Ho Wo)`` (no bias)."""
        return self._conv(x, self.weight)

    def apply_abs(self, x: torch.Tensor) -> torch.Tensor:
        """``|W| * x``."""
        return self._conv(x, self.weight.abs())

    def pullback(self, a: torch.Tensor) -> torch.Tensor:
        """``A W`` for coefficients ``A`` ``(..., O Ho Wo)`` -> ``(..., C H W)``."""
        lead = a.shape[:-1]
        _, h, w = self.in_shape
        _, ho, wo = self.out_shape
        kh, kw = self.weight.shape[2:]
        pad = (h - (ho - 1) * self.stride[0] - kh, w - (wo - 1) * self.stride[1] - kw)
        x = F.conv_transpose2d(
            a.reshape(-1, *self.out_shape), self.weight, stride=self.stride, output_padding=pad
        )
        return x.reshape(*lead, self.n_in)

    def exec_error(self, x_max: torch.Tensor) -> torch.Tensor:
        """``(B, m)`` bound on ``|executed y - (W * x + b)|`` given ``|x| <= x_max``."""
        k = self.in_shape[0] * self.weight.shape[2] * self.weight.shape[3]
        mag = self.apply_abs(x_max) + self.bias.abs()
        return gamma(k + 1, self.unit) * mag + 2 * (k + 1) * self.tiny


@dataclass(frozen=True)
class Elementwise:
    """An activation applied to every element.

    ``unit`` is the roundoff of the dtype the network executes in (set by :func:`network_ops`).
    """

    act: Activation
    unit: float


Op = Affine | Conv | Elementwise

#: The linear steps (``isinstance(op, LINEAR)``).
LINEAR = (Affine, Conv)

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


def _conv_unit(dtype: torch.dtype) -> float:
    """Unit roundoff of convolutions executed in ``dtype``: that of matmuls, or coarser where
    oneDNN was told to run float32 convolutions in TF32 or bfloat16."""
    unit = exec_unit(dtype)
    if dtype == torch.float32:
        conv = getattr(getattr(torch.backends, "mkldnn", None), "conv", None)
        precision = getattr(conv, "fp32_precision", "none")
        unit = max(unit, {"tf32": 2.0**-11, "bf16": 2.0**-8}.get(precision, unit))
    return unit


def _conv(m: nn.Module) -> list[Op]:
    """A :class:`~sarob_audit.core.policy.FrameConv2d` as a :class:`Conv` step.

    The input scale (a power of two) is folded into the float64 weights, which is exact. Inputs
    and outputs are flattened in C order, as ``Flatten(1, -1)`` and the image boxes are.
    """
    in_hw = getattr(m, "in_hw", None)
    if in_hw is None:
        raise _unsupported(m, "a plain Conv2d does not know its input size: use FrameConv2d")
    if m.groups != 1 or tuple(m.dilation) != (1, 1) or m.padding not in ((0, 0), "valid"):
        raise _unsupported(m, "only groups=1, dilation 1, no padding")
    w = m.weight.detach().to(torch.float64) * m.input_scale  # (O, C, kh, kw)
    b = m.bias.detach() if m.bias is not None else torch.zeros(m.out_channels)
    return [
        Conv(
            weight=w,
            bias_per_channel=b.to(torch.float64),
            in_shape=(m.in_channels, *in_hw),
            out_shape=(m.out_channels, *m.out_hw),
            stride=tuple(m.stride),
            unit=_conv_unit(m.weight.dtype),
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
    if not ops or not isinstance(ops[0], LINEAR):
        raise BoundsError(
            "bounds need a network that starts with a Linear layer (or a FrameConv2d); "
            "--strategy global still works where the grid can be swept"
        )
    return ops


def check_supported(net: nn.Module) -> None:
    """Raise :class:`BoundsError` if the bounds cannot handle ``net``."""
    network_ops(net)
