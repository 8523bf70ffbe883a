"""``cellsheet export RUN.h5 --to vtk|csv|parquet [--frames SPEC] -o DIR``.

- ``vtk``: one ``.vtu`` polygon mesh per frame (every cell's Voronoi polygon, the same
  polygons ``cellsheet figures`` draws, with its observables as cell data) and a ``.pvd``
  collection that ParaView opens as one time series. Written with meshio (pure Python and
  numpy: a light optional dependency; pyvista would bring all of VTK for writing a few XML
  files). Cells of a mesh are grouped by their number of vertices (meshio writes one block per
  polygon size): match them by the cell data ``id``.
- ``csv`` / ``parquet``: one table, one row per cell and frame, the columns of
  ``cellsheet.analysis.rundata.COLUMNS`` (parquet through pandas + pyarrow).

meshio, pandas and pyarrow are the ``export`` extra (``pip install 'cellsheet[export]'``).
"""

from __future__ import annotations

import re
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from .analysis.rundata import COLUMNS, CellFrame, RunFrames
from .errors import OutputError, SceneError
from .optional import need

FORMATS = ("vtk", "csv", "parquet")

# VTK cell data: name -> (columns of ``CellFrame.columns()``; several make a 3-vector, z = 0)
VTK_FIELDS = {
    "id": ("id",), "parent": ("parent",),
    "area": ("area",), "neighbours": ("neighbours",), "defect_charge": ("defect_charge",),
    "hexatic": ("hexatic",), "polarity": ("polarity",), "polarity_angle": ("polarity_angle",),
    "speed": ("speed",), "velocity": ("vx", "vy"), "motility": ("mx", "my"),
    "peripheral": ("peripheral",),
}


def parse_frames(spec: str | None, n: int) -> list[int]:
    """Frame indices of ``spec`` among ``n`` frames: ``None`` (all), ``-1`` (the last),
    ``0,5,10`` (those), ``0:10`` or ``0:10:2`` (a Python slice: the end is excluded), or a
    comma-separated mix. Negative indices count from the end. A bad spec or an index beyond
    the run is one ``SceneError`` line; repeated frames are kept once, in order."""
    if spec is None:
        return list(range(n))
    text = str(spec).strip()
    if not text:
        raise SceneError("--frames is empty: give e.g. 0:10, -1 or 0,5,10")
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if re.fullmatch(r"[+-]?\d+", part):
            k = int(part)
            if not -n <= k < n:
                raise SceneError(f"--frames {text}: frame {k} is beyond the run's {n} frames "
                                 f"(0 to {n - 1}, or -{n} to -1)")
            out.append(k % n)
        elif re.fullmatch(r"\s*[+-]?\d*\s*:\s*[+-]?\d*\s*(:\s*[+-]?\d*\s*)?", part):
            bits = [int(b) if b.strip() else None for b in part.split(":")]
            if len(bits) == 3 and bits[2] == 0:
                raise SceneError(f"--frames {text}: the step of {part!r} is 0")
            out.extend(range(n)[slice(*bits)])
        else:
            raise SceneError(f"--frames {text}: {part!r} is not a frame index or a range "
                             "(e.g. 0:10, -1, 0,5,10)")
    seen, picks = set(), []
    for k in out:
        if k not in seen:
            seen.add(k)
            picks.append(k)
    if not picks:
        raise SceneError(f"--frames {text} selects no frame of the run's {n}")
    return picks


# -- VTK --------------------------------------------------------------------------------------
def frame_mesh(frame: CellFrame):
    """The cells of ``frame`` as a meshio polygon mesh (z = 0) with their observables as cell
    data; cells grouped by number of vertices (one block per size)."""
    meshio = need("meshio", "VTK export")
    polys = frame.polygon_list()
    cols = frame.columns()
    counts = np.array([len(p) for p in polys], dtype=np.int64)
    points = np.zeros((int(counts.sum()), 3))
    if len(polys):
        points[:, :2] = np.concatenate(polys)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    blocks, data = [], {name: [] for name in VTK_FIELDS}
    for size in np.unique(counts):
        rows = np.flatnonzero(counts == size)
        blocks.append(("polygon", start[rows, None] + np.arange(size)[None, :]))
        for name, parts in VTK_FIELDS.items():
            if len(parts) == 1:
                v = np.asarray(cols[parts[0]])[rows]
                data[name].append(v.astype(np.uint8) if v.dtype == bool else v)
            else:
                v = np.zeros((len(rows), 3))
                for j, c in enumerate(parts):
                    v[:, j] = cols[c][rows]
                data[name].append(v)
    return meshio.Mesh(points, blocks, cell_data=data)


def write_pvd(path: Path, entries) -> Path:
    """A ParaView collection: ``entries`` (time in hr, file name relative to ``path``)."""
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for t, name in entries:
        ET.SubElement(coll, "DataSet", timestep=repr(float(t)), group="", part="0", file=name)
    ET.indent(root)
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="utf-8")
    return path


def export_vtk(run: RunFrames, frames, out: Path) -> list[Path]:
    need("meshio", "VTK export")
    stem = run.path.stem
    written, entries = [], []
    width = max(4, len(str(max(frames, default=0))))
    for k in frames:
        frame = run.frame(k)
        name = f"{stem}_{k:0{width}d}.vtu"
        frame_mesh(frame).write(out / name)
        written.append(out / name)
        entries.append((frame.time, name))
    written.append(write_pvd(out / f"{stem}.pvd", entries))
    return written


# -- tables -----------------------------------------------------------------------------------
def export_table(run: RunFrames, frames, out: Path, fmt: str) -> list[Path]:
    target = out / f"{run.path.stem}.{fmt}"
    if fmt == "parquet":
        need("pandas", "parquet export")
        need("pyarrow", "parquet export")
        run.to_dataframe(frames).to_parquet(target, index=False)
    else:
        _write_csv(run, frames, target)
    return [target]


def _write_csv(run: RunFrames, frames, target: Path) -> None:
    """CSV without pandas: a header of ``COLUMNS`` and one line per cell and frame."""
    with open(target, "w", newline="") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        for k in frames:
            cols = run.frame(k).columns()
            text = []
            for name in COLUMNS:
                v = np.asarray(cols[name])
                if v.dtype == bool:
                    text.append(np.where(v, "True", "False"))
                elif v.dtype.kind in "iu":
                    text.append(v.astype(str))
                else:
                    text.append(np.array([repr(float(x)) for x in v], dtype=object))
            for row in zip(*text):
                fh.write(",".join(row) + "\n")


# -- the command ------------------------------------------------------------------------------
def export_run(path, to: str, out, frames: str | None = None) -> list[Path]:
    """Write the frames ``frames`` (a ``parse_frames`` spec) of the run file ``path`` in
    format ``to`` into the directory ``out``; returns the files written."""
    if to not in FORMATS:
        raise SceneError(f"--to {to}: choose one of {', '.join(FORMATS)}")
    if to == "vtk":
        need("meshio", "VTK export")
    elif to == "parquet":
        need("pandas", "parquet export")
        need("pyarrow", "parquet export")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"-o {out} is a file; give a directory")
    with RunFrames(path) as run:
        if len(run) == 0:
            raise OutputError(f"{path} holds no frames")
        picks = parse_frames(frames, len(run))
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create {out}: {exc.strerror or exc}") from None
        if to == "vtk":
            return export_vtk(run, picks, out)
        return export_table(run, picks, out, to)
