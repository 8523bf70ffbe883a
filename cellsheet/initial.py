"""Initial configurations: a jittered hexagonal sheet against the wall, or positions from a file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import limits
from .errors import InitialConditionError, SceneError


def hexagonal_sheet(columns: int, rows: int, mean_area: float, x_start: float,
                    jitter: float, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """A hexagonal lattice of ``columns`` x ``rows`` points whose Voronoi cells have area
    ``mean_area``, periodic in y; returns (positions, strip height)."""
    d = np.sqrt(2.0 * mean_area / np.sqrt(3.0))  # nearest-neighbour distance
    height = rows * d
    c, r = np.meshgrid(np.arange(columns), np.arange(rows), indexing="ij")
    x = x_start + c * d * np.sqrt(3.0) / 2.0
    y = (r + 0.5 * (c % 2)) * d
    pts = np.column_stack([x.ravel(), y.ravel()])
    if jitter > 0:
        pts += rng.normal(0.0, jitter * d, pts.shape)
    pts[:, 1] = np.mod(pts[:, 1], height)
    return pts, height


def initial_positions(scene, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """The initial cells of ``scene`` (``initial.kind``) and the strip height, checked:
    finite, in front of the wall, inside the strip, within ``cellsheet.limits``.
    ``rng`` draws the hexagonal sheet's jitter (the first child of the run's seed)."""
    def fail(message: str, key: str):
        """A bound of ``cellsheet.limits`` is broken: the key and the scene file."""
        cls = InitialConditionError if key.startswith("initial.") else SceneError
        raise cls(message, key=key, source=scene.source or None)

    ini, dom = scene.initial, scene.domain
    if ini.kind == "hexagonal":
        limits.check(scene.boundary, ini, limits.hexagonal_extent(ini, dom), fail)
        pts, height = hexagonal_sheet(ini.columns, ini.rows, ini.mean_area,
                                      dom.x_min + ini.x_start, ini.jitter, rng)
        if dom.height and abs(dom.height - height) > 1e-9 * height:
            raise InitialConditionError(
                f"domain.height = {dom.height:g} does not fit the hexagonal sheet, whose "
                f"{ini.rows} rows make the strip {height:g} µm high; leave domain.height at "
                f"0 or change initial.rows", key="domain.height")
    else:
        if not ini.file:
            raise InitialConditionError("kind = 'file' needs initial.file", key="initial.file")
        path = Path(ini.file)
        if not path.is_absolute():
            path = Path(scene.base_dir) / path
        pts = read_positions(path)
        if dom.height <= 0:
            raise InitialConditionError("positions from a file need domain.height > 0",
                                        key="domain.height")
        height = dom.height
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise InitialConditionError(f"initial position {int(np.flatnonzero(bad)[0])} is not "
                                    "finite", key="initial")
    behind = pts[:, 0] < dom.x_min
    if behind.any():
        k = int(np.flatnonzero(behind)[0])
        raise InitialConditionError(f"initial position {k} has x = {pts[k, 0]:g} behind the "
                                    f"wall at x_min = {dom.x_min:g}", key="initial")
    if ini.kind == "file":
        out = (pts[:, 1] < 0) | (pts[:, 1] >= height)
        if out.any():
            k = int(np.flatnonzero(out)[0])
            raise InitialConditionError(f"initial position {k} has y = {pts[k, 1]:g} outside "
                                        f"[0, {height:g})", key="initial")
        limits.check(scene.boundary, ini, limits.positions_extent(pts, height), fail)
    return pts, float(height)


def read_positions(path: Path) -> np.ndarray:
    """Positions (N, 2) from ``.npy`` or ``.csv`` (two columns x, y; a header line is allowed)."""
    path = Path(path)
    if not path.exists():
        raise InitialConditionError(f"initial positions file not found: {path}",
                                    key="initial.file")
    if not path.is_file():  # a directory, or a device that would be read forever
        raise InitialConditionError(f"{path} is not a regular file", key="initial.file")
    try:
        if path.suffix == ".npy":
            pts = np.load(path, allow_pickle=False)
        else:
            pts = _read_csv(path)
    except InitialConditionError:
        raise
    except Exception as exc:  # numpy raises many kinds for malformed files
        raise InitialConditionError(f"cannot read positions from {path}: {exc}",
                                    key="initial.file") from None
    kinds = {"c": "complex numbers", "V": "a structured array", "O": "Python objects",
             "b": "booleans", "U": "strings", "S": "bytes", "M": "dates", "m": "time spans"}
    if pts.dtype.kind not in "fiu":  # would be cast (complex: its imaginary part dropped)
        raise InitialConditionError(
            f"{path} holds {kinds.get(pts.dtype.kind, str(pts.dtype))} ({pts.dtype}); "
            "expected an (N, 2) array of real numbers (x, y)", key="initial.file")
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
        raise InitialConditionError(f"{path}: expected N rows of two numbers (x, y), "
                                    f"got shape {pts.shape}", key="initial.file")
    return pts


def _read_csv(path: Path) -> np.ndarray:
    rows = []
    header_seen = False
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [p.strip() for p in s.split(",")]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            if not rows and not header_seen:  # one header line before the numbers
                header_seen = True
                continue
            raise InitialConditionError(f"{path}:{lineno}: not two numbers: {s!r}",
                                        key="initial.file") from None
        if len(vals) != 2:
            raise InitialConditionError(f"{path}:{lineno}: expected 2 columns (x, y), "
                                        f"got {len(vals)}", key="initial.file")
        rows.append(vals)
    return np.array(rows, dtype=np.float64).reshape(-1, 2)
