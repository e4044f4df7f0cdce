"""How numbers are printed: one short form everywhere a user reads a number.

Float arithmetic leaves noise that means nothing to a reader: a bound of ``4.44e-16`` where
the edge is 0, a witness coordinate of ``-4.94e-324`` (the float just below 0, where the
certificate's ball touches an edge at 0), a training return of ``-98.75000000000001``.
:func:`number` rounds to a few significant digits and writes values within :data:`TINY` of 0
as ``0`` (``-0`` just below it, so a witness still shows on which side of 0 it lies).

>>> number(4.440892098500626e-16), number(-4.94066e-324), number(-98.75000000000001)
('0', '-0', '-98.75')
>>> number(0.019965670555829942), number(float("inf")), number(12345678.0)
('0.01997', 'inf', '1.235e+07')
>>> vector([-0.5, 4.4e-16, 0.0699999])
'[-0.5, 0, 0.07]'
"""

from __future__ import annotations

import math
from collections.abc import Iterable

#: Magnitudes below this print as 0: noise of float arithmetic on values of order 1.
TINY = 1e-12

#: Significant digits unless a caller asks for more.
DIGITS = 4


def number(x: float, digits: int = DIGITS) -> str:
    """``x`` with ``digits`` significant digits, no float noise (``inf``, ``nan`` as such)."""
    x = float(x)
    if not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if abs(x) < TINY:
        return "-0" if math.copysign(1.0, x) < 0 and x != 0 else "0"
    return f"{x:.{digits}g}"


def vector(values: Iterable[float], digits: int = DIGITS) -> str:
    """A vector as ``[a, b, ...]``, each entry by :func:`number`."""
    return "[" + ", ".join(number(v, digits) for v in values) + "]"


def vector_brief(values: Iterable[float], limit: int = 12, digits: int = DIGITS) -> str:
    """:func:`vector` up to ``limit`` entries; a longer one (a frame's pixels) in one phrase.

    >>> vector_brief([1.0] * 288)
    '[1] * 288'
    >>> vector_brief(range(20))
    '20 values in [0, 19]'
    """
    values = [float(v) for v in values]
    if len(values) <= limit:
        return vector(values, digits)
    lo, hi = min(values), max(values)
    if lo == hi:
        return f"[{number(lo, digits)}] * {len(values)}"
    return f"{len(values)} values in [{number(lo, digits)}, {number(hi, digits)}]"
