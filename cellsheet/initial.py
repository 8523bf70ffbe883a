"""Initial configurations: a jittered hexagonal sheet against the wall, or positions from a file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InitialConditionError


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
