"""What the figures, the results table and the calibrator need from one output file: its time
series, profiles at chosen times, the polarity at the last map time and its births
(``load_run`` -> ``RunData``). Nothing here draws, so computing metrics needs no matplotlib.

Per cell and frame: ``open_frames(path)`` -> ``RunFrames``; ``run.frame(k)`` is a
``CellFrame`` (a ``Snapshot``) whose ``columns()`` / ``to_dataframe()`` hold every observable
of ``COLUMNS``; ``run.to_dataframe()`` stacks the frames (pandas: the ``export`` extra)."""

from __future__ import annotations

from pathlib import Path

import attrs
import numpy as np

from ..io import open_run
from .comparison import run_births
from .observables import PERIPHERAL_AREA
from .profiles import profiles
from .series import time_series
from .snapshot import Snapshot, frames_at, run_boundary

PROFILE_TIMES = (20.0, 40.0, 60.0, 80.0, 100.0)  # hr: the paper's profile times
MAP_TIMES = (20.0, 60.0, 100.0)  # hr: its maps; polarity at the last


def select_frames(times, requested) -> list[tuple[float, int]]:
    """(time label, frame) for the requested times within the run (nearest stored frame);
    the last frame when none is."""
    times = np.asarray(times)
    got = frames_at(times, requested)
    if not got and len(times):
        got = [(float(times[-1]), len(times) - 1)]
    # two requested times on one frame: keep the first
    seen, out = set(), []
    for t, k in got:
        if k not in seen:
            seen.add(k)
            out.append((t, k))
    return out


@attrs.define
class RunData:
    path: Path
    height: float
    x_min: float
    series: object  # TimeSeries
    profiles: dict  # time label -> Profiles
    polarity: dict | None  # at the polarity time: magnitude, angle, peripheral, time
    maps: dict  # time label -> Snapshot (run 0 only)
    x_max: float  # largest x in any frame
    seed: int  # the run's seed (pairs run k across conditions)
    births: object  # comparison.Births: births per bin over the run

    def frame(self, k: int) -> "CellFrame":
        """Frame ``k`` of the run's file with its per-cell observables (``CellFrame``)."""
        with RunFrames(self.path) as run:
            return run.frame(k)

    def to_dataframe(self, frames=None):
        """One row per cell and frame of the run's file (``RunFrames.to_dataframe``)."""
        with RunFrames(self.path) as run:
            return run.to_dataframe(frames)


def load_run(path: Path, *, times, map_times, with_maps: bool) -> RunData:
    with open_run(path) as run:
        boundary = run_boundary(run)
        series = time_series(run)
        stored = run.times
        snaps: dict[int, Snapshot] = {}

        def snap(k):
            if k not in snaps:
                snaps[k] = Snapshot.from_frame(run.frame(k), boundary)
            return snaps[k]

        prof = {t: profiles(snap(k)) for t, k in select_frames(stored, times)}
        map_frames = select_frames(stored, map_times)
        pol = None
        if map_frames:
            t, k = map_frames[-1]
            s = snap(k)
            pol = {"time": t, "magnitude": s.polarity.magnitude, "angle": s.polarity.angle,
                   "peripheral": s.peripheral()}
        maps = {t: snap(k) for t, k in map_frames} if with_maps else {}
        return RunData(Path(path), boundary.height, boundary.x_min, series, prof, pol, maps,
                       float(np.nanmax(series.border)), run.seed, run_births(run))


# -- per-cell tables -------------------------------------------------------------------------
# column -> (unit, meaning) of ``CellFrame.columns()``: one row per cell. docs/output.md lists
# them; the VTK export writes the same quantities as cell data.
COLUMNS = {
    "step": ("", "step index of the frame"),
    "time": ("hr", "time of the frame"),
    "id": ("", "stable cell id"),
    "parent": ("", "id of the mother, -1 for initial cells"),
    "x": ("µm", "position x"),
    "y": ("µm", "position y, in [0, height)"),
    "vx": ("µm/hr", "velocity x"),
    "vy": ("µm/hr", "velocity y"),
    "speed": ("µm/hr", "|v|"),
    "mx": ("µm/hr", "motility x"),
    "my": ("µm/hr", "motility y"),
    "motility": ("µm/hr", "|m|"),
    "area": ("µm²", "Voronoi area (as stored)"),
    "neighbours": ("", "Voronoi neighbours z (ghosts excluded)"),
    "defect_charge": ("", "topological charge s = 6 - z"),
    "hexatic": ("", "|γ6|, hexatic order (1 for a regular hexagon)"),
    "polarity": ("µm²", "λ1 - λ2 of the covariance of the polygon's vertices"),
    "polarity_angle": ("deg", "director e1 from the x axis, in [-90, 90]"),
    "peripheral": ("", f"A >= {PERIPHERAL_AREA} µm² (peripheral) or not (bulk)"),
}


