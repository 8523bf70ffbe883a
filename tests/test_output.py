"""The HDF5 output contract: datasets, shapes, dtypes, attributes, which frames are stored, the
self-consistency of stored geometry, and reading while the run is going (SWMR)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import attrs
import h5py
import numpy as np
import pytest

import cellsheet
from cellsheet import Boundary, FrameWriter, Geometry, OutputError, Rule, hookimpl
from cellsheet.scene import scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "examples" / "hexanematic.toml"
# small, and with easy division so frames have different cell counts
SMALL = ["initial.columns=8", "initial.rows=8", "rules.area_gate.R_d=1.0",
         "rules.division_timer.initial_max=0.1", "rules.shape_gate.R0=0.5"]

FRAME_DATASETS = {"frames/step": "i", "frames/time": "f", "frames/offset": "i",
                  "frames/count": "i"}
CELL_DATASETS = {"cells/id": ((), "i"), "cells/position": ((2,), "f"),
                 "cells/velocity": ((2,), "f"), "cells/motility": ((2,), "f"),
                 "cells/area": ((), "f"), "cells/neighbours": ((), "i")}


def run_with_writer(path: Path, overrides, steps: int, every: int, observers=()):
    scene = cellsheet.load_scene(REFERENCE, [*SMALL, f"output.every={every}", *overrides])
    writer = FrameWriter(path, scene.output.every)
    with cellsheet.Simulation(scene, observers=[writer, *observers]) as sim:
        sim.run(steps)
    return scene, sim


def boundary_from_scene(scene) -> Boundary:
    """The strip of a hexagonal scene, rebuilt from the scene values alone."""
    ini = scene.initial
    spacing = np.sqrt(2.0 * ini.mean_area / np.sqrt(3.0))
    height = scene.domain.height or ini.rows * spacing
    return Boundary.from_scene(scene, height)


@pytest.fixture(scope="module")
def run25(tmp_path_factory):
    """25 steps, a frame every 10: frames at 0, 10, 20 and the last step 25."""
    path = tmp_path_factory.mktemp("out") / "run.h5"
    scene, sim = run_with_writer(path, ["run.seed=3"], steps=25, every=10)
    return path, scene, sim


@pytest.fixture()
def h5(run25):
    with h5py.File(run25[0], "r") as f:
        yield f


def test_datasets_shapes_and_dtypes(h5):
    n_frames = h5["frames/step"].shape[0]
    for name, kind in FRAME_DATASETS.items():
        ds = h5[name]
        assert ds.shape == (n_frames,), name
        assert ds.dtype.kind == kind, (name, ds.dtype)
    rows = int(h5["frames/count"][:].sum())
    for name, (trailing, kind) in CELL_DATASETS.items():
        ds = h5[name]
        assert ds.shape == (rows, *trailing), name
        assert ds.dtype.kind == kind, (name, ds.dtype)
        if kind == "f":
            assert ds.dtype == np.float64, name
    assert h5["frames/step"].dtype == np.int64 and h5["cells/id"].dtype == np.int64


def test_frames_at_zero_every_and_last_once(h5, run25):
    _, scene, sim = run25
    steps = h5["frames/step"][:]
    assert list(steps) == [0, 10, 20, 25]
    assert np.allclose(h5["frames/time"][:], steps * scene.run.dt, rtol=0, atol=1e-12)
    assert h5["frames/count"][-1] == len(sim.tissue)


def test_last_step_on_the_cadence_is_stored_once(tmp_path):
    path = tmp_path / "run.h5"
    run_with_writer(path, [], steps=20, every=10)
    with h5py.File(path, "r") as f:
        assert list(f["frames/step"][:]) == [0, 10, 20]


def test_offsets_and_counts_are_consistent(h5, run25):
    offset, count = h5["frames/offset"][:], h5["frames/count"][:]
    assert offset[0] == 0
    assert np.array_equal(offset[1:], offset[:-1] + count[:-1])
    assert offset[-1] + count[-1] == h5["cells/id"].shape[0]
    assert count[0] == 64 and count[-1] > count[0]  # the sheet grew: frames are ragged
    ids = h5["cells/id"][:]
    for k in range(len(offset)):
        frame_ids = ids[offset[k]: offset[k] + count[k]]
        assert len(np.unique(frame_ids)) == len(frame_ids)
    assert np.array_equal(ids[: count[0]], np.arange(64))


def test_last_frame_is_the_final_state(h5, run25):
    _, _, sim = run25
    lo = int(h5["frames/offset"][-1])
    t = sim.tissue
    sl = slice(lo, lo + len(t))
    assert np.array_equal(h5["cells/id"][sl], t.ids)
    assert np.array_equal(h5["cells/position"][sl], t.position)
    assert np.array_equal(h5["cells/velocity"][sl], t.velocity)
    assert np.array_equal(h5["cells/motility"][sl], t.motility)


def test_attributes(h5, run25):
    path, scene, sim = run25
    assert int(h5.attrs["seed"]) == 3 == sim.seed
    assert h5.attrs["cellsheet_version"] == cellsheet.__version__
    plugins = json.loads(h5.attrs["plugins"])
    assert set(scene.rules) <= set(plugins)


def test_scene_attribute_loads_back_into_an_equal_scene(h5, run25, tmp_path):
    _, scene, _ = run25
    text = h5.attrs["scene"]
    assert isinstance(text, str)
    data = tomllib.loads(text)
    again = scene_from_dict(data)
    assert attrs.evolve(again, source=scene.source, base_dir=scene.base_dir) == scene
    # and through a file, as a user would re-run it
    (tmp_path / "again.toml").write_text(text)
    from_file = cellsheet.load_scene(tmp_path / "again.toml")
    assert attrs.evolve(from_file, source=scene.source, base_dir=scene.base_dir) == scene
    assert from_file.run.seed == 3 and from_file.params("area_gate").R_d == 1.0


def test_stored_geometry_is_self_consistent(h5, run25):
    _, scene, _ = run25
    boundary = boundary_from_scene(scene)
    assert boundary.height == pytest.approx(float(h5.attrs["height"]), abs=1e-12)
    for k in range(h5["frames/step"].shape[0]):
        lo = int(h5["frames/offset"][k])
        hi = lo + int(h5["frames/count"][k])
        geo = Geometry(h5["cells/position"][lo:hi], boundary)
        np.testing.assert_allclose(geo.areas, h5["cells/area"][lo:hi], rtol=0, atol=1e-9)
        assert np.array_equal(geo.coordination, h5["cells/neighbours"][lo:hi])
        # the Voronoi areas tile the sheet: sum > 0, every cell has neighbours
        assert (h5["cells/area"][lo:hi] > 0).all()
        assert (h5["cells/neighbours"][lo:hi] >= 3).all()


def test_open_run_reader(run25):
    path, _, sim = run25
    with cellsheet.open_run(path) as run:
        assert len(run) == 4
        assert list(run.steps) == [0, 10, 20, 25]
        last = run.frame(-1)
        assert last.step == 25 and np.array_equal(last.id, sim.tissue.ids)
        assert tomllib.loads(run.scene)["run"]["seed"] == 3
        with pytest.raises(IndexError):
            run.frame(4)


def test_writer_refuses_an_existing_file(tmp_path):
    path = tmp_path / "x.h5"
    path.write_bytes(b"keep")
    with pytest.raises(OutputError, match="exists"):
        FrameWriter(path, 10)
    assert path.read_bytes() == b"keep"
    FrameWriter(path, 10, overwrite=True)  # allowed; nothing is written until the first frame
    assert path.read_bytes() == b"keep"


# -- SWMR: the file is readable while the run goes on ----------------------------------------
READER = textwrap.dedent("""
    import json, sys, h5py
    with h5py.File(sys.argv[1], "r", libver="latest", swmr=True) as f:
        steps = f["frames/step"][:].tolist()
        rows = int(f["frames/offset"][-1] + f["frames/count"][-1])
        pos = f["cells/position"][:rows]
        print(json.dumps({"steps": steps, "rows": rows, "position_rows": len(pos)}))
    """)


class Peeker(Rule):
    """An observer that reads the output file through its own h5py handle every step, and once
    (at ``at_step``) from a separate process."""

    name = "peeker"

    def __init__(self, path: Path, at_step: int):
        super().__init__()
        self.path, self.at_step = path, at_step
        self.seen: list[tuple[int, list[int], int]] = []
        self.other_process = None

    @hookimpl
    def cellsheet_observe(self, sim):
        if not self.path.exists():
            return
        with h5py.File(self.path, "r", libver="latest", swmr=True) as f:
            steps = f["frames/step"][:].tolist()
            lo, n = f["frames/offset"][:], f["frames/count"][:]
            ids = f["cells/id"][: int(lo[-1] + n[-1])] if len(n) else np.empty(0)
            self.seen.append((sim.step_index, steps, len(ids)))
        if sim.step_index == self.at_step:
            r = subprocess.run([sys.executable, "-c", READER, str(self.path)],
                               capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, r.stderr
            self.other_process = (sim.step_index, json.loads(r.stdout))


@pytest.mark.subprocess
def test_frames_are_flushed_and_readable_mid_run(tmp_path):
    path = tmp_path / "live.h5"
    peeker = Peeker(path, at_step=12)
    run_with_writer(path, [], steps=16, every=5, observers=[peeker])
    assert peeker.seen, "the observer never saw the file"
    stored_by_now = {0: [0], 5: [0, 5], 10: [0, 5, 10], 15: [0, 5, 10, 15]}
    for step, steps, rows in peeker.seen:
        # whatever the order of the two observers at a step, every frame written at an
        # earlier step is visible through the separate handle
        earlier = [s for s in stored_by_now.get(5 * (step // 5), []) if s < step]
        assert steps[: len(earlier)] == earlier, (step, steps)
        assert set(steps) <= set(stored_by_now[5 * (step // 5)])
        assert rows > 0
    step, seen = peeker.other_process
    assert step == 12 and seen["steps"] == [0, 5, 10]
    assert seen["position_rows"] == seen["rows"]
    with h5py.File(path, "r") as f:
        assert list(f["frames/step"][:]) == [0, 5, 10, 15, 16]


@pytest.mark.parametrize("dtype, values", [
    ("i4", np.array([2**31 + 5, -2**40, 7], dtype=np.int64)),  # clamped by HDF5, not wrapped
    ("i4", np.array([np.inf, 1e20, -3.7])),
    ("u1", np.array([-1 / 256, 300.0, 2.0])),
    ("?", np.array([2, 0, 1], dtype=np.int64)),
    ("f8", [1, 2, 3]),
    ("i8", np.array([1, 2, 3], dtype=np.int32)),
    ("S16", np.array([b"ab", b"c"], dtype="S16")),
    ("f8", np.zeros(0)),
])
def test_a_frame_append_stores_what_h5pys_assignment_stored(tmp_path, dtype, values):
    """The writer's low-level appends store the bytes h5py's resize and slice assignment
    stored, conversions to another dtype included (HDF5 converts in both)."""
    writer = FrameWriter.__new__(FrameWriter)
    with h5py.File(tmp_path / "a.h5", "w") as f:
        old = f.create_dataset("old", shape=(0,), maxshape=(None,), dtype=dtype)
        f.create_dataset("new", shape=(0,), maxshape=(None,), dtype=dtype)
        writer.file = f
        for _ in range(2):  # a second append lands after the first
            n = old.shape[0]
            old.resize(n + len(values), axis=0)
            old[n:] = values
            writer._append("new", values)
        assert writer._length("new") == old.shape[0] == f["new"].shape[0]
        assert f["new"][()].tobytes() == old[()].tobytes()
        assert f["new"].dtype == old.dtype
