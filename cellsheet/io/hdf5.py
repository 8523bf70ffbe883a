"""HDF5 output in the contract of docs/output.md.

Per-cell data are contiguous ragged arrays (the CF "count" representation): frame k is rows
``offset[k] : offset[k] + count[k]`` of every ``/cells/*`` dataset. Datasets are created up
front and the file is switched to SWMR mode, so every flushed frame survives a crash and the
file can be read while it is written.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import attrs
import h5py
import numpy as np

from ..errors import OutputError
from ..hooks import Rule, hookimpl
from .checkpoint import create_checkpoint_group
from .frame_index import index_lengths, indexed_frames
from .integrity import check_readable, live_writer
from .lock import FileLock
from .space import abandon, chunk_growth_rows, held_stderr, lack_of_space


def check_output_path(path) -> Path:
    """``path`` as an output file's path, or a one-line ``OutputError``."""
    if path is None or str(path).strip() == "":
        raise OutputError("the output path is empty")
    p = Path(path)
    if p.suffix.lower() == ".png":
        raise OutputError(f"output {p} ends in .png: give the HDF5 file (e.g. "
                          f"{p.with_suffix('.h5')}); its figure is written beside it")
    if len(p.name.encode()) > 250:
        raise OutputError(f"output file name is too long ({len(p.name.encode())} bytes; "
                          "at most 250)")
    for part in p.parent.parts:  # checked before any system call, which would only fail
        if len(part.encode()) > 255:
            raise OutputError(f"output {p}: the directory name {part[:20]}... is too long "
                              f"({len(part.encode())} bytes; at most 255)")
    try:
        if p.is_dir():
            raise OutputError(f"output {p} is a directory; give a file name")
    except OSError as exc:
        raise OutputError(f"output {p}: {exc.strerror or exc}") from None
    return p


def figure_path(path) -> Path:
    """Where the PNG of the output ``path`` goes: beside it, never onto it."""
    p = Path(path)
    png = p.with_suffix(".png")
    return png if png != p else p.with_name(p.name + ".png")

CELL_FIELDS = {  # name -> (trailing shape, dtype)
    "id": ((), np.int64),
    "parent": ((), np.int64),
    "position": ((2,), np.float64),
    "velocity": ((2,), np.float64),
    "motility": ((2,), np.float64),
    "area": ((), np.float64),
    "neighbours": ((), np.int32),
}
FRAME_FIELDS = {"step": np.int64, "time": np.float64, "offset": np.int64, "count": np.int64}
# adaptive steps (run.tolerance): /steps, one row per accepted step, written with each frame
STEP_FIELDS = {"time": np.float64, "dt": np.float64, "error": np.float64, "rejected": np.int32}
EVENT_FIELDS = {"step": np.int64, "time": np.float64, "kind": "S16", "id": np.int64,
                "other": np.int64}
# output.compression -> the HDF5 filters of the per-cell datasets (/cells/*, /vertices);
# h5py decodes every one of them on reading, so readers need not know which was used
COMPRESSION = {
    "none": {},
    "lzf": {"compression": "lzf"},
    "gzip": {"compression": "gzip", "compression_opts": 1},
    "shuffle+gzip": {"shuffle": True, "compression": "gzip", "compression_opts": 1},
    "shuffle+lzf": {"shuffle": True, "compression": "lzf"},
}
# "auto" (the default): shuffle+gzip when the first frame fills a chunk, else none. A frame
# smaller than a chunk leaves its last chunk partly filled, and the next frame compresses that
# chunk again and writes it anew elsewhere in the file, the old copy's space lost: for the
# reference strip (1 520 cells, chunks of 8 192 rows) the compressed file came out 1.7x the
# uncompressed one, and the filter made each frame several times slower to write
# (docs/performance.md, "Output"). The choice is made once, at the first frame.
DEFAULT_COMPRESSION = "auto"
AUTO_MIN_CELLS = 8192  # = the per-cell datasets' chunk rows
CHUNK_ROWS = 8192