def _pandas():
    from ..optional import need

    return need("pandas", "parquet and data frames")


class CellFrame(Snapshot):
    """One stored frame with the observables of ``cellsheet.analysis`` (a ``Snapshot``):
    ``columns()`` gives every per-cell quantity of ``COLUMNS`` as arrays, ``to_dataframe()``
    the same as a pandas DataFrame (one row per cell, in tissue order)."""

    parent: np.ndarray

    @classmethod
    def from_frame(cls, frame, boundary) -> "CellFrame":
        snap = super().from_frame(frame, boundary)
        snap.parent = np.asarray(frame.parent)
        return snap

    def columns(self) -> dict[str, np.ndarray]:
        n = len(self)
        pol = self.polarity
        return {
            "step": np.full(n, self.step, dtype=np.int64),
            "time": np.full(n, self.time, dtype=np.float64),
            "id": np.asarray(self.ids, dtype=np.int64),
            "parent": np.asarray(self.parent, dtype=np.int64),
            "x": self.position[:, 0], "y": self.position[:, 1],
            "vx": self.velocity[:, 0], "vy": self.velocity[:, 1], "speed": self.speed,
            "mx": self.motility[:, 0], "my": self.motility[:, 1],
            "motility": np.hypot(self.motility[:, 0], self.motility[:, 1]),
            "area": self.area,
            "neighbours": np.asarray(self.coordination, dtype=np.int64),
            "defect_charge": np.asarray(self.charge, dtype=np.int64),
            "hexatic": self.hexatic,
            "polarity": pol.magnitude, "polarity_angle": pol.angle,
            "peripheral": self.peripheral(),
        }

    def to_dataframe(self):
        """One row per cell, the columns of ``COLUMNS`` (units: ``COLUMNS[name][0]``)."""
        return _pandas().DataFrame(self.columns())


class RunFrames:
    """A run file read frame by frame with the observables of ``cellsheet.analysis``:
    ``run.frame(k)`` is a ``CellFrame`` (negative ``k`` counts from the end), ``run.to_dataframe()``
    one row per cell and frame. Use as a context manager, or ``close()`` it."""

    def __init__(self, path):
        self.path = Path(path)
        self.file = open_run(path)
        try:
            self.boundary = run_boundary(self.file)
        except BaseException:
            self.file.close()
            raise
        self._cache: dict[int, CellFrame] = {}

    def __len__(self) -> int:
        return len(self.file)

    @property
    def steps(self) -> np.ndarray:
        return self.file.steps

    @property
    def times(self) -> np.ndarray:
        return self.file.times

    @property
    def height(self) -> float:
        return self.boundary.height

    @property
    def x_min(self) -> float:
        return self.boundary.x_min

    def frame(self, k: int) -> CellFrame:
        n = len(self)
        if not -n <= k < n:
            raise IndexError(f"frame {k} out of range ({n} frames)")
        k = int(k) % n
        if k not in self._cache:
            if len(self._cache) >= 8:  # geometries are large: keep the last few
                self._cache.pop(next(iter(self._cache)))
            self._cache[k] = CellFrame.from_frame(self.file.frame(k), self.boundary)
        return self._cache[k]

    def to_dataframe(self, frames=None):
        """One row per cell and frame (``frames``: indices, default all), the columns of
        ``COLUMNS``."""
        pd = _pandas()
        ks = range(len(self)) if frames is None else frames
        parts = [self.frame(k).to_dataframe() for k in ks]
        return pd.concat(parts, ignore_index=True) if parts else \
            pd.DataFrame({c: [] for c in COLUMNS})

    def close(self) -> None:
        self._cache.clear()
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_frames(path) -> RunFrames:
    """``RunFrames(path)``: the run file at ``path`` with per-cell observables."""
    return RunFrames(path)
