"""Outward rounding: the constants and helpers that keep every bound sound under float error.

Two kinds of float error could make a bound optimistic, and both are covered.

1. **Our own float64 arithmetic.** A sum of ``k`` products computed in float64, in any order,
   with or without FMA, differs from the exact sum by at most
   ``gamma(k) * sum |terms|`` with ``gamma(k) = k u / (1 - k u)`` and ``u = 2^-53`` (Higham,
   *Accuracy and Stability of Numerical Algorithms*, section 3.1). Each propagation step adds
   ``REL64 * magnitude`` to its slack, where *magnitude* is the same computation on absolute
   values and ``REL64`` is ``gamma`` of a count larger than any such sum (see
   :func:`rel64`). A last ``nextafter`` step covers the subtraction of the slack itself.
2. **The network as the policy executes it.** The policy runs the network in float32, so the
   action it takes is ``argmax`` of the *float32* outputs, not of the real-valued function of
   the same weights. Every executed affine map ``y = W x + b`` with ``k`` inputs is modelled as
   ``W x + b + e`` with ``|e| <= gamma_exec(k + 1) (|W| |x| + |b|) + 2 (k + 1) tiny`` (the
   second term covers flush-to-zero of subnormals), and every executed activation as
   ``act(z) + e'`` with ``|e'| <= rel |act(z)| + abs`` (16 units in the last place for the
   library's tanh/exp, far above their documented 1-4 ulp). The bounds then contain the
   executed outputs, which is what the certificates speak about.

``gamma_exec`` uses the executed dtype's unit roundoff; for float32 that is ``2^-24`` unless
torch was told to use reduced-precision matmuls (``torch.set_float32_matmul_precision``), in
which case the unit of TF32 (``2^-11``) or bfloat16 (``2^-8``) is used.
"""

from __future__ import annotations

import torch

#: Unit roundoff of float64.
U64 = 2.0**-53

#: Below every float64 rounding error of interest that is not relative (underflow); added to
#: each slack so that a zero slack can never appear where an underflow happened.
TINY64 = 2.0**-1000


def gamma(k: int, unit: float) -> float:
    """``gamma(k) = k u / (1 - k u)``: the relative error bound of a ``k``-term dot product."""
    ku = k * unit
    if ku >= 0.5:
        raise ValueError(f"dot product of {k} terms is too long for unit roundoff {unit}")
    return ku / (1 - ku)


def rel64(width: int, depth: int) -> float:
    """Relative float64 error bound of one propagation of a network with these sizes.

    ``width`` is the widest layer, ``depth`` the number of steps: each step's own dot products
    have at most ``width + 2`` terms, and the running constant and slack sums have at most
    ``2 depth + 2`` terms; the factor 2 is headroom.
    """
    return 2 * gamma(width + 2 * depth + 8, U64)


def exec_unit(dtype: torch.dtype) -> float:
    """Unit roundoff of matmuls executed in ``dtype`` under torch's current settings."""
    if dtype == torch.float64:
        return U64
    if dtype == torch.float16:
        return 2.0**-11
    if dtype == torch.bfloat16:
        return 2.0**-8
    precision = torch.get_float32_matmul_precision()
    return {"highest": 2.0**-24, "high": 2.0**-11}.get(precision, 2.0**-8)


def exec_tiny(dtype: torch.dtype) -> float:
    """Smallest normal number of ``dtype``: the absolute error of one flushed subnormal."""
    return float(torch.finfo(dtype).tiny)


def down(x: torch.Tensor) -> torch.Tensor:
    """The next float64 below each element (one step outward for a lower bound)."""
    return torch.nextafter(x, torch.full_like(x, -torch.inf))


def up(x: torch.Tensor) -> torch.Tensor:
    """The next float64 above each element (one step outward for an upper bound)."""
    return torch.nextafter(x, torch.full_like(x, torch.inf))


def centre_radius(lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``c, r`` with ``[c - r, c + r]`` containing ``[lo, hi]`` despite rounding."""
    c = (lo + hi) / 2
    r = up(torch.maximum(hi - c, c - lo))
    return c, r