def resolve_compression(choice: str, cells: int) -> str:
    """The filter a new file gets for ``output.compression = choice`` and a first frame of
    ``cells`` cells."""
    if choice != "auto":
        return choice
    return "shuffle+gzip" if cells >= AUTO_MIN_CELLS else "none"


def output_columns(sim) -> dict:
    """Rule columns every frame stores (``/cells/NAME``): the names the active rules list
    in ``outputs``, with their shape and dtype, in name order."""
    out = {}
    for name in sorted({c for rule in sim.rules.values() for c in getattr(rule, "outputs", ())}):
        if name in CELL_FIELDS or name not in sim.tissue:
            from ..errors import PluginError

            raise PluginError(f"a rule lists '{name}' in outputs, which is "
                              + ("a core field of every frame" if name in CELL_FIELDS else
                                 "no tissue column (declare it in the rule's columns)"))
        col = sim.tissue[name]
        out[name] = (col.shape[1:], col.dtype)
    return out


class FrameWriter(Rule):
    """Observer writing a frame every ``every`` steps (and the first and last states)."""

    name = "hdf5_output"
    needs = frozenset({"areas", "coordination"})
    reads = frozenset({"position", "velocity", "motility", "parent"})  # every frame stores them

    def __init__(self, path, every: int, *, overwrite: bool = False, vertices: bool = False,
                 append_after: int | None = None, scene_text: str | None = None,
                 lock: "FileLock | bool" = True, after_time: float | None = None,
                 compression: str = DEFAULT_COMPRESSION):
        super().__init__()
        self.path = check_output_path(path)
        self.every = int(every)
        if compression not in COMPRESSION and compression != "auto":
            raise OutputError(f"output.compression = {compression!r}: one of auto, "
                              + ", ".join(COMPRESSION))
        # a new file's per-cell filters; a continued file keeps those it was written with
        self.compression = compression
        self.overwrite = overwrite
        self.store_vertices = vertices
        self.checkpointer = None
        if vertices:
            self.needs = self.needs | {"polygons"}
        self.file = None
        self._last_step = -1
        self._stats_written = 0  # rows of sim.step_stats already in /steps
        self.extra: dict = {}  # rule columns stored in every frame (output_columns)
        self._events: list = []  # (step, time, kind, ids, others) not yet written
        self.broken: str | None = None  # why the file can no longer be written
        # one writer per file: the lock comes before anything touches the file
        if isinstance(lock, FileLock):
            self.lock = lock
        else:
            self.lock = FileLock(self.path).acquire() if lock else None
        try:
            if append_after is not None:
                self.guarded(self._reopen, int(append_after), scene_text, after_time)
            elif self.path.exists() and not overwrite:
                raise OutputError(f"output file exists: {self.path} (use --overwrite to "
                                  "replace it)")
        except BaseException:
            self.release()
            raise

    @property
    def file(self) -> "h5py.File | None":
        return self._file

    @file.setter
    def file(self, f) -> None:
        self._file = f
        # what never changes in an open file, read once: each dataset's layout, which
        # datasets exist. Datasets themselves are looked up afresh for every write: closing
        # one flushes its chunk cache, which a frame cut short by a failed write relies on.
        self._layout: dict = {}
        # each dataset's rows once read or written: only this writer's appends change them
        # while the file is open (the space check of every frame reads them, ~14 datasets)
        self._rows: dict = {}

    def _length(self, name: str) -> int:
        """Rows of dataset ``name`` (read from the file once, then kept by ``_append``)."""
        n = self._rows.get(name)
        if n is None:
            n = self._rows[name] = int(self._file[name].shape[0])
        return n

    def _growth(self, name: str, new_rows: int) -> int:
        """``chunk_growth`` of dataset ``name``, its layout read once."""
        meta = self._layout.get(name)
        if meta is None:
            ds = self._file[name]
            per_row = ds.dtype.itemsize * int(np.prod(ds.shape[1:], dtype=np.int64))
            meta = self._layout[name] = (ds.chunks[0], ds.compression is not None, per_row)
        return chunk_growth_rows(self._length(name), new_rows, *meta)

    def release(self) -> None:
        """Give up the file's lock (the file stays as written)."""
        if self.lock is not None:
            self.lock.release()

    def guarded(self, fn, *args):
        """``fn(*args)`` on the open file; a failed write (disk full, file-size limit, I/O
        error) becomes one ``OutputError`` naming the step, and the file is not touched again:
        every frame flushed before stays readable, and ``--resume`` continues from the last
        checkpoint once there is space."""
        if self.broken:
            raise OutputError(self.broken)
        try:
            with held_stderr():  # HDF5's own report of a failure is replaced by one line
                return fn(*args)
        except (OSError, RuntimeError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            if getattr(exc, "errno", None) in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT) or \
                    "space" in str(exc).lower() or "too large" in str(exc).lower():
                reason = "the disk is full or the file-size limit is reached"
            self.broken = (f"cannot write {self.path} after step {self._last_step}: {reason}; "
                           f"the frames flushed before are kept (continue with "
                           f"cellsheet run --resume {self.path} once there is space; "
                           f"cellsheet recover {self.path} writes a copy other HDF5 tools "
                           "open)")
            abandon(self.file)  # HDF5's state is unknown: never flushed or closed again
            self.file = None
            err = OutputError(self.broken)
            err.abandon_process = True  # the CLI ends the process at once (cli.main)
            raise err from None

    def ensure_space(self, nbytes: int, step: int) -> None:
        """Stop cleanly, before writing, when ``nbytes`` more would not fit on the disk or
        under the file-size limit: the file is closed normally, every frame and checkpoint
        before stays intact (``cellsheet.io.space``)."""
        if self.file is None:
            return
        reason = lack_of_space(self.path, nbytes)
        if reason is None:
            return
        self.broken = (f"cannot write {self.path} at step {step}: {reason}; every frame and "
                       f"checkpoint before is kept (continue with cellsheet run --resume "
                       f"{self.path} once there is space)")
        f, self.file = self.file, None
        try:
            f.flush()
            f.close()
        except (OSError, RuntimeError):
            pass
        raise OutputError(self.broken)

    def frame_bytes(self, n: int) -> int:
        """Bytes the next frame of ``n`` cells can add to the file: the chunks it starts."""
        g = self._growth
        total = sum(g("cells/" + name, n) for name in [*CELL_FIELDS, *self.extra])
        total += sum(g("frames/" + name, 1) for name in FRAME_FIELDS)
        if self._has("events"):
            e = sum(len(event[3]) for event in self._events)
            total += sum(g("events/" + name, e) for name in EVENT_FIELDS
                         if self._has("events/" + name))
        if self._has("vertices"):
            total += g("cells/vertex_count", n)
            total += g("frames/vertex_offset", 1)
            total += g("vertices", 12 * n)  # at most ~12 vertices a cell
        return total

    def _has(self, name: str) -> bool:
        key = ("has", name)
        if key not in self._layout:
            self._layout[key] = name in self._file
        return self._layout[key]

    def _reopen(self, step: int, scene_text: str | None = None,
                after_time: float | None = None) -> None:
        """Continue an existing file: drop every frame stored after ``step`` (and every row of
        /steps after ``after_time``, default the time of ``step``); ``scene_text`` replaces
        the stored scene (a resume that runs to a new ``run.steps``)."""
        try:
            f = h5py.File(self.path, "a", libver="latest")
        except OSError:
            # A writer killed mid-run leaves the file's SWMR status flags set: it still reads,
            # but cannot be reopened for writing. Copy it (it is small next to the run) and
            # continue in the copy.
            f = self._rebuild()
        steps = f["frames/step"][:indexed_frames(f)]  # a row past the shortest: a cut frame
        k = int(np.searchsorted(steps, step, side="right"))
        rows = int(f["frames/offset"][k - 1] + f["frames/count"][k - 1]) if k else 0
        for name in FRAME_FIELDS:
            f["frames/" + name].resize(k, axis=0)
        self.extra = {name: (ds.shape[1:], ds.dtype) for name, ds in f["cells"].items()
                      if name not in CELL_FIELDS and name != "vertex_count"}
        for name in [*CELL_FIELDS, *self.extra]:
            f["cells/" + name].resize(rows, axis=0)
        if "events" not in f:  # a file written before the event log: it starts here
            _create_events(f)
        # events and accepted steps after the checkpoint are taken again: those up to its
        # time are kept (an adaptive run's checkpoint may lie between two ticks)
        end = step * float(f.attrs["dt"]) if after_time is None else float(after_time)
        if "events/time" in f:
            kept = _rows_until(f["events/time"], end)
        else:  # a file written before events had a time
            kept = int(np.searchsorted(f["events/step"][:], step, side="right"))
        for name in EVENT_FIELDS:
            if "events/" + name in f:
                f["events/" + name].resize(kept, axis=0)
        if "vertices" in f:
            v0 = 0
            if k:  # the end of frame k - 1's polygons (rows past it: frames cut or dropped)
                lo = int(f["frames/offset"][k - 1])
                v0 = int(f["frames/vertex_offset"][k - 1]) + int(
                    f["cells/vertex_count"][lo:rows].sum())
            f["frames/vertex_offset"].resize(k, axis=0)
            f["cells/vertex_count"].resize(rows, axis=0)
            f["vertices"].resize(v0, axis=0)
        if "steps" in f:
            keep = _rows_until(f["steps/time"], end)
            for name in STEP_FIELDS:
                f["steps/" + name].resize(keep, axis=0)
        if scene_text is not None:
            f.attrs["scene"] = scene_text
        f.swmr_mode = True
        self.file = f
        self._stats_written = 0
        self._last_step = int(steps[k - 1]) if k else -1

    def _rebuild(self) -> h5py.File:
        from .recover import copy_file

        tmp = self.path.with_name(self.path.name + ".resume")
        try:
            copy_file(self.path, tmp)
            os.replace(tmp, self.path)
            return h5py.File(self.path, "a", libver="latest")
        except OSError as exc:
            raise OutputError(f"cannot append to {self.path}: {exc} (its writer did not close "
                              f"it; cellsheet recover {self.path} -o COPY.h5 writes a clean "
                              "copy to continue or read)") from None

    # -- file lifecycle ----------------------------------------------------------------------
    def _open(self, sim) -> None:
        from .._version import __version__
        from ..scene import scene_to_toml

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            f = h5py.File(self.path, "w", libver="latest")
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: "
                              f"{getattr(exc, 'strerror', None) or exc}") from None
        f.attrs["scene"] = scene_to_toml(sim.scene)
        f.attrs["seed"] = sim.seed
        f.attrs["cellsheet_version"] = __version__
        f.attrs["plugins"] = json.dumps(sim.rule_versions(), sort_keys=True)
        f.attrs["dt"] = sim.dt
        f.attrs["every"] = self.every
        f.attrs["height"] = sim.boundary.height
        f.attrs["x_min"] = sim.boundary.x_min
        if sim.boundary.kind in ("periodic_box", "wound"):
            f.attrs["width"] = sim.boundary.width
        f.attrs["base_dir"] = str(Path(sim.scene.base_dir).resolve())
        frames = f.create_group("frames")
        for name, dtype in FRAME_FIELDS.items():
            frames.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(256,))
        self.compression = resolve_compression(self.compression, len(sim.tissue))
        f.attrs["compression"] = self.compression
        filters = COMPRESSION[self.compression]
        cells = f.create_group("cells")
        self.extra = output_columns(sim)
        for name, (shape, dtype) in {**CELL_FIELDS, **self.extra}.items():
            cells.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape), dtype=dtype,
                                 chunks=(CHUNK_ROWS, *shape), **filters)
        if self.store_vertices:
            cells.create_dataset("vertex_count", shape=(0,), maxshape=(None,), dtype=np.int32,
                                 chunks=(CHUNK_ROWS,), **filters)
            frames.create_dataset("vertex_offset", shape=(0,), maxshape=(None,), dtype=np.int64,
                                  chunks=(256,))
            f.create_dataset("vertices", shape=(0, 2), maxshape=(None, 2), dtype=np.float64,
                             chunks=(16384, 2), **filters)
        if sim.tolerance is not None:  # adaptive steps: one row per accepted step
            steps = f.create_group("steps")
            for name, dtype in STEP_FIELDS.items():
                steps.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                     chunks=(4096,))
        _create_events(f)
        create_checkpoint_group(f, sim)
        f.swmr_mode = True
        self.file = f
        self._stats_written = 0

    def _append(self, name: str, values) -> None:
        """Append ``values`` to dataset ``name`` (rows along axis 0) with h5py's low-level
        calls: a third of the time of the high-level resize and slice assignment (18 against
        53 µs for 1500 rows), the same bytes: values of another dtype are converted by HDF5
        on the way, as the high-level assignment has them converted (an int64 beyond an int32
        dataset's range is clamped, not wrapped as numpy would)."""
        dsid = h5py.h5d.open(self._file.id, name.encode())
        values = np.asarray(values)
        if dsid.dtype.fields is not None or dsid.dtype.kind == "O":  # none in a frame
            ds = h5py.Dataset(dsid)
            n = ds.shape[0]
            ds.resize(n + len(values), axis=0)
            ds[n:] = values
            self._rows[name] = n + len(values)
            return
        values = np.ascontiguousarray(values)
        n = self._length(name)
        self._extend(dsid, (n + len(values), *dsid.shape[1:]))
        self._put(dsid, n, values)
        self._rows[name] = n + len(values)

    def _extend(self, dsid, shape) -> None:
        """The dataset's new extent (one of a frame write's steps a fault test can stop at)."""
        dsid.set_extent(shape)

    def _put(self, dsid, row: int, values) -> None:
        """``values`` (C-ordered; HDF5 converts them to the dataset's dtype) written from
        ``row`` on."""
        if len(values):
            space = dsid.get_space()
            space.select_hyperslab((row,) + (0,) * (values.ndim - 1), values.shape)
            dsid.write(h5py.h5s.create_simple(values.shape), space, values)

    @hookimpl
    def cellsheet_observe(self, sim, tissue, geometry):
        if sim.step_index == self._last_step:
            return
        if self.file is None:
            if self.broken:
                raise OutputError(self.broken)
            self.guarded(self._open, sim)
        self.ensure_space(self.frame_bytes(len(tissue)), sim.step_index)
        self.guarded(self._write_frame, sim, tissue, geometry)

    def _write_frame(self, sim, tissue, geometry) -> None:
        """The frame's rows, events and steps, flushed; only then its row of the frame index,
        flushed again. A write that fails in the first part (another process filled the disk
        after the space check) leaves the index at the frames before, all of them on disk;
        rows past the index are ignored by every reader and cut by a resume. (Written the
        other way round, such a failure left a frame in the index whose areas, motilities
        and neighbour counts never reached the disk: zeros, read as data.)"""
        f = self.file
        rows = self._length("cells/id")
        values = {"id": tissue.ids, "parent": tissue["parent"], "position": tissue.position,
                  "velocity": tissue.velocity, "motility": tissue.motility,
                  "area": geometry.areas, "neighbours": geometry.coordination}
        values.update({name: tissue[name] for name in self.extra})
        for name, v in values.items():
            self._append("cells/" + name, v)
        self._write_events()
        vertex_rows = None
        if self.store_vertices:
            poly = geometry.polygons
            vertex_rows = self._length("vertices")
            self._append("cells/vertex_count", poly.count)
            self._append("vertices", poly.vertices)
        self._write_steps(sim)
        f.flush()  # the frame's data on disk before the index names it
        if vertex_rows is not None:
            self._append("frames/vertex_offset", [vertex_rows])
        self._append("frames/step", [sim.step_index])
        self._append("frames/time", [sim.time])
        self._append("frames/offset", [rows])
        self._append("frames/count", [len(tissue)])
        f.flush()
        self._last_step = sim.step_index

    def _write_steps(self, sim) -> None:
        """The accepted steps not yet in /steps (adaptive runs; with each frame and before
        each checkpoint, so a resume finds every step up to its checkpoint)."""
        if self.file is None or not self._has("steps"):
            return
        stats, k = sim.step_stats, self._stats_written
        for name in STEP_FIELDS:
            self._append("steps/" + name, stats[name][k:])
        self._stats_written = len(stats["time"])

    def write_pending(self, sim) -> None:
        """Write the events and accepted steps not yet in the file (before a checkpoint: a
        resume from it keeps every one up to its time)."""
        if self.file is not None:
            self.guarded(self._write_pending, sim)

    def _write_pending(self, sim) -> None:
        self._write_events()
        self._write_steps(sim)

    @hookimpl
    def cellsheet_event(self, sim, kind, ids, others):
        self._events.append((sim.step_index, sim.time, kind, ids.copy(), others.copy()))

    def _write_events(self) -> None:
        """Append the events reported since the last write to ``/events`` (not flushed)."""
        if not self._events or self.file is None:
            return
        f = self.file
        steps = np.concatenate([np.full(len(e[3]), e[0], np.int64) for e in self._events])
        times = np.concatenate([np.full(len(e[3]), e[1], np.float64) for e in self._events])
        kinds = np.concatenate([np.full(len(e[3]), e[2].encode(), "S16") for e in self._events])
        self._append("events/step", steps)
        if self._has("events/time"):  # files written before the field have none
            self._append("events/time", times)
        self._append("events/kind", kinds)
        self._append("events/id", np.concatenate([e[3] for e in self._events]))
        self._append("events/other", np.concatenate([e[4] for e in self._events]))
        self._events = []

    @hookimpl
    def cellsheet_finish(self, sim):
        try:
            if self.file is not None:
                if self.checkpointer is not None:  # a finished run can be extended
                    self.checkpointer.write(sim)
                self.guarded(self._close)
        finally:
            self.release()

    def _close(self) -> None:
        f, self.file = self.file, None
        if f is not None:
            f.flush()
            f.close()


