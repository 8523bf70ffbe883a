"""Bounds on what a scene may ask for, checked before any memory is asked for.

Each bound comes from a count the scene's lengths imply, set against the size of its cells
(the spacing d between neighbouring cells: the hexagonal sheet's lattice spacing, or the
median nearest-neighbour distance of a positions file):

- ghosts: ⌈length/ghost_spacing⌉ along each boundary edge (an edge is about d long) and
  2π·r_offset/ghost_spacing on the ring around each lone cell or convex corner;
- anchors: the kept mesh rings the cells' box with points one alpha_radius apart
  (``geometry.tracking.anchors_and_frame``), so their number is the box's perimeter over
  alpha_radius: a strip or a sheet far larger than its cells, or an alpha radius far below
  their size, asks for millions;
- cells, and coordinates too large for float64 to tell neighbouring cells apart.

``check`` raises through ``fail(message, key)`` with the value, the reason and the bound.
"""

from __future__ import annotations

import math

import attrs
import numpy as np

MAX_CELLS = 10_000_000
GHOSTS_PER_SPACING = 1000  # ghost_spacing >= d / 1000
ARC_GHOSTS = 10_000  # 2π r_offset / ghost_spacing: ghosts on one lone cell's ring
ALPHA_PER_SPACING = 100  # alpha_radius >= d / 100
MAX_ANCHORS = 20_000
HEIGHT_PER_SPACING = 10  # domain.height >= d / 10 (positions files)
RESOLUTION = 1e6  # d must span at least this many float64 steps at the largest |x|


@attrs.frozen
class Extent:
    """What the bounds are measured against: the initial cells."""

    cells: int
    spacing: float  # d, µm (nan when unknown)
    x_lo: float
    x_hi: float
    height: float
    far: int | None = None  # files: the row of the cell furthest in x from the median
    far_x: float = 0.0
    file: bool = False

    def where(self) -> str:
        """The cell that stretches the box most, for messages."""
        return (f"initial position {self.far} at x = {self.far_x:g} µm" if self.file else
                f"the sheet (x from {self.x_lo:g} to {self.x_hi:g} µm)")


def hexagonal_extent(initial, domain) -> Extent:
    """The hexagonal sheet's extent, from the scene alone (nothing is generated)."""
    d = math.sqrt(2.0 * initial.mean_area / math.sqrt(3.0))
    x0 = domain.x_min + initial.x_start
    width = max(initial.columns - 1, 0) * d * math.sqrt(3.0) / 2.0
    return Extent(initial.columns * initial.rows, d, x0, x0 + width, initial.rows * d)


def positions_extent(points: np.ndarray, height: float) -> Extent:
    """The extent of positions read from a file; d is the median distance of each cell to
    its nearest neighbour (not to its periodic images: a strip too low for its cells is
    one of the things measured; unknown for one cell)."""
    from scipy.spatial import cKDTree

    n = len(points)
    x = points[:, 0]
    lo, hi = float(x.min()), float(x.max())
    far = int(np.argmax(np.abs(x - np.median(x))))
    d = float("nan")
    if n > 1 and np.isfinite(points).all():
        dist, _ = cKDTree(points).query(points, k=2)
        d = float(np.median(dist[:, 1]))
    return Extent(n, d, lo, hi, float(height), far, float(x[far]), True)


def anchors(extent: Extent, boundary) -> float:
    """How many anchor points ring the box of the initial cells and their images (the count
    ``anchors_and_frame`` makes, as a float: it may be astronomically large)."""
    a = boundary.alpha_radius
    gap = 2.0 * a + 20.0
    margin = min(2.0 * a + boundary.r_offset + boundary.ghost_spacing, extent.height)
    nx = (extent.x_hi - extent.x_lo + 2.0 * gap) / a + 2.0
    ny = (extent.height + 2.0 * margin + 2.0 * gap) / a + 2.0
    return 2.0 * nx + 2.0 * ny


def check(boundary, initial, extent: Extent, fail) -> None:
    """``fail(message, key)`` (which raises) at the first bound the scene's ``boundary`` and
    ``initial`` sections break for its cells' ``extent``."""
    b, ini = boundary, initial
    d, h, a, r = extent.spacing, b.ghost_spacing, b.alpha_radius, b.r_offset
    cells_key = "initial.file" if extent.file else "initial.columns"
    if extent.cells > MAX_CELLS:
        what = (f"holds {extent.cells} positions" if extent.file else
                f"{ini.columns} columns x {ini.rows} rows = {extent.cells} cells")
        fail(f"{what}; at most {MAX_CELLS}", cells_key)
    known = math.isfinite(d) and d > 0
    if known:
        biggest = max(abs(extent.x_lo), abs(extent.x_hi))
        if d < RESOLUTION * np.spacing(biggest):
            fail(f"{extent.where()}: float64 tells positions there apart only to "
                 f"{np.spacing(biggest):.3g} µm, too coarse for cells {d:.3g} µm apart (at "
                 f"most |x| = {d / RESOLUTION * 2.0**52:.3g} µm)",
                 cells_key if extent.file else "initial.x_start")
        if a < d / ALPHA_PER_SPACING:
            fail(f"{a:g} µm is far below the cells' spacing of {d:.3g} µm: no triangle of "
                 f"neighbouring cells is that small, so every cell would be alone, and the "
                 f"anchors around the sheet, one every alpha_radius, would number "
                 f"{anchors(extent, b):.3g}; at least {d / ALPHA_PER_SPACING:.3g} µm "
                 f"(1/{ALPHA_PER_SPACING} of the spacing)", "boundary.alpha_radius")
        if h < d / GHOSTS_PER_SPACING:
            fail(f"{h:g} µm is far below the cells' spacing of {d:.3g} µm: {d / h:.3g} ghosts "
                 f"along each boundary cell; at least {d / GHOSTS_PER_SPACING:.3g} µm "
                 f"(1/{GHOSTS_PER_SPACING} of the spacing)", "boundary.ghost_spacing")
    if 2.0 * math.pi * r / h > ARC_GHOSTS:
        fail(f"{h:g} µm with boundary.r_offset = {r:g} µm puts "
             f"{2.0 * math.pi * r / h:.3g} ghosts on the ring around each lone cell or corner; "
             f"at most {ARC_GHOSTS}, so at least {2.0 * math.pi * r / ARC_GHOSTS:.3g} µm",
             "boundary.ghost_spacing")
    if known and extent.file and extent.cells > 1 and extent.height < d / HEIGHT_PER_SPACING:
        fail(f"{extent.height:g} µm is below a tenth of the cells' spacing of {d:.3g} µm: "
             f"every cell would lie on its own periodic images; at least "
             f"{d / HEIGHT_PER_SPACING:.3g} µm", "domain.height")
    count = anchors(extent, b)
    if count > MAX_ANCHORS:
        room = MAX_ANCHORS * a / 2.0  # about the box's half-perimeter the bound allows
        width = extent.x_hi - extent.x_lo
        if extent.height >= width:
            fail(f"{extent.height:g} µm: a strip that high needs {count:.3g} anchor points "
                 f"around the sheet (one every boundary.alpha_radius = {a:g} µm); at most "
                 f"{MAX_ANCHORS}, so a strip at most about {room:.3g} µm high",
                 "domain.height" if extent.file else "initial.rows")
        fail(f"{extent.where()} makes the cells' box {width:.3g} µm wide: {count:.3g} anchor "
             f"points around it (one every boundary.alpha_radius = {a:g} µm); at most "
             f"{MAX_ANCHORS}, so at most about {room:.3g} µm from the first cell to the last "
             f"in x", cells_key)
