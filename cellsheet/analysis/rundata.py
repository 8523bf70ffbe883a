"""What the figures, the results table and the calibrator need from one output file: its time
series, profiles at chosen times, the polarity at the last map time and its births
(``load_run`` -> ``RunData``). Nothing here draws, so computing metrics needs no matplotlib."""

from __future__ import annotations

from pathlib import Path

import attrs
import numpy as np

from ..io import open_run
from .comparison import run_births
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
