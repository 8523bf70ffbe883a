"""``cellsheet.hypot``: glibc's hypot kernel in vector form, the C library's numbers.

On glibc (the project's machines) every value must be numpy's ``hypot`` to the last bit, over
every exponent, every ratio of the two arguments and the special values; anywhere, within an
ulp of the exact hypotenuse."""

from __future__ import annotations

import platform
from decimal import Decimal, getcontext

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numba import njit

from cellsheet.hypot import LARGE, RATIO, SMALL, hypot, hypot_common
from cellsheet_rules.kernels import HYPOT_BLOCK, pair_exponents

from conftest import PROPERTY, same_bits

_libc, _version = platform.libc_ver()
GLIBC = _libc == "glibc" and tuple(int(p) for p in _version.split(".")[:2]) >= (2, 35)
glibc_only = pytest.mark.skipif(not GLIBC, reason="the kernel is glibc's (2.35 and later): "
                                "elsewhere the C library's hypot rounds its own way")


@njit(error_model="numpy")  # not cached: a cached caller would keep an old hypot
def _all(x, y):
    """``hypot`` of every pair, and how many took the C library's call."""
    out = np.empty(x.shape[0])
    rare = 0
    for k in range(x.shape[0]):
        out[k] = hypot(x[k], y[k])
        rare += 0 if hypot_common(x[k], y[k])[1] else 1
    return out, rare


def _hard_cases(rng, n):
    """Arguments of every exponent (subnormals to the largest), of every ratio (equal to
    2⁻⁷⁰ and past it), either sign, and the special values against each other."""
    exp = rng.integers(-1074, 1024, n)
    x = np.ldexp(rng.uniform(0.5, 1.0, n), exp) * rng.choice([-1.0, 1.0], n)
    ratio = np.ldexp(rng.uniform(0.5, 1.5, n), -rng.integers(0, 70, n))
    y = x * ratio * rng.choice([-1.0, 1.0], n)
    y[::5] = np.ldexp(rng.uniform(0.5, 1.0, y[::5].size), rng.integers(-1074, 1024, y[::5].size))
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, 2.2250738585072014e-308,
                        1.7976931348623157e308, 1.0, 2.0**-511, 2.0**511, SMALL, LARGE,
                        np.nextafter(SMALL, 0.0), np.nextafter(LARGE, np.inf), 3.0, 4.0])
    a, b = np.meshgrid(special, special)
    # the edges of the common range: the smaller at SMALL, the ratio at RATIO
    edge = np.ldexp(rng.uniform(1.0, 2.0, 200), rng.integers(-520, 520, 200))
    edge_y = edge * np.repeat([RATIO, np.nextafter(RATIO, 1.0), np.nextafter(RATIO, 0.0),
                               2.0 * RATIO], 50)
    return (np.concatenate([x, a.ravel(), edge, np.full(50, SMALL)]),
            np.concatenate([y, b.ravel(), edge_y, rng.uniform(SMALL, 4 * SMALL, 50)]))


@glibc_only
def test_hypot_is_the_c_librarys_over_every_exponent_ratio_and_special_value():
    rng = np.random.default_rng(20261225)
    x, y = _hard_cases(rng, 400_000)
    with np.errstate(over="ignore"):
        want = np.hypot(x, y)
    got, rare = _all(x, y)
    assert same_bits(got, want), np.flatnonzero(got != want)[:10]
    assert 0 < rare < len(x)  # both ways were taken


@glibc_only
def test_the_common_kernel_alone_is_the_c_librarys_on_a_sheets_separations():
    """Where the flag says common, the kernel's own value (no C library call) is the one;
    separations of microns are all common."""
    rng = np.random.default_rng(7)
    x, y = rng.normal(0.0, 3.0, (2, 300_000))
    x[::3] *= 1e-6  # nearly along an axis
    got, flags = zip(*(hypot_common(a, b) for a, b in zip(x[:20_000], y[:20_000])))
    assert all(flags)
    assert same_bits(got, np.hypot(x[:20_000], y[:20_000]))
    every, rare = _all(x, y)
    assert same_bits(every, np.hypot(x, y)) and rare == 0


@PROPERTY
@given(x=st.floats(allow_nan=True, allow_infinity=True),
       y=st.floats(allow_nan=True, allow_infinity=True))
def test_hypot_is_within_an_ulp_of_the_exact_hypotenuse(x, y):
    got = hypot(x, y)
    if np.isnan(x) or np.isnan(y) or np.isinf(x) or np.isinf(y):
        assert got == np.inf if (np.isinf(x) or np.isinf(y)) else np.isnan(got)
        return
    getcontext().prec = 60
    exact = (Decimal(x) ** 2 + Decimal(y) ** 2).sqrt()
    if exact > Decimal(np.finfo(float).max):
        assert got == np.inf or got == np.finfo(float).max
        return
    ulp = Decimal(np.spacing(float(exact))) if exact else Decimal(5e-324)
    assert abs(Decimal(got) - exact) <= ulp


@pytest.mark.parametrize("e", [0, 1, HYPOT_BLOCK - 1, HYPOT_BLOCK, HYPOT_BLOCK + 1,
                               3 * HYPOT_BLOCK + 17])
def test_pair_exponents_read_in_blocks_are_numpys(e):
    """Every block length and its tail, coincident cells (r = 0: the C library's call) and a
    non-finite separation among them: r, a and -(r/a)² as numpy computes them."""
    rng = np.random.default_rng(e)
    n = 5
    i = np.sort(rng.integers(0, n, e))
    sep = rng.normal(0.0, 3.0, (e, 2))
    if e > 3:
        sep[1] = 0.0
        sep[e // 2] = (np.inf, 1.0)
        sep[-1] = (np.nan, 0.5)
    a_cell = rng.uniform(0.5, 2.0, n)
    r, a, arg = np.empty(e), np.empty(e), np.empty(e)
    pair_exponents(i, sep, a_cell, r, a, arg)
    want_r = np.hypot(sep[:, 0], sep[:, 1])
    assert same_bits(r, want_r)
    assert same_bits(a, a_cell[i])
    assert same_bits(arg, -((want_r / a_cell[i]) ** 2))
