"""Reading a run file out of cellsheet: ``cellsheet export`` (VTK round trip through meshio,
CSV, Parquet), the per-cell data frames of ``cellsheet.analysis``, ``cellsheet movie`` (GIF
without ffmpeg, MP4 with it), the ``RunViewer`` driven under Agg, and ``cellsheet recover`` of
a file left open by a SIGKILLed writer."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from xml.etree import ElementTree as ET

import h5py
import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import cellsheet  # noqa: E402
from cellsheet.analysis import open_frames, polygon_areas  # noqa: E402
from cellsheet.cli import main  # noqa: E402
from cellsheet.errors import SceneError  # noqa: E402
from cellsheet.export import export_run, parse_frames  # noqa: E402
from cellsheet.optional import MissingDependency  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "examples" / "hexanematic.toml"
# divisions early (as tests/test_checkpoint.py), so ids and tissue order change between frames
SMALL = ["initial.columns=8", "initial.rows=8", "output.every=10", "output.checkpoint_every=10",
         "rules.area_gate.R_d=3.0", "rules.division_timer.initial_max=0.5",
         "rules.division_timer.mean_cycle=0.5", "output.figure=false"]


@pytest.fixture(scope="module")
def run_file(tmp_path_factory) -> Path:
    from cellsheet.runner import prepare_run

    path = tmp_path_factory.mktemp("export") / "small.h5"
    scene = cellsheet.load_scene(SCENE, SMALL + ["run.steps=30"])
    prepare_run(scene, output=path).execute(figure=False)
    return path


def stored(path: Path, k: int) -> dict:
    """Frame k of the file as plain h5py reads it: id -> row arrays."""
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        lo, n = int(f["frames/offset"][k]), int(f["frames/count"][k])
        return {name: f["cells/" + name][lo:lo + n] for name in
                ("id", "position", "area", "velocity", "motility", "neighbours")} | \
            {"time": float(f["frames/time"][k]), "step": int(f["frames/step"][k])}


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


# -- --frames -------------------------------------------------------------------------------
def test_frame_specs():
    assert parse_frames(None, 5) == [0, 1, 2, 3, 4]
    assert parse_frames("-1", 5) == [4]
    assert parse_frames("0,2,4", 5) == [0, 2, 4]
    assert parse_frames("1:3", 5) == [1, 2]
    assert parse_frames("::2", 5) == [0, 2, 4]
    assert parse_frames("-2:", 5) == [3, 4]
    assert parse_frames("0, 0:2, -1", 5) == [0, 1, 4]  # repeats once, in order
    for bad, why in [("5", "beyond"), ("-6", "beyond"), ("a", "not a frame index"),
                     ("1:x", "not a frame index"), ("::0", "step"), ("3:1", "no frame"),
                     ("", "empty"), ("1.5", "not a frame index")]:
        with pytest.raises(SceneError, match=why):
            parse_frames(bad, 5)


def test_a_bad_frame_spec_is_one_line(run_file, tmp_path, capsys):
    assert main(["export", str(run_file), "--to", "csv", "--frames", "0:z",
                 "-o", str(tmp_path)]) == 2
    assert "--frames 0:z" in one_line(capsys)
    assert not list(tmp_path.iterdir())


# -- VTK ----------------------------------------------------------------------------------
def test_vtk_round_trip(run_file, tmp_path, capsys):
    meshio = pytest.importorskip("meshio")
    out = tmp_path / "vtk"
    assert main(["export", str(run_file), "--to", "vtk", "--frames", "0,-1", "-o",
                 str(out)]) == 0
    assert capsys.readouterr().out.count(".vtu") == 2
    series = ET.parse(out / "small.pvd").getroot()
    assert series.get("type") == "Collection"
    entries = [(float(d.get("timestep")), d.get("file")) for d in series.iter("DataSet")]
    with open_frames(run_file) as run:
        n = len(run)
        assert [t for t, _ in entries] == [run.times[0], run.times[-1]]
        hexatic = {k: dict(zip(run.frame(k).ids, run.frame(k).hexatic)) for k in (0, n - 1)}
    for (t, name), k in zip(entries, (0, n - 1)):
        mesh = meshio.read(out / name)
        ref = stored(run_file, k)
        assert ref["time"] == t
        row = {int(i): j for j, i in enumerate(ref["id"])}
        ids = np.concatenate(mesh.cell_data["id"])
        assert sorted(ids.tolist()) == sorted(ref["id"].tolist())
        # every cell's polygon as read back: its shoelace area is the stored Voronoi area
        polys = [mesh.points[c, :2] for block in mesh.cells for c in block.data]
        assert len(polys) == len(ids)
        rows = [row[int(i)] for i in ids]
        np.testing.assert_allclose(polygon_areas(polys), ref["area"][rows], rtol=1e-9)
        np.testing.assert_allclose(np.concatenate(mesh.cell_data["area"]), ref["area"][rows])
        v = np.concatenate(mesh.cell_data["velocity"])
        np.testing.assert_array_equal(v[:, :2], ref["velocity"][rows])
        assert np.all(v[:, 2] == 0)
        s = np.concatenate(mesh.cell_data["defect_charge"])
        np.testing.assert_array_equal(s, 6 - ref["neighbours"][rows])
        g = np.concatenate(mesh.cell_data["hexatic"])
        np.testing.assert_allclose(g, [hexatic[k][i] for i in ids])


# -- tables -------------------------------------------------------------------------------
def test_csv_has_one_row_per_cell_and_frame(run_file, tmp_path):
    pd = pytest.importorskip("pandas")
    (path,) = export_run(run_file, "csv", tmp_path, frames="1:")
    table = pd.read_csv(path)
    with open_frames(run_file) as run:
        n = len(run)
        assert list(table.columns) == list(cellsheet.analysis.COLUMNS)
        assert sorted(table["step"].unique()) == sorted(run.steps[1:])
    for k in range(1, n):
        ref = stored(run_file, k)
        part = table[table["step"] == ref["step"]]
        assert part["id"].tolist() == ref["id"].tolist()
        np.testing.assert_allclose(part["area"], ref["area"], rtol=1e-15)
        np.testing.assert_allclose(part["vx"], ref["velocity"][:, 0], rtol=1e-15)
        np.testing.assert_array_equal(part["defect_charge"], 6 - ref["neighbours"])


def test_parquet_and_data_frames(run_file, tmp_path):
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    (path,) = export_run(run_file, "parquet", tmp_path)
    table = pd.read_parquet(path)
    with open_frames(run_file) as run:
        whole = run.to_dataframe()
        pd.testing.assert_frame_equal(table, whole)
        last = run.frame(-1).to_dataframe()
        ref = stored(run_file, -1)
        assert len(last) == len(ref["id"]) and last["id"].tolist() == ref["id"].tolist()
        np.testing.assert_allclose(last["hexatic"], run.frame(-1).hexatic)
        np.testing.assert_allclose(last["speed"], np.hypot(*ref["velocity"].T))
        assert len(whole) == sum(len(run.frame(k)) for k in range(len(run)))
    # the same from what the figures read (RunData)
    from cellsheet.analysis import load_run

    rd = load_run(run_file, times=(), map_times=(), with_maps=False)
    pd.testing.assert_frame_equal(rd.frame(-1).to_dataframe(), last)
    assert len(rd.to_dataframe([0, 1])) == len(whole[whole["step"] <= whole["step"].unique()[1]])


def test_a_missing_optional_dependency_names_the_extra(run_file, tmp_path, monkeypatch,
                                                       capsys):
    monkeypatch.setitem(sys.modules, "meshio", None)  # import meshio now fails
    with pytest.raises(MissingDependency, match=r"cellsheet\[export\]"):
        export_run(run_file, "vtk", tmp_path)
    assert main(["export", str(run_file), "--to", "vtk", "-o", str(tmp_path)]) == 1
    line = one_line(capsys)
    assert "meshio" in line and "pip install 'cellsheet[export]'" in line
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    assert main(["export", str(run_file), "--to", "parquet", "-o", str(tmp_path)]) == 1
    assert "pyarrow" in one_line(capsys)


# -- movie --------------------------------------------------------------------------------
def test_movie_without_ffmpeg_is_a_gif(run_file, tmp_path, monkeypatch, capsys):
    from PIL import Image

    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path", "no-such-ffmpeg-here")
    asked = tmp_path / "m.mp4"
    assert main(["movie", str(run_file), "--color", "defects", "--fps", "4", "--frames", "0:3",
                 "-o", str(asked)]) == 0
    cap = capsys.readouterr()
    gif = tmp_path / "m.gif"
    assert "GIF" in cap.out and str(gif) in cap.out
    assert "ffmpeg is not on PATH" in cap.err and str(asked) in cap.err
    assert not asked.exists()
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == 3
        im.seek(2)
        assert np.asarray(im.convert("RGB")).std() > 5  # not blank
        assert im.info["duration"] == 250  # 4 fps


def test_movie_suffix_and_colour_are_checked(run_file, tmp_path, capsys):
    assert main(["movie", str(run_file), "-o", str(tmp_path / "m.avi")]) == 2
    assert ".mp4 or .gif" in one_line(capsys)
    with pytest.raises(SystemExit):
        main(["movie", str(run_file), "--color", "pressure"])


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not on PATH")
def test_movie_with_ffmpeg_is_an_mp4(run_file, tmp_path, capsys):
    out = tmp_path / "m.mp4"
    assert main(["movie", str(run_file), "--frames", "0:3", "--fps", "5", "-o", str(out)]) == 0
    assert "MP4" in capsys.readouterr().out
    probe = subprocess.run(["ffmpeg", "-v", "error", "-i", str(out), "-map", "0:v:0", "-c",
                            "copy", "-f", "null", "-"], capture_output=True, text=True)
    assert probe.returncode == 0, probe.stderr
    frames = subprocess.run(["ffmpeg", "-i", str(out), "-map", "0:v:0", "-f", "null", "-"],
                            capture_output=True, text=True).stderr
    assert "frame=    3" in frames or "frame=3" in frames.replace(" ", "")


# -- viewer -------------------------------------------------------------------------------
def test_the_viewer_follows_slider_radio_and_mouse(run_file):
    from matplotlib.backend_bases import MouseEvent

    from cellsheet.viewer import RunViewer

    with open_frames(run_file) as run:
        v = RunViewer(run, figsize=(6.0, 3.5))
        v.fig.canvas.draw_idle = lambda *a, **k: None  # under Agg each would be a full draw
        assert v.frame_index == 0 and v.colour == "area"
        v.slider.set_val(2)  # the widget, as a drag would move it
        assert v.frame_index == 2 and f"step {run.steps[2]}" in v.ax.get_title()
        v.radio.set_active(list(cellsheet.movie.COLOURINGS).index("hexatic"))
        assert v.colour == "hexatic" and v._pc.get_clim() == (0.0, 1.0)
        np.testing.assert_allclose(v.values, run.frame(2).hexatic)
        v.set_frame(-1)
        assert v.frame_index == len(run) - 1 and v.slider.val == len(run) - 1
        v.set_colour("defects")
        assert v.radio.value_selected == "defects"

        f = run.frame(-1)
        ref = stored(run_file, -1)
        for row in (3, len(f) // 2):
            x, y = f.centroids[row]
            text = v.hover(x, y)
            cid = int(f.ids[row])
            assert text.startswith(f"cell {cid},")
            assert f"area {ref['area'][list(ref['id']).index(cid)]:.3g} µm²" in text
            poly = f.polygon_list()[row]  # outlined
            np.testing.assert_array_equal(v._mark.get_xydata(), np.vstack([poly, poly[:1]]))
        # the mouse, through the canvas' event
        v.fig.canvas.draw()
        row = len(f) - 1
        px, py = v.ax.transData.transform(f.centroids[row])
        v.fig.canvas.callbacks.process("motion_notify_event",
                                       MouseEvent("motion_notify_event", v.fig.canvas, px, py))
        assert v.text.get_text().startswith(f"cell {int(f.ids[row])},")
        # outside the tissue nothing changes; the selected cell is followed across frames
        assert v.hover(f.position[:, 0].max() + 50.0, 1.0) == v.text.get_text()
        v.set_frame(0)
        first = run.frame(0)
        if int(f.ids[row]) in first.ids:
            assert v.info.startswith(f"cell {int(f.ids[row])},")
        else:
            assert v.info == f"cell {int(f.ids[row])} is not in this frame"


def test_view_without_a_display_says_so(run_file, killed, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for path in (run_file, killed):  # a killed run's file too: that line alone
        assert main(["view", str(path)]) == 1
        line = one_line(capsys)
        assert "display" in line and f"cellsheet movie {path}" in line


# -- recover ------------------------------------------------------------------------------
KILLED_RUN = textwrap.dedent("""
    import os, signal, sys
    import cellsheet
    from cellsheet.runner import prepare_run

    class Kill(cellsheet.Rule):
        name = "kill_at"

        @cellsheet.hookimpl
        def cellsheet_observe(self, sim):
            if sim.step_index == 25:
                os.kill(os.getpid(), signal.SIGKILL)

    scene = cellsheet.load_scene(sys.argv[1], sys.argv[3:])
    prepare_run(scene, output=sys.argv[2], observers=[Kill()]).execute(figure=False)