def _rows_until(times, end: float) -> int:
    """How many rows of the increasing ``times`` lie at or before ``end`` (to round-off)."""
    return int(np.searchsorted(times[:], end * (1 + 1e-12), side="right"))


def _create_events(f: h5py.File) -> None:
    events = f.create_group("events")
    for name, dtype in EVENT_FIELDS.items():
        events.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(1024,))


@attrs.frozen
class Events:
    """The event log of a run file: one row per cell and event, in step order."""

    step: np.ndarray  # (E,) int64
    kind: np.ndarray  # (E,) str
    id: np.ndarray  # (E,) int64
    other: np.ndarray  # (E,) int64: the mother of a division, else -1
    time: np.ndarray | None = None  # (E,) float64, hr (None in files without it)

    def of(self, kind: str) -> "Events":
        k = self.kind == kind
        return Events(self.step[k], self.kind[k], self.id[k], self.other[k],
                      None if self.time is None else self.time[k])

    def __len__(self) -> int:
        return len(self.step)


@attrs.frozen
class Frame:
    """One stored frame, as arrays."""

    step: int
    time: float
    id: np.ndarray
    parent: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    motility: np.ndarray
    area: np.ndarray
    neighbours: np.ndarray
    polygons: list | None = None
    columns: dict = attrs.field(factory=dict)  # rule columns the file stores (e.g. "leader")


