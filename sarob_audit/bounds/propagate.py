"""Bound propagation through a chain of affine maps and activations: IBP and CROWN.

Both take a batch of input boxes ``x in [lo, hi]`` ``(B, k)`` and give sound bounds, in float64,
on the outputs of the network *as the policy executes it* (float32 rounding included, see
:mod:`sarob_audit.bounds.rounding`).

**IBP** (interval bound propagation, Gowal et al. 2018) pushes a box through each step. An
affine map ``y = W x + b`` sends the box with centre ``c`` and radius ``r`` to

    [W c + b - |W| r - s,  W c + b + |W| r + s]

with ``s`` the execution error of the map plus our float64 error; an activation ``f`` sends
``[l, u]`` to its interval image (``[f(l), f(u)]`` for monotone ``f``, widened by its error).

**CROWN** (Zhang et al. 2018) bounds a linear specification ``C y_L`` of the output from below by
a backward pass. Starting with ``A = C``, it walks the steps from the last to the first:

* affine ``z = W x + b + e`` (``|e| <= E``):   ``A z >= (A W) x + A b - |A| E``, so ``A <- A W``;
* activation ``h = f(z) + e'``, with lines ``sl z + bl <= f(z) <= su z + bu`` on the
  pre-activation bounds ``[l, u]``:

      A h >= A+ (sl z + bl) + A- (su z + bu) - |A| E',    so  A <- A+ sl + A- su

  (``A+ = max(A, 0)``, ``A- = min(A, 0)``, products per neuron);
* at the input box: ``min_x A x = A c - |A| r``.

The sum of the constants, minus the slack terms and our float64 error (each step adds the
relative float64 error bound times the same step computed on absolute values), is the lower
bound. Upper bounds are ``-lower(-C)``. CROWN's result is intersected with the interval
bound, which is sometimes tighter on a row (both are sound). Pre-activation bounds of every activation after the
first are themselves computed by CROWN (specification ``[I; -I]``) and intersected with IBP's,
both being sound.

**Convolutions** (:class:`~sarob_audit.bounds.network.Conv`) take the same steps without their
matrix: ``W c`` and ``|W| r`` are ``conv2d`` with ``W`` and ``|W|``, and ``A <- A W`` is
``conv_transpose2d`` of ``A`` in image shape. The backward pass of the final specification (a few
rows, one per action) always reaches the input. The ``[I; -I]`` pass of a wide intermediate layer
would not fit (the second convolution of a Nature CNN on 84x84 frames has 10368 rows over 56448
inputs, 4.7 GB per box): such a pass starts at the latest step that fits
:data:`MAX_BACKWARD_ENTRIES`, from that step's input interval (a box containing every value the
step can receive, hence sound), and a layer with no such step keeps its IBP interval. On a Nature
CNN this is IBP through the convolutions, CROWN for the dense layer from the last convolutions'
intervals, and CROWN from the input for the margins: the CROWN-IBP split.
"""

from __future__ import annotations

from enum import Enum

import torch

from sarob_audit.bounds.network import LINEAR, Affine, Conv, Elementwise, Op
from sarob_audit.bounds.rounding import centre_radius, down, rel64, up

Interval = tuple[torch.Tensor, torch.Tensor]


class Relaxation(str, Enum):
    """How the bounds relax the network."""

    IBP = "ibp"
    """Interval bound propagation: boxes through every layer (fast, loose)."""
    CROWN = "crown"
    """Linear backward relaxation (CROWN): tighter, a few times slower."""


def _absmax(iv: Interval) -> torch.Tensor:
    return torch.maximum(iv[0].abs(), iv[1].abs())


