"""Nothing computed is lost: flushed frames survive SIGKILL, checkpoints resume bit-identically."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import cellsheet
from cellsheet.errors import Interrupted, OutputError
from cellsheet.io import FrameWriter
from cellsheet.io.checkpoint import Checkpointer
from cellsheet.runner import resume

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "examples" / "hexanematic.toml"
SMALL = ["initial.columns=10", "initial.rows=10", "output.every=10", "output.checkpoint_every=25",
         "rules.area_gate.R_d=3.0", "rules.division_timer.initial_max=0.5",
         "rules.division_timer.mean_cycle=0.5"]
DATASETS = ["frames/step", "frames/time", "frames/offset", "frames/count", "cells/id",
            "cells/parent", "cells/position", "cells/velocity", "cells/motility", "cells/area",
            "cells/neighbours"]


def run_to(path: Path, steps: int, stop_at: int | None = None) -> cellsheet.Simulation:
    scene = cellsheet.load_scene(SCENE, SMALL + [f"run.steps={steps}"])
    writer = FrameWriter(path, scene.output.every, overwrite=True)
    ck = Checkpointer(writer, scene.output.checkpoint_every)

    class StopAt(cellsheet.Rule):
        name = "stop_at"

        @cellsheet.hookimpl
        def cellsheet_observe(self, sim):
            if stop_at is not None and sim.step_index == stop_at:
                sim.stop_requested = "SIGTERM"

    sim = cellsheet.Simulation(scene, observers=[writer, ck, StopAt()])
    with sim:
        try:
            sim.run()
        except Interrupted:
            ck.write(sim)
    return sim


def assert_same_file(a: Path, b: Path) -> None:
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        for name in DATASETS:
            assert fa[name].shape == fb[name].shape, name
            assert np.array_equal(fa[name][:], fb[name][:]), name


def test_resume_is_bit_identical(tmp_path):
    full, cut = tmp_path / "full.h5", tmp_path / "cut.h5"
    ref = run_to(full, 120)
    stopped = run_to(cut, 120, stop_at=63)
    assert stopped.step_index == 63
    assert len(ref.tissue) > 100, "the test needs divisions to be meaningful"
    sim, writer = resume(cut)
    assert sim.step_index == 63
    with sim:
        sim.run(sim.scene.run.steps - sim.step_index)
    assert_same_file(full, cut)
    assert np.array_equal(sim.rng.bit_generator.state["state"]["state"],
                          ref.rng.bit_generator.state["state"]["state"])


def test_resume_from_an_older_checkpoint_drops_later_frames(tmp_path):
    """Killed between checkpoints: frames after the checkpoint are dropped and recomputed."""
    full, cut = tmp_path / "full.h5", tmp_path / "cut.h5"
    run_to(full, 120)
    scene = cellsheet.load_scene(SCENE, SMALL + ["run.steps=70"])
    writer = FrameWriter(cut, scene.output.every)
    sim = cellsheet.Simulation(scene, observers=[writer, Checkpointer(writer, 25)])
    sim.run()  # frames to step 70, checkpoint at 50; then "crash": no finish, no final checkpoint
    writer.file.close()
    writer.release()  # what the end of the process does to its lock
    with h5py.File(cut, "r") as f:
        assert list(f["frames/step"][:]) == [0, 10, 20, 30, 40, 50, 60, 70]
    sim, _ = resume(cut, steps=120)
    assert sim.step_index == 50
    with sim:
        sim.run(120 - sim.step_index)
    assert_same_file(full, cut)


def test_a_finished_run_can_be_extended(tmp_path):
    full, short = tmp_path / "full.h5", tmp_path / "short.h5"
    run_to(full, 120)
    run_to(short, 70)
    sim, _ = resume(short, steps=120)
    assert sim.step_index == 70
    with sim:
        sim.run(120 - sim.step_index)
    assert_same_file(full, short)


def test_resume_needs_a_checkpoint(tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        resume(tmp_path / "none.h5")
    plain = tmp_path / "plain.h5"
    h5py.File(plain, "w").close()
    with pytest.raises(OutputError):
        resume(plain)


def _cli(*args):
    return [sys.executable, "-m", "cellsheet.cli", "run", *args]


def _wait_for_frames(path: Path, n: int, proc, timeout: float = 60.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        assert proc.poll() is None, "the run ended before it could be killed"
        if path.exists():
            try:
                with h5py.File(path, "r", libver="latest", swmr=True) as f:
                    if f["frames/step"].shape[0] >= n:
                        return
            except (OSError, KeyError):
                pass
        time.sleep(0.1)
    raise AssertionError("no frames appeared")


def _flushed_frames(path: Path, at_least: int) -> int:
    """Every flushed frame of a stopped run is there (at least ``at_least``) and finite;
    returns the step of the last one."""
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        n = f["frames/step"].shape[0]
        assert n >= at_least
        last = int(f["frames/offset"][n - 1] + f["frames/count"][n - 1])
        assert f["cells/position"].shape[0] >= last
        assert np.isfinite(f["cells/position"][:last]).all()
        return int(f["frames/step"][n - 1])


@pytest.mark.slow  # ≈ 75 s each; the default suite has the short SIGTERM test below and the
# SIGKILLs of tests/test_checkpoint_kills.py
@pytest.mark.subprocess
@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM"])
def test_killed_run_keeps_its_frames_and_resumes(tmp_path, how):
    sets = [a for s in SMALL for a in ("--set", s)]
    full, cut = tmp_path / "full.h5", tmp_path / "cut.h5"
    steps = "2000"  # long enough that the kill lands mid-run even on a loaded machine
    subprocess.run(_cli(str(SCENE), *sets, "--steps", steps, "-o", str(full), "-q",
                        "--no-figure"), check=True, timeout=300)
    proc = subprocess.Popen(_cli(str(SCENE), *sets, "--steps", steps, "-o", str(cut), "-q",
                                 "--no-figure"), stderr=subprocess.PIPE, text=True)
    _wait_for_frames(cut, 8, proc)
    proc.send_signal(getattr(signal, how))
    _, err = proc.communicate(timeout=60)
    if how == "SIGKILL":
        assert proc.returncode == -signal.SIGKILL
    else:
        assert proc.returncode == 130
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "--resume" in lines[0] and "Traceback" not in err
    _flushed_frames(cut, 8)
    subprocess.run(_cli("--resume", str(cut), "-q", "--no-figure"), check=True, timeout=300)
    assert_same_file(full, cut)


@pytest.mark.subprocess
def test_sigterm_is_one_line_and_the_run_resumes(tmp_path):
    """The short form of the SIGTERM case above: the run is stopped early, the resume goes a
    few checkpoints further (``--steps``) and is compared with an uninterrupted run that long."""
    sets = [a for s in SMALL for a in ("--set", s)]
    full, cut = tmp_path / "full.h5", tmp_path / "cut.h5"
    proc = subprocess.Popen(_cli(str(SCENE), *sets, "--steps", "2000", "-o", str(cut), "-q",
                                 "--no-figure"), stderr=subprocess.PIPE, text=True)
    _wait_for_frames(cut, 3, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--resume" in lines[0] and "Traceback" not in err
    steps = str(_flushed_frames(cut, 3) + 60)  # past the stop and two checkpoints
    subprocess.run(_cli("--resume", str(cut), "--steps", steps, "-q", "--no-figure"),
                   check=True, timeout=300)
    subprocess.run(_cli(str(SCENE), *sets, "--steps", steps, "-o", str(full), "-q",
                        "--no-figure"), check=True, timeout=300)
    assert_same_file(full, cut)


def test_extending_a_run_records_the_new_step_count(tmp_path):
    short = tmp_path / "short.h5"
    run_to(short, 40)
    sim, _ = resume(short, steps=60)
    with sim:
        sim.run(60 - sim.step_index)
    import tomllib

    with h5py.File(short, "r") as f:
        assert tomllib.loads(f.attrs["scene"])["run"]["steps"] == 60
        assert f["frames/step"][-1] == 60
