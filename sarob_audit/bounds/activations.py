"""Sound interval images and linear relaxations of elementwise activations.

For a pre-activation interval ``z in [l, u]`` each activation ``f`` gives

* an interval image ``[lo, hi] ⊇ f([l, u])`` (IBP), and
* two lines, ``sl z + bl <= f(z) <= su z + bu`` for every ``z in [l, u]`` (CROWN).

The lines, case by case:

* **ReLU / LeakyReLU** ``f(z) = max(z, a z)`` with ``0 <= a <= 1`` (convex, piecewise linear):
  exact when ``l >= 0`` (``f = z``) or ``u <= 0`` (``f = a z``); otherwise the upper line is the
  chord through ``(l, a l)`` and ``(u, u)``, ``su = (u - a l) / (u - l)``, ``bu = u (1 - su)``,
  and the lower line is ``z`` when ``u >= -l`` and ``a z`` otherwise (CROWN's adaptive slope;
  both are tangents of a convex function, hence below it everywhere).
* **ELU** with ``0 < alpha <= 1``: ``f`` is increasing and convex (its derivative ``alpha e^z``
  below 0 and 1 above never decreases). Upper line: the chord. Lower line: the tangent at the
  midpoint ``d`` (slope ``alpha e^d`` for ``d < 0``, the line ``z`` for ``d >= 0``, whose slope 1
  is a subgradient at 0). A convex function lies below its chords and above its tangents.
* **Tanh / Sigmoid** (increasing, convex below 0, concave above, ``f'`` largest at 0):
  ``u <= 0``: chord above, midpoint tangent below; ``l >= 0``: midpoint tangent above, chord
  below; ``l < 0 < u``: two parallel lines of slope ``s = min(f'(l), f'(u))`` through
  ``(u, f(u))`` (upper) and ``(l, f(l))`` (lower). Since ``f'`` is unimodal, ``f' >= s`` on
  ``[l, u]``, so ``f(z) - s z`` is increasing there: largest at ``u``, smallest at ``l``.
* **SiLU** ``z sigmoid(z)`` and **GELU** ``z Phi(z)`` (non-monotone, one minimum at ``z*``,
  convex on ``[-c, c]`` and concave outside, ``c = 2.39936`` for SiLU and ``sqrt 2`` for GELU):
  inside ``[-c, c]`` chord above and midpoint tangent below; inside ``[c, inf)`` or
  ``(-inf, -c]`` midpoint tangent above and chord below. An interval that straddles ``±c``
  gets parallel lines: ``f'`` is decreasing below ``-c``, increasing on ``[-c, c]`` and
  decreasing above ``c``, so on ``[l, u]`` its minimum ``dmin`` is at ``l``, ``u`` or ``-c``
  (where ``f'(-c)`` is its global minimum) and its maximum ``dmax`` at ``l``, ``u`` or ``c``.
  With slope ``dmin``, ``f(z) - s z`` is increasing (lines through ``u`` above and ``l``
  below); with ``dmax`` it is decreasing (through ``l`` above and ``u`` below); with slope 0
  the lines are the interval image. The narrowest of the three pairs is used.

Constants (``c``, ``z*``, ``f(z*)``, ``f'(±c)``) were computed to 40 digits with mpmath and are
stored rounded in the safe direction: the minimum value and ``f'(-c)`` rounded down, ``f'(c)``
rounded up; case tests that decide convexity use ``c`` shrunk, tests that add a critical point
use it widened.

**Float error.** The library's float64 functions are within a few ulps (GELU is evaluated
with ``erfc`` to avoid the cancellation of ``1 + erf`` below 0); every value is widened by
``16 u (|f| + 1)`` and every line offset moved outward by
``32 u (|f(l)| + |f(u)| + 1 + |b| + (1 + |s|)(1 + |l| + |u|)^2)``, which bounds the error of the
computed slope times the distance over the interval and the error of the offset (``u = 2^-53``).
Nearly degenerate intervals (width below ``1e-9 (1 + |l| + |u|)``) get the constant lines of the
interval image instead of a chord, whose slope would be ill-conditioned.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from sarob_audit.bounds.rounding import TINY64, U64, down, up

Lines = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]

#: Absolute float32 error allowed for every smooth activation as executed (covers results that
#: underflow to 0 where the true value is about ``z e^z`` for ``z < -88``).
EXEC_ABS = 2.0**-100


def _eval_err(y: torch.Tensor) -> torch.Tensor:
    return 16 * U64 * (y.abs() + 1)


def _line_margin(s, b, fl, fu, zl, zu) -> torch.Tensor:
    size = 1 + zl.abs() + zu.abs()
    return 32 * U64 * (fl.abs() + fu.abs() + 1 + b.abs() + (1 + s.abs()) * size * size) + TINY64


def _chord(f, zl, zu, fl, fu) -> tuple[torch.Tensor, torch.Tensor]:
    s = (fu - fl) / (zu - zl)
    return s, fl - s * zl


def _tangent(f, df, d) -> tuple[torch.Tensor, torch.Tensor]:
    s = df(d)
    return s, f(d) - s * d


class Activation(ABC):
    """An elementwise activation: interval image, two lines, and its execution error."""

    name: str = "activation"
    #: Execution error as ``unit * (rel * |f(z)| + pre * |z| + abs_) + EXEC_ABS``.
    exec_rel: float = 16.0
    exec_pre: float = 0.0
    exec_abs: float = 0.0

    @abstractmethod
    def f(self, z: torch.Tensor) -> torch.Tensor:
        """The activation in float64."""

    @abstractmethod
    def image(self, zl: torch.Tensor, zu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Interval image before widening for float error."""

    @abstractmethod
    def raw_lines(self, zl, zu, fl, fu) -> tuple[Lines, torch.Tensor]:
        """Lines before widening, and a mask of elements where both lines are exact."""

    def ibp(self, zl: torch.Tensor, zu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Sound ``[lo, hi] ⊇ f([zl, zu])``, elementwise."""
        lo, hi = self.image(zl, zu)
        return down(lo - _eval_err(lo)), up(hi + _eval_err(hi))

    def lines(self, zl: torch.Tensor, zu: torch.Tensor) -> Lines:
        """``(sl, bl, su, bu)`` with ``sl z + bl <= f(z) <= su z + bu`` on ``[zl, zu]``."""
        fl, fu = self.f(zl), self.f(zu)
        (sl, bl, su, bu), exact = self.raw_lines(zl, zu, fl, fu)
        ml = torch.where(exact, 0.0, _line_margin(sl, bl, fl, fu, zl, zu))
        mu = torch.where(exact, 0.0, _line_margin(su, bu, fl, fu, zl, zu))
        bl, bu = bl - ml, bu + mu
        # Nearly degenerate or non-finite intervals: constant lines of the interval image.
        flat = ~((zu - zl) > 1e-9 * (1 + zl.abs() + zu.abs())) & ~exact
        flat |= ~(torch.isfinite(sl) & torch.isfinite(su) & torch.isfinite(bl) & torch.isfinite(bu))
        if flat.any():
            lo, hi = self.ibp(zl, zu)
            zero = torch.zeros_like(zl)
            sl, su = torch.where(flat, zero, sl), torch.where(flat, zero, su)
            bl, bu = torch.where(flat, lo, bl), torch.where(flat, hi, bu)
        return sl, bl, su, bu

    def exec_error(self, h_max: torch.Tensor, z_max: torch.Tensor, unit: float) -> torch.Tensor:
        """Bound on ``|executed f(z) - f(z)|`` given ``|f(z)| <= h_max`` and ``|z| <= z_max``."""
        return unit * (self.exec_rel * h_max + self.exec_pre * z_max + self.exec_abs) + EXEC_ABS


@dataclass(frozen=True)
class PiecewiseLinear(Activation):
    """``max(z, a z)`` with ``0 <= a <= 1``: ReLU (``a = 0``) and LeakyReLU."""

    slope: float = 0.0
    name: str = "ReLU"
    exec_rel: float = 1.0

    def f(self, z):
        return torch.maximum(z, self.slope * z)

    def image(self, zl, zu):
        return self.f(zl), self.f(zu)

    def ibp(self, zl, zu):
        if self.slope == 0.0:  # ReLU is exact in floats
            return zl.clamp(min=0), zu.clamp(min=0)
        return super().ibp(zl, zu)

    def exec_error(self, h_max, z_max, unit):
        if self.slope == 0.0:  # ReLU executes exactly
            return torch.zeros_like(h_max)
        return super().exec_error(h_max, z_max, unit)

    def raw_lines(self, zl, zu, fl, fu):
        a = self.slope
        pos, neg = zl >= 0, zu <= 0
        cross = ~(pos | neg)
        one, zero = torch.ones_like(zl), torch.zeros_like(zl)
        width = torch.where(cross, zu - zl, one)
        su = torch.where(cross, (zu - a * zl) / width, torch.where(pos, one, one * a))
        bu = torch.where(cross, zu * (1 - su), zero)
        sl = torch.where(pos | (cross & (zu >= -zl)), one, one * a)
        return (sl, zero, su, bu), ~cross


@dataclass(frozen=True)
class ELU(Activation):
    """``z`` for ``z > 0``, ``alpha (e^z - 1)`` otherwise, with ``0 < alpha <= 1`` (convex)."""

    alpha: float = 1.0
    name: str = "ELU"

    def __post_init__(self):
        object.__setattr__(self, "exec_abs", 8.0 * self.alpha)

    def f(self, z):
        return torch.where(z > 0, z, self.alpha * torch.expm1(z.clamp(max=0)))

    def df(self, z):
        return torch.where(z >= 0, torch.ones_like(z), self.alpha * torch.exp(z.clamp(max=0)))

    def image(self, zl, zu):
        return self.f(zl), self.f(zu)

    def raw_lines(self, zl, zu, fl, fu):
        su, bu = _chord(self.f, zl, zu, fl, fu)
        sl, bl = _tangent(self.f, self.df, (zl + zu) / 2)
        exact = zl >= 0
        one, zero = torch.ones_like(zl), torch.zeros_like(zl)
        pick = lambda a, b: torch.where(exact, b, a)  # noqa: E731
        return (pick(sl, one), pick(bl, zero), pick(su, one), pick(bu, zero)), exact


@dataclass(frozen=True)
class SShaped(Activation):
    """Tanh or Sigmoid: increasing, convex below 0, concave above, ``f'`` largest at 0."""

    kind: str = "tanh"
    name: str = "Tanh"

    def f(self, z):
        return torch.tanh(z) if self.kind == "tanh" else torch.sigmoid(z)

    def df(self, z):
        y = self.f(z)
        return 1 - y * y if self.kind == "tanh" else y * (1 - y)

    def image(self, zl, zu):
        return self.f(zl), self.f(zu)

    def raw_lines(self, zl, zu, fl, fu):
        cs, cb = _chord(self.f, zl, zu, fl, fu)
        ts, tb = _tangent(self.f, self.df, (zl + zu) / 2)
        ps = torch.minimum(self.df(zl), self.df(zu))
        neg, pos = zu <= 0, zl >= 0
        sl = torch.where(neg, ts, torch.where(pos, cs, ps))
        bl = torch.where(neg, tb, torch.where(pos, cb, fl - ps * zl))
        su = torch.where(neg, cs, torch.where(pos, ts, ps))
        bu = torch.where(neg, cb, torch.where(pos, tb, fu - ps * zu))
        return (sl, bl, su, bu), torch.zeros_like(zl, dtype=torch.bool)


@dataclass(frozen=True)
class Swish(Activation):
    """SiLU or GELU: ``z w(z)`` with one minimum, convex on ``[-c, c]``, concave outside."""

    kind: str = "silu"
    name: str = "SiLU"
    exec_pre: float = 8.0  # GELU's 1 + erf cancels for z < 0: error ~ zu |z|

    # (c, z*, f(z*) rounded down, f'(-c) rounded down, f'(c) rounded up)
    CONSTANTS = {
        "silu": (
            2.3993572805154677,
            -1.2784645427610738,
            -0.27846454277,
            -0.09983932013,
            1.09983932013,
        ),
        "gelu": (
            math.sqrt(2.0),
            -0.7517915246935645,
            -0.16997120749,
            -0.12890414519,
            1.12890414519,
        ),
    }
    HAIR = 1e-9

    def f(self, z):
        if self.kind == "silu":
            return z * torch.sigmoid(z)
        return z * torch.erfc(-z / math.sqrt(2.0)) / 2  # erfc: no cancellation for z < 0

    def df(self, z):
        if self.kind == "silu":
            s = torch.sigmoid(z)
            return s * (1 + z * (1 - s))
        phi = torch.exp(-z * z / 2) / math.sqrt(2 * math.pi)
        return torch.erfc(-z / math.sqrt(2.0)) / 2 + z * phi

    def image(self, zl, zu):
        _, zstar, fmin, _, _ = self.CONSTANTS[self.kind]
        fl, fu = self.f(zl), self.f(zu)
        around = (zl <= zstar + self.HAIR) & (zu >= zstar - self.HAIR)
        lo = torch.where(around, torch.full_like(zl, fmin), torch.minimum(fl, fu))
        return lo, torch.maximum(fl, fu)

    def raw_lines(self, zl, zu, fl, fu):
        c, _, _, dlow, dhigh = self.CONSTANTS[self.kind]
        h = self.HAIR
        cs, cb = _chord(self.f, zl, zu, fl, fu)
        ts, tb = _tangent(self.f, self.df, (zl + zu) / 2)
        convex = (zl >= -c + h) & (zu <= c - h)
        concave = (zl >= c + h) | (zu <= -c - h)
        dl, du = self.df(zl), self.df(zu)
        dmin = torch.minimum(dl, du)
        dmin = torch.where((zl <= -c + h) & (zu >= -c - h), torch.clamp(dmin, max=dlow), dmin)
        dmax = torch.maximum(dl, du)
        dmax = torch.where((zl <= c + h) & (zu >= c - h), torch.clamp(dmax, min=dhigh), dmax)
        # Parallel pairs: slope dmin (increasing residual), dmax (decreasing), 0 (image).
        lo, hi = self.image(zl, zu)
        w = zu - zl
        widths = torch.stack([(fu - fl) - dmin * w, dmax * w - (fu - fl), hi - lo])
        best = widths.argmin(dim=0)
        zero = torch.zeros_like(zl)
        ps = torch.where(best == 0, dmin, torch.where(best == 1, dmax, zero))
        pbl = torch.where(best == 0, fl - dmin * zl, torch.where(best == 1, fu - dmax * zu, lo))
        pbu = torch.where(best == 0, fu - dmin * zu, torch.where(best == 1, fl - dmax * zl, hi))
        sl = torch.where(convex, ts, torch.where(concave, cs, ps))
        bl = torch.where(convex, tb, torch.where(concave, cb, pbl))
        su = torch.where(convex, cs, torch.where(concave, ts, ps))
        bu = torch.where(convex, cb, torch.where(concave, tb, pbu))
        return (sl, bl, su, bu), torch.zeros_like(zl, dtype=torch.bool)
