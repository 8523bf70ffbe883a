"""Hypothesis strategies for tissues and scenes (needs ``hypothesis``: ``pip install
'cellsheet[test]'``).

``positions(kinds=...)`` draws ``(positions, height)``: an (N, 2) float array of cell
positions with 0 <= y < height and x >= x_min + 0.5, and the height of the periodic strip, to
be used as ``cellsheet.Boundary(height=height)`` / ``cellsheet.Geometry(positions, boundary)``
or, through ``cellsheet.testing.simulation``, as the initial tissue of a ``Simulation``. The
kinds (``KINDS``):

=================== ==========================================================================
``random``          uniform points at sheet density (0.08-0.3 cells/µm²; the reference sheet
                    has 0.14), at least 0.4 µm apart
``hex_jittered``    a patch of the hexagonal sheet, Gaussian jitter 1-25 % of the spacing
``hex``             the exact hexagonal lattice (jitter 0): Delaunay circles through 4+ points
                    at the free boundary, a row of cells exactly on the seam y = 0
``square``          an exact square lattice: every Voronoi vertex is four-fold
``collinear``       all cells on one line: a column along y or a row along x
``duplicate``       a sheet with one cell repeated exactly (no Voronoi region: the geometry
                    raises ``NumericalInstabilityError`` by design)
``near_coincident`` a sheet with one cell repeated 1e-12 µm away
``seam``            a sheet with a cell exactly on y = 0 and its neighbour just below
                    y = height (the largest float below it), across the seam
``sparse``          1, 2 or 3 cells
=================== ==========================================================================

``VALID_KINDS`` is every kind but ``duplicate`` (the default of ``positions``).

``scenes()`` draws small valid scene dicts for ``cellsheet.scene_from_dict``: the reference
model (the rules and values of examples/hexanematic.toml) on a 2-6 x 3-6 hexagonal sheet,
with some rules switched off and parameters varied within a stable range.
"""

from __future__ import annotations

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

from ..initial import hexagonal_sheet
from .reference import DIVISION_RULES, REFERENCE_RULES

__all__ = ["KINDS", "VALID_KINDS", "positions", "random_sheets", "hexagonal_patches",
           "square_lattices", "collinear_rows", "with_duplicate", "with_near_coincident",
           "on_the_seam", "sparse_sets", "scenes", "REFERENCE_RULES", "DIVISION_RULES"]

KINDS = ("random", "hex_jittered", "hex", "square", "collinear", "duplicate",
         "near_coincident", "seam", "sparse")
VALID_KINDS = tuple(k for k in KINDS if k != "duplicate")

MEAN_AREA = 7.1  # µm², the reference sheet's cell area
NEAR = 1e-12  # µm, the separation of near-coincident cells


def _seeds():
    return st.integers(0, 2**32 - 1)


def _min_image_dist(p: np.ndarray, pts: np.ndarray, height: float) -> np.ndarray:
    d = pts - p
    d[:, 1] -= height * np.round(d[:, 1] / height)
    return np.hypot(d[:, 0], d[:, 1])


def _wrap(pts: np.ndarray, height: float) -> np.ndarray:
    pts[:, 1] = np.mod(pts[:, 1], height)
    pts[pts[:, 1] >= height, 1] = 0.0
    return pts


@st.composite
def random_sheets(draw, *, min_cells: int = 2, max_cells: int = 40, x_min: float = 0.0):
    """Uniform random points at the density of a sheet, at least 0.4 µm apart (periodic)."""
    n = draw(st.integers(min_cells, max_cells))
    height = draw(st.floats(8.0, 25.0))
    density = draw(st.floats(0.08, 0.3))
    width = max(n / (height * density), 1.0)
    rng = np.random.default_rng(draw(_seeds()))
    pts = np.empty((0, 2))
    for _ in range(60 * n):
        p = np.array([x_min + 0.5 + rng.uniform(0.0, width), rng.uniform(0.0, height)])
        if len(pts) == 0 or _min_image_dist(p, pts, height).min() > 0.4:
            pts = np.vstack([pts, p])
        if len(pts) == n:
            break
    assume(len(pts) >= min_cells)
    return pts, float(height)


@st.composite
def hexagonal_patches(draw, *, jitter=None, max_columns: int = 6, max_rows: int = 6,
                      x_min: float = 0.0):
    """A patch of the reference hexagonal sheet (cell area 7.1 µm²); ``jitter`` (in lattice
    spacings) is drawn from 0.01-0.25 unless given (0 gives the exact lattice)."""
    cols = draw(st.integers(2, max_columns))
    rows = draw(st.integers(3, max_rows))
    if jitter is None:
        jitter = draw(st.floats(0.01, 0.25))
    x_start = draw(st.floats(0.5, 4.0))
    rng = np.random.default_rng(draw(_seeds()))
    pts, height = hexagonal_sheet(cols, rows, MEAN_AREA, x_min + x_start, jitter, rng)
    pts[:, 0] = np.maximum(pts[:, 0], x_min + 0.5)
    return _wrap(pts, height), float(height)


