"""Compiled edge loops of the rules (numba, cached on disk like ``cellsheet.geometry``'s kernels).

The pair force is a sum over the directed neighbour edges i -> j. Written with numpy it takes
some fifteen passes over the edge arrays; here it is two loops around one numpy call. The
exponential stays numpy's (its SIMD exp rounds differently from the C library's that numba
calls), and every other operation is the one numpy performs, in the same order, so the result
equals ``sum_per_cell(i, pair_force(r, a, ...) / r * sep)`` to the last bit (tested).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from cellsheet import parallel
from cellsheet.geometry.voronoi_kernels import run_starts_parallel
from cellsheet.hypot import hypot_common

HYPOT_BLOCK = 256  # edges read into plain arrays at a time (pair_exponents)


@njit(cache=True, error_model="numpy")  # IEEE division, as numpy
def pair_exponents(i, sep, a_cell, r, a, arg):
    """The edges given: distance r, the repulsive scale a of the cell i, and -(r/a)². r is
    ``np.hypot`` of the separation, to the last bit: glibc's kernel in a loop that vectorises
    (``cellsheet.hypot``), and the C library's own call for the edges outside its range, if
    any (none in a sheet: its separations are microns). The separations are read a block at a
    time into two plain arrays: over the interleaved (E, 2) rows LLVM does not vectorise the
    loop (98 ms for 6·10⁶ edges against 18 ms; the C library's hypot took 115 ms)."""
    e = i.shape[0]
    bx = np.empty(min(e, HYPOT_BLOCK))
    by = np.empty(min(e, HYPOT_BLOCK))
    rare = 0
    for k0 in range(0, e, HYPOT_BLOCK):
        m = min(HYPOT_BLOCK, e - k0)
        for j in range(m):
            bx[j] = sep[k0 + j, 0]
            by[j] = sep[k0 + j, 1]
        rb = r[k0:k0 + m]
        for j in range(m):
            h, common = hypot_common(bx[j], by[j])
            rb[j] = h
            rare += 0 if common else 1
        ib, ab, gb = i[k0:k0 + m], a[k0:k0 + m], arg[k0:k0 + m]
        for j in range(m):
            ak = a_cell[ib[j]]
            q = rb[j] / ak
            ab[j] = ak
            gb[j] = -(q * q)
    if rare:
        for k in range(e):
            if not hypot_common(sep[k, 0], sep[k, 1])[1]:
                rk = np.hypot(sep[k, 0], sep[k, 1])
                q = rk / a[k]
                r[k] = rk
                arg[k] = -(q * q)


@njit(cache=True, error_model="numpy")  # IEEE division, as numpy
def _pair_exponent(i, sep, a_cell):
    """Per edge: distance r, the repulsive scale a of the cell i, and -(r/a)²."""
    e = i.shape[0]
    r, a, arg = np.empty(e), np.empty(e), np.empty(e)
    pair_exponents(i, sep, a_cell, r, a, arg)
    return r, a, arg


@njit(cache=True, error_model="numpy")  # IEEE division, as numpy
def pair_sums(i, sep, r, a, gauss, two_u0, two_u1, r_a, out):
    """F(r)/r · (r_i - r_j) of the edges given added into ``out[i]``, F = 2U0 r/a²
    e^{-(r/a)²} - 2U1 (r-a-r_a)₊: the serial sum runs it over every edge, the parallel one
    over each chunk's slices (a loop compiled on its own: inside a prange body numba
    compiles it several times slower)."""
    for k in range(i.shape[0]):
        rk = r[k]
        if rk > 0:
            ak = a[k]
            repel = two_u0 * rk / (ak * ak) * gauss[k]
            stretch = rk - ak - r_a
            attract = two_u1 * stretch if stretch > 0.0 else 0.0
            f = (repel - attract) / rk
        else:
            f = 0.0
        out[i[k], 0] += f * sep[k, 0]
        out[i[k], 1] += f * sep[k, 1]


@njit(cache=True, error_model="numpy")  # IEEE division, as numpy
def _pair_sum(i, sep, r, a, gauss, two_u0, two_u1, r_a, n):
    """Σ over edges of F(r)/r · (r_i - r_j) into cell i (``pair_sums``)."""
    out = np.zeros((n, 2))
    pair_sums(i, sep, r, a, gauss, two_u0, two_u1, r_a, out)
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def _pair_exponent_parallel(i, sep, a_cell, chunk):
    """``_pair_exponent``, chunks of ``chunk`` edges in parallel (each edge alone)."""
    e = i.shape[0]
    r, a, arg = np.empty(e), np.empty(e), np.empty(e)
    for c in prange((e + chunk - 1) // chunk):
        k0, k1 = c * chunk, min(e, (c + 1) * chunk)
        pair_exponents(i[k0:k1], sep[k0:k1], a_cell, r[k0:k1], a[k0:k1], arg[k0:k1])
    return r, a, arg


@njit(cache=True, parallel=True, error_model="numpy")
def _pair_sum_parallel(i, sep, r, a, gauss, two_u0, two_u1, r_a, n, start):
    """``_pair_sum`` over edge chunks ``start`` (``run_starts``): each cell's edges are added
    by one thread, in edge order, from zero (the serial kernel's numbers)."""
    out = np.zeros((n, 2))
    for c in prange(start.shape[0] - 1):
        k0, k1 = start[c], start[c + 1]
        pair_sums(i[k0:k1], sep[k0:k1], r[k0:k1], a[k0:k1], gauss[k0:k1], two_u0, two_u1,
                  r_a, out)
    return out


def pair_force_sum(i: np.ndarray, sep: np.ndarray, areas: np.ndarray, U0: float, U1: float,
                   r_a: float, n: int) -> np.ndarray:
    """(n, 2): Σ_j -∇U(r_ij, A_i) over the directed edges i -> j with separations ``sep``,
    a(A) = √(A/π). On a large sheet (``cellsheet.parallel``) with the edges grouped by i, the
    two loops run in parallel with the same numbers."""
    a_cell = np.sqrt(np.maximum(areas, 0.0) / np.pi)
    sep = np.ascontiguousarray(sep, dtype=np.float64)
    if parallel.use(n):
        start = run_starts_parallel(i, parallel.CHUNK)
        if len(start):
            r, a, arg = _pair_exponent_parallel(i, sep, a_cell, parallel.CHUNK)
            gauss = parallel.exp_inplace(arg)  # arg is not read again
            return _pair_sum_parallel(i, sep, r, a, gauss, 2.0 * U0, 2.0 * U1,
                                      float(r_a), n, start)
    r, a, arg = _pair_exponent(i, sep, a_cell)
    return _pair_sum(i, sep, r, a, np.exp(arg), 2.0 * U0, 2.0 * U1, float(r_a), n)


# -- the noise and the wall: one pass each instead of a handful of numpy temporaries ----------
@njit(cache=True, error_model="numpy")
def ou_drift(areas, eta, sigma0, rho0):
    """σ_i η_i with σ_i = σ₀ max(2 - ρ_i/ρ₀, 0), ρ_i = 1/A_i (numpy's operations, in order)."""
    out = np.empty((eta.shape[0], 2))
    for i in range(eta.shape[0]):
        x = 2.0 - (1.0 / areas[i]) / rho0
        s = sigma0 * (x if (x >= 0.0 or x != x) else 0.0)  # np.maximum(x, 0.0)
        out[i, 0] = s * eta[i, 0]
        out[i, 1] = s * eta[i, 1]
    return out


@njit(cache=True)
def ou_advance(eta, xi, dt, sqrt_dt, tau):
    """η += (-η dt + √dt ξ)/τ in place (Euler-Maruyama for τ dη = -η dt + dW)."""
    for i in range(eta.shape[0]):
        for c in range(2):
            eta[i, c] += (-eta[i, c] * dt + sqrt_dt * xi[i, c]) / tau


@njit(cache=True)
def wall_push(x, x0, two_k):
    """(N, 2): 2k (x₀ - x) along x for cells with x <= x₀ (x from the wall), else 0."""
    out = np.zeros((x.shape[0], 2))
    for i in range(x.shape[0]):
        if x[i] <= x0:
            out[i, 0] = two_k * (x0 - x[i])
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def ou_drift_parallel(areas, eta, sigma0, rho0):
    """``ou_drift``, one cell per iteration, in parallel."""
    out = np.empty((eta.shape[0], 2))
    for i in prange(eta.shape[0]):
        x = 2.0 - (1.0 / areas[i]) / rho0
        s = sigma0 * (x if (x >= 0.0 or x != x) else 0.0)
        out[i, 0] = s * eta[i, 0]
        out[i, 1] = s * eta[i, 1]
    return out


@njit(cache=True, parallel=True)
def ou_advance_parallel(eta, xi, dt, sqrt_dt, tau):
    """``ou_advance``, one cell per iteration, in parallel."""
    for i in prange(eta.shape[0]):
        for c in range(2):
            eta[i, c] += (-eta[i, c] * dt + sqrt_dt * xi[i, c]) / tau
