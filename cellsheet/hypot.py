"""The C library's ``hypot`` in a form numba compiles into vector code.

numba (and numpy) call the C library's ``hypot`` once per element: 19 ns an element on the
project's machine, 115 ms for the 6·10⁶ neighbour edges of a 10⁶-cell sheet, the largest
single cost of the pair force. glibc (2.36 here) computes it, for x ≥ y ≥ 0, as

    h = √(x² + y²), then one correction step h − (t1 + t2)/(2h)

with t1, t2 the rounding error of x² + y² − h² split into products (its ``kernel``; without
fused multiply-adds on x86-64), once it has set aside the cases that need care: a non-finite
argument, a very large x or a very small y (scaled first) and a y negligible beside x
(x + y). ``hypot_common`` is that kernel written without branches, for arguments well
inside the range where glibc runs it unscaled: 2⁻⁵⁰⁰ ≤ y, x ≤ 2⁵⁰⁰ and y > x·2⁻⁵⁰. It also
says whether the arguments are such; a loop adds that up and hands the few others to the C
library (``hypot``), so every value is the C library's: the same numbers (tested against
numpy's ``hypot`` bit for bit over every exponent, every ratio of the two and the special
values, on glibc), 12 ms for the 6·10⁶ edges. On another C library the values are still
within an ulp of the exact hypotenuse (tested), only not that library's to the last bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

SMALL = 2.0 ** -500  # the smaller argument at least this
LARGE = 2.0 ** 500  # the larger at most this
RATIO = 2.0 ** -50  # the smaller above the larger times this


@njit(cache=True, error_model="numpy")
def hypot_common(x, y):
    """(glibc's hypot kernel of |x|, |y|, whether the arguments are where glibc runs that
    kernel unscaled). Branch-free, so a loop around it vectorises; where the flag is False the
    value is not the C library's and ``hypot`` must be called."""
    ax = abs(x)
    ay = abs(y)
    hi = ax if ax >= ay else ay
    lo = ay if ax >= ay else ax
    h = np.sqrt(hi * hi + lo * lo)
    near = h <= 2.0 * lo  # glibc's two ways of splitting the rounding error
    d_lo = h - lo
    d_hi = h - hi
    t1 = hi * (2.0 * d_lo - hi) if near else 2.0 * d_hi * (hi - 2.0 * lo)
    t2 = (d_lo - 2.0 * (hi - lo)) * d_lo if near else (4.0 * d_hi - lo) * lo + d_hi * d_hi
    common = lo >= SMALL and hi <= LARGE and lo > hi * RATIO  # False for inf and nan too
    return h - (t1 + t2) / (2.0 * h), common


@njit(cache=True, error_model="numpy")
def hypot(x, y):
    """``np.hypot(x, y)`` of two floats, through ``hypot_common`` where it can."""
    h, common = hypot_common(x, y)
    return h if common else np.hypot(x, y)