@st.composite
def square_lattices(draw, *, max_columns: int = 6, max_rows: int = 7, max_cells: int = 42,
                    x_min: float = 0.0):
    """An exact square lattice of at most ``max_cells`` (and at least 6) cells: four cells on
    every Delaunay circle. Rows sit on the seam (y = 0) or straddle it."""
    cols = draw(st.integers(2, max(2, min(max_columns, max_cells // 3))))
    rows = draw(st.integers(3, max(3, min(max_rows, max_cells // cols))))
    s = draw(st.floats(2.2, 3.2))
    x_start = draw(st.floats(0.5, 3.0))
    y_off = draw(st.sampled_from([0.0, 0.5]))
    c, r = np.meshgrid(np.arange(cols), np.arange(rows), indexing="ij")
    pts = np.column_stack([x_min + x_start + s * c.ravel(), s * (r.ravel() + y_off)])
    return pts.astype(float), float(rows * s)


@st.composite
def collinear_rows(draw, *, max_cells: int = 10, x_min: float = 0.0):
    """Every cell on one straight line: a column along y (evenly spaced, so its periodic
    images are collinear too) or a row along x at one y."""
    n = draw(st.integers(2, max_cells))
    s = draw(st.floats(2.0, 3.5))
    x0 = x_min + draw(st.floats(0.5, 5.0))
    if draw(st.booleans()):  # a column
        height = n * s
        pts = np.column_stack([np.full(n, x0), s * np.arange(n)])
    else:  # a row
        height = draw(st.floats(6.0, 25.0))
        y = draw(st.floats(0.0, height, exclude_max=True))
        pts = np.column_stack([x0 + s * np.arange(n), np.full(n, y)])
    return pts.astype(float), float(height)


def _sheets(max_cells: int, x_min: float):
    return st.one_of(random_sheets(min_cells=3, max_cells=max_cells, x_min=x_min),
                     hexagonal_patches(x_min=x_min))


@st.composite
def with_duplicate(draw, base=None, *, max_cells: int = 40, x_min: float = 0.0):
    """A sheet (from ``base``) plus an exact copy of one of its cells, appended last."""
    pts, height = draw(base if base is not None else _sheets(max_cells, x_min))
    k = draw(st.integers(0, len(pts) - 1))
    return np.vstack([pts, pts[k]]), height


@st.composite
def with_near_coincident(draw, base=None, *, distance: float = NEAR, max_cells: int = 40,
                         x_min: float = 0.0):
    """A sheet plus a copy of one of its cells ``distance`` (1e-12 µm) away, appended last."""
    pts, height = draw(base if base is not None else _sheets(max_cells, x_min))
    k = draw(st.integers(0, len(pts) - 1))
    angle = draw(st.floats(0.0, 2 * np.pi))
    q = pts[k] + distance * np.array([np.cos(angle), np.sin(angle)])
    q[0] = max(q[0], x_min)
    if not (0.0 <= q[1] < height):  # crossed the seam: go the other way in y
        q[1] = pts[k, 1] - (q[1] - pts[k, 1])
    q[1] = min(max(q[1], 0.0), np.nextafter(height, 0.0))
    assume(np.any(q != pts[k]))
    return np.vstack([pts, q]), height


@st.composite
def on_the_seam(draw, *, max_cells: int = 40, x_min: float = 0.0):
    """A sheet with one cell exactly on the seam (y = 0) and another, its neighbour across
    the seam, at the largest y below the height (0.5-2 µm to its side in x)."""
    pts, height = draw(_sheets(max_cells, x_min))
    assume(len(pts) >= 3)
    pts = pts.copy()
    pts[0, 1] = 0.0
    pts[1] = (pts[0, 0] + draw(st.floats(0.5, 2.0)), np.nextafter(height, 0.0))
    for k in (0, 1):
        d = _min_image_dist(pts[k], pts, height)
        d[k] = np.inf
        assume(d.min() > 0.3)
    return pts, height


@st.composite
def sparse_sets(draw, *, x_min: float = 0.0):
    """1, 2 or 3 cells, 0.5-10 µm apart, in strips 6-30 µm high."""
    n = draw(st.integers(1, 3))
    height = draw(st.floats(6.0, 30.0))
    width = draw(st.floats(0.5, 10.0))
    rng = np.random.default_rng(draw(_seeds()))
    pts = np.empty((0, 2))
    for _ in range(200):
        p = np.array([x_min + 0.5 + rng.uniform(0.0, width), rng.uniform(0.0, height)])
        if len(pts) == 0 or _min_image_dist(p, pts, height).min() > 0.5:
            pts = np.vstack([pts, p])
        if len(pts) == n:
            break
    assume(len(pts) == n)
    return pts, float(height)


def positions(kinds=VALID_KINDS, *, max_cells: int = 40, x_min: float = 0.0):
    """``(positions, height)`` of one of ``kinds`` (see the module docstring): positions
    (N, 2) float64 with 0 <= y < height and x >= x_min + 0.5 (x_min the wall)."""
    if isinstance(kinds, str):
        kinds = (kinds,)
    makers = {
        "random": lambda: random_sheets(max_cells=max_cells, x_min=x_min),
        "hex_jittered": lambda: hexagonal_patches(x_min=x_min),
        "hex": lambda: hexagonal_patches(jitter=0.0, x_min=x_min),
        "square": lambda: square_lattices(max_cells=max_cells, x_min=x_min),
        "collinear": lambda: collinear_rows(x_min=x_min),
        "duplicate": lambda: with_duplicate(max_cells=max_cells, x_min=x_min),
        "near_coincident": lambda: with_near_coincident(max_cells=max_cells, x_min=x_min),
        "seam": lambda: on_the_seam(max_cells=max_cells, x_min=x_min),
        "sparse": lambda: sparse_sets(x_min=x_min),
    }
    unknown = [k for k in kinds if k not in makers]
    if unknown or not kinds:
        raise ValueError(f"unknown kind(s) {unknown}; known: {', '.join(KINDS)}")
    return st.one_of([makers[k]() for k in kinds])


# -- scenes -----------------------------------------------------------------------------------
# rules scenes() may switch off; "division" stands for the whole division group
OPTIONAL = ("propulsion", "pair_potential", "wall", "ou_noise", "alignment", "front_bias",
            "division", "area_gate", "velocity_gate", "shape_gate")
# parameter -> (low, high), all within the range where dt = 0.01 hr is stable
VARIED = {
    ("propulsion", "kappa"): (0.5, 1.5),
    ("pair_potential", "U0"): (100.0, 300.0),
    ("alignment", "beta"): (0.0, 0.3),
    ("front_bias", "D"): (0.0, 10.0),
    ("ou_noise", "sigma0"): (0.0, 8.0),
    ("division_timer", "mean_cycle"): (0.5, 10.0),
}
# parameter -> choices, the first (the one hypothesis shrinks to) lets cells divide at once
CHOSEN = {
    ("division_timer", "initial_max"): (0.0, 0.02, 10.0),
    ("area_gate", "R_d"): (1.0, 2.0, 5.2),
    ("shape_gate", "R0"): (0.5, 2.0),
}


@st.composite
def scenes(draw, *, max_columns: int = 6, max_rows: int = 6, steps: int = 5,
           optional=OPTIONAL, vary: bool = True):
    """A small valid scene dict (for ``cellsheet.scene_from_dict``): the reference model on a
    hexagonal sheet of 2-``max_columns`` x 3-``max_rows`` cells (jitter 0-0.15), with each
    rule of ``optional`` switched off one time in four (``"division"`` switches the whole
    division group; ``division_timer`` stays on whenever division is) and, with ``vary``, a
    few parameters drawn from a stable range (``VARIED``) and the division thresholds from
    ``CHOSEN``. Every rule is listed, with ``enabled``; the output path is empty (no file).

    The simplest example (the one hypothesis shrinks towards) is the full model on a
    ``max_columns`` x ``max_rows`` sheet whose cells are ready to divide at once."""
    rules = {name: {"enabled": True} for name in REFERENCE_RULES}
    for name in optional:
        if draw(st.integers(0, 3)) == 3:  # off one time in four (the simplest example: on)
            if name == "division":
                for r in DIVISION_RULES:
                    rules[r]["enabled"] = False
            else:
                rules[name]["enabled"] = False
    if vary:
        for (rule, key), (lo, hi) in VARIED.items():
            if draw(st.booleans()):
                rules[rule][key] = draw(st.floats(lo, hi))
        for (rule, key), choices in CHOSEN.items():
            rules[rule][key] = draw(st.sampled_from(choices))
    return {
        "run": {"seed": draw(st.integers(0, 2**31 - 1)), "dt": 0.01, "steps": steps},
        "initial": {"kind": "hexagonal",
                    "columns": draw(st.sampled_from(range(max_columns, 1, -1))),
                    "rows": draw(st.sampled_from(range(max_rows, 2, -1))),
                    "jitter": draw(st.sampled_from([0.05, 0.0, 0.02, 0.15]))},
        "domain": {},
        "boundary": {},
        "output": {"path": "", "figure": False},
        "rules": rules,
    }