""")


@pytest.fixture(scope="module")
def killed(tmp_path_factory) -> Path:
    """A run SIGKILLed at step 25: frames 0, 10, 20 flushed, the file never closed."""
    path = tmp_path_factory.mktemp("killed") / "killed.h5"
    proc = subprocess.run([sys.executable, "-c", KILLED_RUN, str(SCENE), str(path), *SMALL,
                           "run.steps=40"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == -9, proc.stderr
    return path


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_recover_makes_a_killed_file_readable_everywhere(killed, tmp_path, capsys):
    from cellsheet.io.recover import left_open

    before = digest(killed)
    with pytest.raises(OSError, match="already open for write"):
        h5py.File(killed, "r")
    assert left_open(killed)
    clean = tmp_path / "clean.h5"
    assert main(["recover", str(killed), "-o", str(clean)]) == 0
    assert str(clean) in capsys.readouterr().out
    assert digest(killed) == before  # never modified
    assert not left_open(clean)
    with h5py.File(killed, "r", libver="latest", swmr=True) as a, h5py.File(clean, "r") as b:
        assert a["frames/step"][:].tolist() == [0, 10, 20]
        assert dict(a.attrs).keys() == dict(b.attrs).keys()
        assert all(np.array_equal(a.attrs[k], b.attrs[k]) for k in a.attrs)
        names = []
        a.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        assert "cells/position" in names and "checkpoint/current" in names
        for name in names:
            np.testing.assert_array_equal(a[name][()], b[name][()], err_msg=name)
    with cellsheet.io.open_run(clean) as r:  # and cellsheet still reads it
        np.testing.assert_array_equal(r.frame(-1).position, stored(killed, -1)["position"])
    # the default name beside it; an existing copy or the original itself are refused
    assert main(["recover", str(killed)]) == 0
    assert (killed.parent / "killed.recovered.h5").is_file()
    assert main(["recover", str(killed)]) == 4
    assert "exists" in one_line(capsys)
    assert main(["recover", str(killed), "-o", str(killed)]) == 4
    assert "onto itself" in one_line(capsys)
    assert digest(killed) == before


def test_reading_a_killed_file_points_to_recover(killed, tmp_path, capsys):
    assert main(["export", str(killed), "--to", "csv", "-o", str(tmp_path), "-q"]) == 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"cellsheet recover {killed}" in err
    clean = tmp_path / "clean.h5"
    assert main(["recover", str(killed), "-o", str(clean)]) == 0
    capsys.readouterr()
    assert main(["export", str(clean), "--to", "csv", "-o", str(tmp_path / "c"), "-q"]) == 0
    assert capsys.readouterr().err == ""
    assert (tmp_path / "c" / "clean.csv").read_text() == (tmp_path / "killed.csv").read_text()