def _affine_ibp(op: Affine, lo, hi, r64: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    c, r = centre_radius(lo, hi)  # (B, k)
    zc = op.apply(c) + op.bias  # (B, m)
    zr = op.apply_abs(r)
    err = op.exec_error(_absmax((lo, hi)))
    mag = op.apply_abs(c.abs() + r) + op.bias.abs() + zc.abs() + zr + err
    slack = err + r64 * mag
    return down(zc - zr - slack), up(zc + zr + slack), err


def _act_ibp(op: Elementwise, lo, hi) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    flo, fhi = op.act.ibp(lo, hi)
    err = op.act.exec_error(_absmax((flo, fhi)), _absmax((lo, hi)), op.unit)
    exact = err == 0  # no execution error: the activation's own image is already outward
    return (
        torch.where(exact, flo, down(flo - err)),
        torch.where(exact, fhi, up(fhi + err)),
        err,
    )


def _mv(a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``|A|``-style products ``(B, k) -> (B, S)`` for a shared ``(S, k)`` or batched ``A``."""
    if a.dim() == 2:
        return v @ a.T
    return (a * v.unsqueeze(1)).sum(-1)


def _backward(ops: list[Op], bounds, errs, spec: torch.Tensor, r64: float):
    """CROWN lower bound ``(B, S)`` of ``spec @ output``, and its input coefficients ``A``.

    ``spec`` is ``(S, m)``, shared by every box, or ``(B, S, m)``. ``bounds[i]`` bounds the
    input of ``ops[i]``; ``errs[i]`` is that step's execution error. While the coefficients are
    still shared (before the first activation), they stay ``(S, k)``; right after it they are
    kept factored as ``A+ diag(sl) + A- diag(su)`` and multiplied into the next weight matrix
    directly, so the ``(B, S, k)`` tensor of the widest layer is never formed.
    """
    batch = bounds[0][0].shape[0]
    rows = spec.shape[-2]
    a = spec
    factored = None  # (A+, A-, sl, su) of a shared A+ / A- and per-box slopes
    const = spec.new_zeros(batch, rows)
    # The allowance for execution error and for our own rounding: each step adds |A| times its
    # execution error plus r64 times the step's magnitude (its products on absolute values).
    slack = spec.new_zeros(batch, rows)
    for i in reversed(range(len(ops))):
        op, iv = ops[i], bounds[i]
        if isinstance(op, LINEAR):
            size = op.apply_abs(_absmax(iv)) + op.bias.abs()  # (B, m)
            vec = errs[i] + r64 * (size + errs[i])
            if factored is not None:
                ap, an, sl, su = factored  # (S, m) shared, (B, m) per box
                slack = slack + (vec * sl.abs()) @ ap.T - (vec * su.abs()) @ an.T
                const = const + (op.bias * sl) @ ap.T + (op.bias * su) @ an.T
                if isinstance(op, Conv):  # (B, S, m) is the small side of a convolution
                    a = op.pullback(ap * sl.unsqueeze(1) + an * su.unsqueeze(1))
                else:
                    w = op.weight
                    a = ap @ (sl.unsqueeze(-1) * w) + an @ (su.unsqueeze(-1) * w)  # (B, S, k)
                factored = None
            else:
                slack = slack + _mv(a.abs(), vec)
                const = const + a @ op.bias
                a = op.pullback(a)  # (S, k) or (B, S, k)
        else:
            if factored is not None:  # two activations in a row: form A
                ap, an, sl, su = factored
                a, factored = ap * sl.unsqueeze(1) + an * su.unsqueeze(1), None
            sl, bl, su, bu = op.act.lines(*iv)  # (B, h) each
            size = torch.maximum(sl.abs(), su.abs()) * _absmax(iv)
            size = size + torch.maximum(bl.abs(), bu.abs())  # (B, h)
            vec = errs[i] * (1 + r64) + r64 * size
            slack = slack + _mv(a.abs(), vec)
            ap, an = a.clamp(min=0), a.clamp(max=0)
            if a.dim() == 2:
                const = const + bl @ ap.T + bu @ an.T
                factored = (ap, an, sl, su)
            else:
                const = const + (ap * bl.unsqueeze(1) + an * bu.unsqueeze(1)).sum(-1)
                a = ap * sl.unsqueeze(1) + an * su.unsqueeze(1)
    if factored is not None:
        ap, an, sl, su = factored
        a = ap * sl.unsqueeze(1) + an * su.unsqueeze(1)
    c, r = centre_radius(*bounds[0])
    a_abs = a.abs()
    value = _mv(a, c) - _mv(a_abs, r) + const
    mag = _mv(a_abs, c.abs() + r) + const.abs() + slack
    lower = down(value - slack - r64 * mag)
    return torch.nan_to_num(lower, nan=-torch.inf), a


def _r64(ops: list[Op]) -> float:
    width = max(op.width for op in ops if isinstance(op, LINEAR))
    return rel64(width, len(ops))


#: Most coefficients per box (rows times the widest input walked) of a backward pass that
#: bounds an intermediate layer. Below it the pass goes back to the network's input, as CROWN
#: does; above it (the convolutions of a Nature CNN on 84x84 frames: 10368 rows over 56448
#: inputs for the second one) it stops at the latest step it can afford and starts from that
#: step's interval, and where it could only start at the layer itself the layer keeps its IBP
#: interval. Every MLP of a few thousand units stays below it, so their bounds are CROWN's.
MAX_BACKWARD_ENTRIES = 2**23


def _backward_start(ops: list[Op], i: int) -> int:
    """The first step of the backward pass that bounds the output of ``ops[i]``: ``0`` (the
    input) when its ``2 m`` rows over the widest input it walks stay within
    :data:`MAX_BACKWARD_ENTRIES`, else the earliest later step that does (``i``: none)."""
    rows = 2 * ops[i].n_out
    start, widest = i, ops[i].n_in
    while start > 0:
        n_in = _input_width(ops, start - 1)
        if rows * max(widest, n_in) > MAX_BACKWARD_ENTRIES:
            break
        start, widest = start - 1, max(widest, n_in)
    return start


def _input_width(ops: list[Op], j: int) -> int:
    """Number of inputs of ``ops[j]`` (an activation has as many as the step before gives)."""
    for op in reversed(ops[: j + 1]):
        if isinstance(op, LINEAR):
            return op.n_in if op is ops[j] else op.n_out
    raise AssertionError("a network starts with a linear step")


def forward_bounds(ops: list[Op], lo, hi, relaxation: Relaxation) -> tuple[list[Interval], list]:
    """Intervals of the input of every step and of the output, and each step's execution error.

    Returns ``(bounds, errs)`` with ``len(bounds) == len(ops) + 1``.
    """
    r64 = _r64(ops)
    bounds: list[Interval] = [(lo, hi)]
    errs: list[torch.Tensor] = []
    for i, op in enumerate(ops):
        lo, hi = bounds[i]
        if isinstance(op, LINEAR):
            nlo, nhi, err = _affine_ibp(op, lo, hi, r64)
            followed = i + 1 < len(ops) and isinstance(ops[i + 1], Elementwise)
            start = _backward_start(ops, i) if relaxation is Relaxation.CROWN else i
            if start < i and followed:
                crown, _ = _backward(
                    ops[start : i + 1], bounds[start:], [*errs, err][start:], _pm_eye(nlo), r64
                )
                m = nlo.shape[1]
                nlo, nhi = torch.maximum(nlo, crown[:, :m]), torch.minimum(nhi, -crown[:, m:])
        else:
            nlo, nhi, err = _act_ibp(op, lo, hi)
        errs.append(err)
        bounds.append((nlo, nhi))
    return bounds, errs


def _pm_eye(like: torch.Tensor) -> torch.Tensor:
    """``(2m, m)``: the specification ``[I; -I]`` for both bounds of ``m`` values."""
    m = like.shape[1]
    eye = torch.eye(m, dtype=like.dtype)
    return torch.cat([eye, -eye])


def spec_lower_bounds(
    ops: list[Op], lo: torch.Tensor, hi: torch.Tensor, spec: torch.Tensor, relaxation: Relaxation
) -> torch.Tensor:
    """Sound lower bounds ``(B, S)`` of ``spec @ output`` over the boxes ``[lo, hi]`` ``(B, k)``.

    ``spec`` is ``(B, S, m)``. With IBP the output interval is combined row by row
    (``C+ lo + C- hi``); with CROWN the backward pass starts from ``spec`` itself, which is far
    tighter for differences of outputs than subtracting their separate bounds.
    """
    return spec_bounds_and_slopes(ops, lo, hi, spec, relaxation)[0]


def spec_bounds_and_slopes(
    ops: list[Op], lo: torch.Tensor, hi: torch.Tensor, spec: torch.Tensor, relaxation: Relaxation
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """:func:`spec_lower_bounds` and, for CROWN, the coefficients ``A`` ``(B, S, k)`` of its
    linear lower bound ``A x + c`` (``None`` for IBP): ``|A| (hi - lo) / 2`` says how much each
    input's width costs each row, which is what a branch and bound should split."""
    bounds, errs = forward_bounds(ops, lo, hi, relaxation)
    r64 = _r64(ops)
    olo, ohi = bounds[-1]
    value = _mv(spec.clamp(min=0), olo) + _mv(spec.clamp(max=0), ohi)
    mag = _mv(spec.abs(), _absmax((olo, ohi)))
    interval = torch.nan_to_num(down(value - r64 * mag), nan=-torch.inf)
    if relaxation is Relaxation.IBP:
        return interval, None
    # CROWN is not tighter than the interval on every row (a chord can be loose), and both are
    # sound, so the larger of the two lower bounds is.
    crown, a = _backward(ops, bounds, errs, spec, r64)
    return torch.maximum(crown, interval), a.expand(lo.shape[0], *a.shape[-2:])


def output_interval(ops: list[Op], lo, hi, relaxation: Relaxation) -> Interval:
    """Sound ``(lo, hi)`` ``(B, m)`` of the outputs over the boxes."""
    bounds, errs = forward_bounds(ops, lo, hi, relaxation)
    olo, ohi = bounds[-1]
    if relaxation is Relaxation.CROWN:
        crown, _ = _backward(ops, bounds, errs, _pm_eye(olo), _r64(ops))
        m = olo.shape[1]
        olo, ohi = torch.maximum(olo, crown[:, :m]), torch.minimum(ohi, -crown[:, m:])
    return olo, ohi
