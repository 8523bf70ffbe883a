"""``initial.kind = "run"``: a new run starts from a stored frame of an earlier run's output
file (cellsheet/initial.py: read_run_start, restore_initial_state)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

import cellsheet
from cellsheet.cli import main
from cellsheet.errors import InitialConditionError
from cellsheet.runner import prepare_run
from cellsheet.testing import check_simulation

SMALL = ["initial.columns=8", "initial.rows=8", "output.figure=false"]
EASY_DIVISION = ["rules.area_gate.R_d=1.0", "rules.division_timer.initial_max=0.1",
                 "rules.shape_gate.R0=0.5"]
STEPS, EVERY = 30, 10
DIVISION_RULES = ("division", "division_timer", "area_gate", "velocity_gate", "shape_gate")


@pytest.fixture(scope="module")
def earlier(tmp_path_factory):
    """A run of 30 steps with easy division, a frame every 10 steps, a checkpoint only at its
    start and end; returns (its file, its final Simulation)."""
    path = tmp_path_factory.mktemp("earlier") / "a.h5"
    scene = cellsheet.load_scene("cellsheet:hexanematic",
                                 SMALL + EASY_DIVISION + [f"run.steps={STEPS}",
                                                          f"output.every={EVERY}"])
    run = prepare_run(scene, output=path)
    run.execute(figure=False)
    assert len(run.sim.tissue) > 64 and run.sim.tissue.next_id > 64  # cells were born
    return path, run.sim


def start_scene(path, *overrides, division=True):
    return cellsheet.load_scene("cellsheet:hexanematic", [
        *SMALL, *(EASY_DIVISION if division else []), 'initial.kind="run"',
        f'initial.file="{Path(path).as_posix()}"', "output.path=''", *overrides])


def frame(path, k):
    with cellsheet.open_run(path) as run:
        return run.frame(k)


# -- (a) the same rules and seed: the restored state is the frame's and the run goes on ------
def test_the_last_frame_restores_every_column_from_the_checkpoint(earlier):
    path, old = earlier
    sim = cellsheet.Simulation(start_scene(path))
    start = sim.initial_run
    assert start.checkpoint and start.frame == STEPS // EVERY and start.step == STEPS
    assert sim.step_index == 0 and sim.time == 0.0  # the new clock starts at the frame
    f = frame(path, -1)
    t = sim.tissue
    for name in ("id", "parent", "position", "velocity", "motility"):
        assert np.array_equal(t[name], getattr(f, name)), name
    for name in ("eta",):
        assert np.array_equal(t[name], old.tissue[name]), name
    # times are on the new clock: shifted by the frame's time
    assert np.array_equal(t["t_div"], old.tissue["t_div"] - old.time)
    assert np.array_equal(t["birth_time"], old.tissue["birth_time"] - old.time)
    assert (t["birth_time"] < 0).any() and (t["birth_time"] <= 0).all()
    assert t.next_id == old.tissue.next_id
    assert sim.boundary.height == old.boundary.height


def test_a_run_from_the_last_frame_goes_on_with_unique_ids_from_the_stored_next_id(earlier):
    path, old = earlier
    sim = cellsheet.Simulation(start_scene(path))
    before, next_id = set(sim.tissue.ids.tolist()), sim.tissue.next_id
    sim.run(15)
    check_simulation(sim)  # finite, ids unique, in the strip, a valid tessellation
    ids = sim.tissue.ids
    born = sorted(set(ids.tolist()) - before)
    assert born, "easy division: cells are born"
    assert born == list(range(next_id, next_id + len(born)))
    assert sim.tissue.next_id == next_id + len(born)
    assert np.all(sim.tissue["birth_time"][np.isin(ids, born)] > 0)


def test_a_frame_without_a_checkpoint_restores_what_the_frame_holds(earlier):
    path, old = earlier
    sim = cellsheet.Simulation(start_scene(path, "initial.frame=1"))
    start = sim.initial_run
    assert not start.checkpoint and start.step == EVERY
    f, first = frame(path, 1), frame(path, 0)
    t = sim.tissue
    for name in ("id", "parent", "position", "velocity", "motility"):
        assert np.array_equal(t[name], getattr(f, name)), name
    assert t.next_id == int(f.id.max()) + 1
    # birth: the first frame holding the cell, on the new clock (frame 1 is t = 0)
    initial = np.isin(f.id, first.id)
    assert np.all(t["birth_time"][initial] == -f.time)
    assert np.all(t["birth_time"][~initial] == 0.0) and (~initial).any()
    # the timers start afresh as the scene's rule draws them: on [0, initial_max]
    assert np.all((t["t_div"] >= 0) & (t["t_div"] <= 0.1))
    check_simulation(sim.run(3))


def test_the_output_of_a_run_from_a_frame_starts_with_that_frame_at_time_zero(earlier,
                                                                               tmp_path):
    path, _ = earlier
    run = prepare_run(start_scene(path, "run.steps=4"), output=tmp_path / "b.h5")
    run.execute(figure=False)
    old, new = frame(path, -1), frame(tmp_path / "b.h5", 0)
    assert (new.step, new.time) == (0, 0.0)
    assert np.array_equal(new.id, old.id) and np.array_equal(new.position, old.position)


def test_the_same_scene_and_seed_give_the_same_numbers(earlier):
    path, _ = earlier
    a = cellsheet.Simulation(start_scene(path, "initial.frame=2")).run(5)
    b = cellsheet.Simulation(start_scene(path, "initial.frame=2")).run(5)
    c = cellsheet.Simulation(start_scene(path, "initial.frame=2", "run.seed=9")).run(5)
    assert np.array_equal(a.tissue.position, b.tissue.position)
    assert not np.array_equal(a.tissue.position, c.tissue.position)  # the new run's own seed


# -- (b) the scene's rules may differ from the run's -----------------------------------------
def test_switching_division_off_takes_effect(earlier):
    path, _ = earlier
    off = [f"rules.{r}.enabled=false" for r in DIVISION_RULES]
    sim = cellsheet.Simulation(start_scene(path, *off, division=False))
    n = len(sim.tissue)
    assert "t_div" not in sim.tissue.columns  # the stored column of a rule that is off
    sim.run(15)
    assert len(sim.tissue) == n and not sim.dividing
    grows = cellsheet.Simulation(start_scene(path)).run(15)
    assert len(grows.tissue) > n


def test_kappa0_takes_effect(earlier):
    path, _ = earlier
    a = cellsheet.Simulation(start_scene(path, "initial.frame=2")).run(5)
    b = cellsheet.Simulation(start_scene(path, "initial.frame=2",
                                         "rules.propulsion.kappa=0")).run(5)
    assert a.scene.params("propulsion").kappa > 0 and b.scene.params("propulsion").kappa == 0
    common = np.intersect1d(a.tissue.ids, b.tissue.ids)
    va = a.tissue.velocity[a.tissue.rows_of(common)]
    vb = b.tissue.velocity[b.tissue.rows_of(common)]
    assert len(common) > 50 and not np.allclose(va, vb)


# -- (c) a bad file or frame: one line naming the key ----------------------------------------
def bad_cases(tmp_path, earlier_path):
    (tmp_path / "text.h5").write_text("not hdf5\n")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.arange(3)
    return {
        "missing": ([f"initial.file={tmp_path / 'nope.h5'}"], "initial.file", "not found"),
        "not_hdf5": ([f"initial.file={tmp_path / 'text.h5'}"], "initial.file",
                     "not an HDF5 file"),
        "not_cellsheet": ([f"initial.file={tmp_path / 'other.h5'}"], "initial.file",
                          "not a cellsheet output file"),
        "no_file": (["initial.file=''"], "initial.file", "needs initial.file"),
        "frame_too_large": ([f"initial.file={earlier_path}", "initial.frame=4"],
                            "initial.frame", "frame 4 is out of range: a.h5 holds 4 frames"),
        "frame_too_small": ([f"initial.file={earlier_path}", "initial.frame=-5"],
                            "initial.frame", "frame -5 is out of range"),
        "height": ([f"initial.file={earlier_path}", "domain.height=99.0"], "domain.height",
                   "differs from the strip"),
    }


@pytest.mark.parametrize("case", ["missing", "not_hdf5", "not_cellsheet", "no_file",
                                  "frame_too_large", "frame_too_small", "height"])
def test_a_bad_run_file_or_frame_is_one_line_naming_the_key(case, earlier, tmp_path, capsys):
    overrides, key, text = bad_cases(tmp_path, earlier[0])[case]
    scene = tmp_path / "s.toml"
    scene.write_text('extends = "cellsheet:hexanematic"\n[initial]\nkind = "run"\n',
                     encoding="utf-8")
    argv = ["run", str(scene), "-o", str(tmp_path / "out.h5"), "--steps", "1", "-q"]
    for o in overrides:
        argv += ["--set", o]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("cellsheet: error: "), err
    assert f"key '{key}'" in err and text in err, err
    assert not (tmp_path / "out.h5").exists()
    with pytest.raises(InitialConditionError, match=key):  # the same from Python
        cellsheet.Simulation(cellsheet.load_scene(scene, overrides))