class RunFile:
    """Read access to a cellsheet output file: ``run.frame(k)``, ``run.times``, ``run.scene``."""

    def __init__(self, path):
        self.path = Path(path)
        check_readable(self.path)  # a truncated file would hang HDF5's SWMR reader
        try:
            self.h5 = h5py.File(self.path, "r", libver="latest", swmr=True)
        except OSError as exc:
            from .recover import left_open

            hint = f" (its writer did not close it: try cellsheet recover {self.path})" \
                if left_open(self.path) else ""
            raise OutputError(f"cannot read {self.path}: {exc}{hint}") from None
        if "frames" not in self.h5 or "cells" not in self.h5:
            raise OutputError(f"{self.path} is not a cellsheet output file")
        problem = None if live_writer(self.path) else self._index_problem()  # else mid-write
        if problem:
            self.h5.close()
            raise OutputError(f"{self.path}: its frame index is corrupt ({problem})")

    def _index_problem(self) -> str | None:
        """What makes the frame index unusable (lengths, kinds, rows beyond the cells)."""
        try:
            index = {name: self.h5["frames/" + name] for name in FRAME_FIELDS}
            rows = min(self.h5["cells/" + name].shape[0] for name in CELL_FIELDS)
        except KeyError as exc:
            return f"missing {exc}"
        lengths = index_lengths(self.h5)
        if max(lengths) - min(lengths) > 1 or index["step"].ndim != 1:  # one: a cut frame
            return "frames/step, time, offset and count differ in length"
        for name in ("step", "offset", "count"):
            if index[name].dtype.kind not in "iu":
                return f"frames/{name} holds {index[name].dtype}, not integers"
        n = min(lengths)
        offset, count = index["offset"][:n], index["count"][:n]
        bad = (count < 0) | (offset < 0) | (offset + count > rows)
        if bad.any():
            k = int(bad.argmax())
            return (f"frame {k} claims cell rows {int(offset[k])} to "
                    f"{int(offset[k]) + int(count[k])}, the file holds {rows}")
        return None

    @property
    def scene(self) -> str:
        scene = self.h5.attrs.get("scene")
        if not isinstance(scene, str):
            raise OutputError(f"{self.path} has no stored scene" if scene is None else
                              f"{self.path}: its stored scene is {type(scene).__name__}, "
                              "not text")
        return scene

    @property
    def seed(self) -> int:
        try:
            return int(self.h5.attrs["seed"])
        except (KeyError, TypeError, ValueError) as exc:
            raise OutputError(f"{self.path}: no usable stored seed ({exc})") from None

    @property
    def steps(self) -> np.ndarray:
        return self.h5["frames/step"][:len(self)]

    @property
    def times(self) -> np.ndarray:
        return self.h5["frames/time"][:len(self)]

    def __len__(self) -> int:
        """The frames the index lists whole (``frame_index``)."""
        return indexed_frames(self.h5)

    def frame(self, k: int) -> Frame:
        n = len(self)
        if not -n <= k < n:
            raise IndexError(f"frame {k} out of range ({n} frames)")
        k %= n
        lo = int(self.h5["frames/offset"][k])
        hi = lo + int(self.h5["frames/count"][k])
        get = {name: self.h5["cells/" + name][lo:hi] for name in CELL_FIELDS}
        columns = {name: self.h5["cells/" + name][lo:hi] for name in self.columns}
        polygons = None
        if "vertices" in self.h5:
            counts = self.h5["cells/vertex_count"][lo:hi]
            v0 = int(self.h5["frames/vertex_offset"][k])
            verts = self.h5["vertices"][v0: v0 + int(counts.sum())]
            polygons = np.split(verts, np.cumsum(counts)[:-1])
        return Frame(step=int(self.h5["frames/step"][k]), time=float(self.h5["frames/time"][k]),
                     polygons=polygons, columns=columns, **get)

    @property
    def columns(self) -> tuple[str, ...]:
        """Rule columns stored in every frame (``/cells/NAME`` beyond the core fields)."""
        return tuple(n for n in self.h5["cells"] if n not in CELL_FIELDS and n != "vertex_count")

    @property
    def events(self) -> Events:
        """The event log (empty for a file written before it existed)."""
        if "events" not in self.h5:
            z = np.zeros(0, np.int64)
            return Events(z, np.zeros(0, str), z, z)
        e = self.h5["events"]
        # up to the last frame: a frame cut short (or a checkpoint between two frames) may
        # have written the events of steps no frame of the file holds yet
        n = len(self)
        last = int(self.h5["frames/step"][n - 1]) if n else -1
        step = e["step"][:]
        keep = int(np.searchsorted(step, last, side="right"))
        return Events(step[:keep], e["kind"][:keep].astype(str), e["id"][:keep],
                      e["other"][:keep], e["time"][:keep] if "time" in e else None)

    def close(self) -> None:
        self.h5.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_run(path) -> RunFile:
    return RunFile(path)
