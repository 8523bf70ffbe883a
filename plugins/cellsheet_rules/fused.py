"""The built-in drift rules summed in one compiled pass per drift hook.

A step calls every drift rule on its own and adds up their (N, 2) results; on a small sheet
those calls, their checks and their temporaries cost more than the arithmetic. When every
rule of a drift hook is a built-in drift rule (its class itself declares ``fused_term``, the
name of its term here; any subset of them, each once, in any order), ``cellsheet.plan``
replaces the calls by the callable ``fused_drift`` returns: one
pass over the edges for the pair force and the alignment, then one pass over the cells
that adds each rule's term in the order the rules would have been called, starting from
zero, as the scheduler's sum does. Every term is computed by the operations its rule
performs, in the same order, and ``exp`` stays numpy's, so the sum equals the per-rule sum
to the last bit (``tests/test_fused.py``).

A custom rule on the same hook, a subclass of a built-in rule, ``--profile`` (which times
each rule) or a monitor on the plugin manager keeps the per-rule calls.

The passes run the edge loops of ``kernels.pair_exponents``, ``kernels.pair_sums`` and
``voronoi_kernels.difference_sums`` (one loop each for the serial pass and its parallel twin).
numba's disk cache notices edits to a function's own file only: after changing one of those,
delete the ``__pycache__`` beside this file too, or these passes keep the old compiled loops.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from cellsheet import parallel
from cellsheet.geometry.voronoi_kernels import difference_sums

from .kernels import pair_exponents, pair_sums


# term codes, in the order a rule's term is added
PAIR, WALL, DAMPING, PROPULSION = 0, 1, 2, 3
OU, DECAY, FRONT, ALIGNMENT = 0, 1, 2, 3
_EMPTY_I = np.zeros(0, dtype=np.int64)
_EMPTY_E = np.zeros(0)
_EMPTY_2 = np.zeros((0, 2))
_NO_EDGES = np.zeros(1, dtype=np.int64)  # chunk bounds of an empty edge list: no chunk


@njit(cache=True, error_model="numpy")
def _radii(areas, c0, c1, a_cell):
    """a(A) = √(max(A, 0)/π) of cells c0:c1, as ``pair_force_sum`` computes it with numpy
    (max propagates NaN; √ and / are correctly rounded)."""
    for c in range(c0, c1):
        x = areas[c]
        a_cell[c] = np.sqrt((x if (x >= 0.0 or x != x) else 0.0) / np.pi)


@njit(cache=True, error_model="numpy")  # IEEE division, as numpy
def pair_exponent(i, sep, areas):
    """``kernels._pair_exponent`` of a(A) = √(max(A, 0)/π) (``_radii``)."""
    e = i.shape[0]
    a_cell = np.empty(areas.shape[0])
    _radii(areas, 0, areas.shape[0], a_cell)
    r, a, arg = np.empty(e), np.empty(e), np.empty(e)
    pair_exponents(i, sep, a_cell, r, a, arg)
    return r, a, arg


@njit(cache=True, parallel=True, error_model="numpy")
def pair_exponent_parallel(i, sep, areas, chunk):
    """``pair_exponent``, chunks of ``chunk`` cells, then edges, in parallel (each alone)."""
    e = i.shape[0]
    n = areas.shape[0]
    a_cell = np.empty(n)
    for c in prange((n + chunk - 1) // chunk):
        _radii(areas, c * chunk, min(n, (c + 1) * chunk), a_cell)
    r, a, arg = np.empty(e), np.empty(e), np.empty(e)
    for c in prange((e + chunk - 1) // chunk):
        k0, k1 = c * chunk, min(e, (c + 1) * chunk)
        pair_exponents(i[k0:k1], sep[k0:k1], a_cell, r[k0:k1], a[k0:k1], arg[k0:k1])
    return r, a, arg


@njit(cache=True)
def semi_implicit_update(position, velocity, motility, dv, dm, dt, with_motility):
    """v += dv dt; x += v dt (new v); m += dm dt, in place, as ``semi_implicit_euler``'s
    numpy lines do it (each product rounded, then added)."""
    _update_rows(0, position.shape[0], position, velocity, motility, dv, dm, dt,
                 with_motility)


@njit(cache=True, parallel=True)
def semi_implicit_update_parallel(position, velocity, motility, dv, dm, dt, with_motility,
                                  chunk):
    """``semi_implicit_update``, chunks of ``chunk`` cells in parallel (each cell alone)."""
    n = position.shape[0]
    for c in prange((n + chunk - 1) // chunk):
        _update_rows(c * chunk, min(n, (c + 1) * chunk), position, velocity, motility, dv,
                     dm, dt, with_motility)


@njit(cache=True)
def _update_rows(c0, c1, position, velocity, motility, dv, dm, dt, with_motility):
    """``semi_implicit_update`` of cells c0:c1."""
    for c in range(c0, c1):
        for d in range(2):
            v = velocity[c, d] + dv[c, d] * dt
            velocity[c, d] = v
            position[c, d] = position[c, d] + v * dt
            if with_motility:
                motility[c, d] = motility[c, d] + dm[c, d] * dt


@njit(cache=True)
def wall_near(position, x_min, x0):
    """Rows with x - x_min <= x0 (``wall``'s damping zone) and -|x - x_min| of each."""
    n = position.shape[0]
    rows = np.empty(n, dtype=np.int64)
    arg = np.empty(n)
    k = 0
    for c in range(n):
        x = position[c, 0] - x_min
        if x <= x0:
            rows[k] = c
            arg[k] = -abs(x)
            k += 1
    return rows[:k], arg[:k]


@njit(cache=True)
def scale_rows(values, rows, factor):
    """``values[rows, 0] *= factor``, in place."""
    for k in range(rows.shape[0]):
        values[rows[k], 0] = values[rows[k], 0] * factor[k]


@njit(cache=True, error_model="numpy", inline="always")
def _velocity_cell(c, codes, pair, velocity, motility, position, x_min, neg_alpha1, kappa,
                   x0, two_k, out):
    """out[c]: the terms ``codes`` of cell c's dv/dt added in that order from zero."""
    s0 = 0.0
    s1 = 0.0
    for code in codes:
        if code == PAIR:
            s0 += pair[c, 0]
            s1 += pair[c, 1]
        elif code == WALL:
            x = position[c, 0] - x_min
            s0 += two_k * (x0 - x) if x <= x0 else 0.0
            s1 += 0.0
        elif code == DAMPING:
            s0 += neg_alpha1 * velocity[c, 0]
            s1 += neg_alpha1 * velocity[c, 1]
        else:  # PROPULSION
            s0 += kappa * motility[c, 0]
            s1 += kappa * motility[c, 1]
    out[c, 0] = s0
    out[c, 1] = s1


@njit(cache=True, error_model="numpy")
def velocity_pass(codes, n, velocity, motility, position, x_min, neg_alpha1, kappa, x0,
                  two_k, i, sep, r, a, gauss, two_u0, two_u1, r_a):
    """(n, 2): the terms ``codes`` of dv/dt added in that order from zero; the pair force's
    edge loop is ``kernels.pair_sums``, the wall's ``kernels.wall_push``'s."""
    pair = np.zeros((n, 2))
    pair_sums(i, sep, r, a, gauss, two_u0, two_u1, r_a, pair)
    out = np.empty((n, 2))
    for c in range(n):
        _velocity_cell(c, codes, pair, velocity, motility, position, x_min, neg_alpha1,
                       kappa, x0, two_k, out)
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def velocity_pass_parallel(codes, n, velocity, motility, position, x_min, neg_alpha1, kappa,
                           x0, two_k, i, sep, r, a, gauss, two_u0, two_u1, r_a, start):
    """``velocity_pass`` over edge chunks ``start`` (``run_starts``: each cell's edges added
    by one thread, in edge order, from zero), then one cell per iteration, in parallel."""
    pair = np.zeros((n, 2))
    for chunk in prange(start.shape[0] - 1):
        k0, k1 = start[chunk], start[chunk + 1]
        pair_sums(i[k0:k1], sep[k0:k1], r[k0:k1], a[k0:k1], gauss[k0:k1], two_u0, two_u1,
                  r_a, pair)
    out = np.empty((n, 2))
    for c in prange(n):
        _velocity_cell(c, codes, pair, velocity, motility, position, x_min, neg_alpha1,
                       kappa, x0, two_k, out)
    return out


@njit(cache=True, error_model="numpy", inline="always")
def _motility_cell(c, codes, motility, areas, eta, sigma0, rho0, neg_alpha2, D, front, diff,
                   beta, out):
    """out[c]: the terms ``codes`` of cell c's dm/dt added in that order from zero."""
    s0 = 0.0
    s1 = 0.0
    for code in codes:
        if code == OU:
            x = 2.0 - (1.0 / areas[c]) / rho0
            s = sigma0 * (x if (x >= 0.0 or x != x) else 0.0)
            s0 += s * eta[c, 0]
            s1 += s * eta[c, 1]
        elif code == DECAY:
            s0 += neg_alpha2 * motility[c, 0]
            s1 += neg_alpha2 * motility[c, 1]
        elif code == FRONT:
            s0 += D * front[c, 0]
            s1 += D * front[c, 1]
        else:  # ALIGNMENT
            s0 += beta * diff[c, 0]
            s1 += beta * diff[c, 1]
    out[c, 0] = s0
    out[c, 1] = s1


@njit(cache=True, error_model="numpy")
def motility_pass(codes, n, motility, areas, eta, sigma0, rho0, neg_alpha2, D, front, i, j,
                  beta):
    """(n, 2): the terms ``codes`` of dm/dt added in that order from zero; the noise is
    ``kernels.ou_drift``'s, the alignment's edge loop ``difference_sums``."""
    diff = np.zeros((n, 2))
    difference_sums(i, j, motility, diff)
    out = np.empty((n, 2))
    for c in range(n):
        _motility_cell(c, codes, motility, areas, eta, sigma0, rho0, neg_alpha2, D, front,
                       diff, beta, out)
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def motility_pass_parallel(codes, n, motility, areas, eta, sigma0, rho0, neg_alpha2, D, front,
                           i, j, beta, start):
    """``motility_pass`` over edge chunks ``start`` (``run_starts``), then one cell per
    iteration, in parallel."""
    diff = np.zeros((n, 2))
    for chunk in prange(start.shape[0] - 1):
        k0, k1 = start[chunk], start[chunk + 1]
        difference_sums(i[k0:k1], j[k0:k1], motility, diff)
    out = np.empty((n, 2))
    for c in prange(n):
        _motility_cell(c, codes, motility, areas, eta, sigma0, rho0, neg_alpha2, D, front,
                       diff, beta, out)
    return out


def _threaded(n, geometry, edges):
    """(whether the parallel twins run, the edge chunks): on a large sheet (``parallel.use``)
    whose neighbour edges, if the pass reads them, are grouped by cell."""
    if not parallel.use(n):
        return False, _EMPTY_I
    if not edges:
        return True, _NO_EDGES
    start = geometry.neighbour_chunks
    return len(start) > 0, start


def _term(rule, kinds):
    """The term code of ``rule``: its class's own ``fused_term`` (a subclass that does not
    declare one again, whatever it overrides, has none), or None."""
    return kinds.get(type(rule).__dict__.get("fused_term"))


def _terms(rules, kinds, silent):
    """(the term codes in call order, the rule of each code), or None when a rule is not one
    of ``kinds``' built-in terms or comes twice. ``silent(code, rule)``: the rule returns
    None (adds nothing), so it has no code in the pass."""
    codes, by = [], {}
    for rule in rules:
        code = _term(rule, kinds)
        if code is None or code in by:
            return None
        by[code] = rule
        if not silent(code, rule):
            codes.append(code)
    return np.array(codes, dtype=np.int64), by


def _velocity(rules):
    kinds = {"pair_potential": PAIR, "wall": WALL, "velocity_damping": DAMPING,
             "propulsion": PROPULSION}
    planned = _terms(rules, kinds,
                     lambda code, rule: code == PROPULSION and rule.params.kappa == 0.0)
    if planned is None:
        return None
    codes, by = planned
    pair, wall = by.get(PAIR), by.get(WALL)
    damping, propulsion = by.get(DAMPING), by.get(PROPULSION)

    def summed(sim, tissue, geometry):
        n = len(tissue)
        threaded, start = _threaded(n, geometry, pair is not None)
        i, sep, r, a, gauss = _EMPTY_I, _EMPTY_2, _EMPTY_E, _EMPTY_E, _EMPTY_E
        two_u0 = two_u1 = r_a = 0.0
        if pair is not None:  # kernels.pair_force_sum, up to its last pass
            nb = geometry.neighbours
            p = pair.params
            i, sep = nb.i, np.ascontiguousarray(nb.separation, dtype=np.float64)
            areas = np.ascontiguousarray(geometry.areas, dtype=np.float64)
            r, a, arg = (pair_exponent_parallel(i, sep, areas, parallel.CHUNK) if threaded
                         else pair_exponent(i, sep, areas))
            # in place: one array of E fewer to allocate
            gauss = parallel.exp_inplace(arg) if threaded else np.exp(arg, out=arg)
            two_u0, two_u1, r_a = 2.0 * p.U0, 2.0 * pair.U1, float(p.r_a)
        x_min = x0 = two_k = 0.0
        if wall is not None:
            x_min = float(sim.boundary.x_min)
            x0, two_k = float(wall.params.x0), 2.0 * wall.params.k
        neg_alpha1 = -damping.params.alpha1 if damping is not None else 0.0
        kappa = float(propulsion.params.kappa) if propulsion is not None else 0.0
        args = (codes, n, tissue.velocity, tissue.motility, tissue.position, x_min,
                float(neg_alpha1), kappa, x0, two_k, i, sep, r, a, gauss, two_u0, two_u1, r_a)
        if threaded:
            return velocity_pass_parallel(*args, start)
        return velocity_pass(*args)

    return summed


def _motility(rules):
    kinds = {"ou_noise": OU, "motility_decay": DECAY, "front_bias": FRONT,
             "alignment": ALIGNMENT}
    planned = _terms(rules, kinds,
                     lambda code, rule: code == ALIGNMENT and rule.params.beta == 0.0)
    if planned is None:
        return None
    codes, by = planned
    noise, decay = by.get(OU), by.get(DECAY)
    bias, align = by.get(FRONT), by.get(ALIGNMENT)
    aligns = ALIGNMENT in codes

    def summed(sim, tissue, geometry):
        n = len(tissue)
        threaded, start = _threaded(n, geometry, aligns)
        areas, eta, sigma0, rho0 = _EMPTY_E, _EMPTY_2, 0.0, 1.0
        if noise is not None:
            p = noise.params
            areas = np.ascontiguousarray(geometry.areas, dtype=np.float64)
            eta, sigma0, rho0 = tissue["eta"], float(p.sigma0), float(p.rho0)
        front, D = (geometry.front_ghosts, bias.params.D) if bias is not None else (_EMPTY_2,
                                                                                    0.0)
        i = j = _EMPTY_I
        beta = 0.0
        if aligns:
            nb = geometry.neighbours
            i, j, beta = nb.i, nb.j, align.params.beta
        neg_alpha2 = -decay.params.alpha2 if decay is not None else 0.0
        args = (codes, n, np.ascontiguousarray(tissue.motility, dtype=np.float64), areas, eta,
                sigma0, rho0, float(neg_alpha2), float(D), front, i, j, float(beta))
        if threaded:
            return motility_pass_parallel(*args, start)
        return motility_pass(*args)

    return summed


def fused_drift(hook: str, rules):
    """A callable (sim, tissue, geometry) -> the summed drift of ``rules`` (in call order) on
    ``hook``, or None when they are not all distinct built-in rules of this module's list
    (``cellsheet.plan.fused_drift``)."""
    if hook == "cellsheet_velocity_drift":
        return _velocity(rules)
    if hook == "cellsheet_motility_drift":
        return _motility(rules)
    return None
