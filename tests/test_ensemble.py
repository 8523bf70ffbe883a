"""cellsheet ensemble: seeds from one SeedSequence, one file per (condition x run), the same
files whatever the number of workers, index.json, and resuming an interrupted ensemble."""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from cellsheet import OutputError, SceneError, Simulation, load_scene
from cellsheet.cli import main
from cellsheet.ensemble import (inspect_run, plan_ensemble, read_index, run_ensemble,
                                run_seeds)
from cellsheet.io import FrameWriter
from cellsheet.io.checkpoint import Checkpointer

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "hexanematic.toml"
SMALL = ["initial.columns=8", "initial.rows=8"]
SWEEP = ["rules.area_gate.R_d=4.8,5.6"]


@pytest.fixture(scope="module")
def cluster():
    """Two real worker processes, started once for the module."""
    from dask.distributed import Client, LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                     silence_logs=logging.ERROR)
    client = Client(c)
    yield client
    client.close()
    c.close()


@pytest.fixture
def threads():
    """One in-process worker (cheap to start)."""
    from dask.distributed import Client, LocalCluster

    c = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0",
                     silence_logs=logging.ERROR)
    client = Client(c)
    yield client
    client.close()
    c.close()


def small_plan(out, runs=2, sweeps=SWEEP, extra=()):
    return plan_ensemble(SCENE, out, runs=runs, sweeps=sweeps, overrides=SMALL + list(extra),
                         steps=60)


def contents(path: Path) -> dict:
    """Every attribute and dataset of an HDF5 file, by name."""
    out = {}
    with h5py.File(path, "r") as f:
        out.update({f"@{k}": f.attrs[k] for k in f.attrs})
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


def assert_same_file(a: Path, b: Path) -> None:
    ca, cb = contents(a), contents(b)
    assert ca.keys() == cb.keys()
    for k in ca:
        if isinstance(ca[k], np.ndarray) and ca[k].dtype.kind == "f":
            np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)
        else:
            assert np.array_equal(ca[k], cb[k]), k


# -- planning ------------------------------------------------------------------------------
def test_seeds_come_from_one_seed_sequence():
    seeds = run_seeds(1, 5)
    assert len(set(seeds)) == 5 and all(0 <= s < 2 ** 63 for s in seeds)
    assert run_seeds(1, 2) == seeds[:2]  # more runs keep the seeds of the first ones
    child = np.random.SeedSequence(1).spawn(5)[3]
    assert seeds[3] == int(child.generate_state(1, np.uint64)[0] >> np.uint64(1))
    assert run_seeds(2, 2) != seeds[:2]


def test_plan_lists_every_condition_and_run(tmp_path):
    plan = plan_ensemble(SCENE, tmp_path, runs=3, overrides=SMALL, steps=60,
                         sweeps=["rules.area_gate.R_d=4.8,5.6", "rules.alignment.beta=0.12,0.16"])
    assert [c.label for c in plan.conditions] == ["R_d=4.8, beta=0.12", "R_d=4.8, beta=0.16",
                                                  "R_d=5.6, beta=0.12", "R_d=5.6, beta=0.16"]
    assert plan.conditions[2].values == {"rules.area_gate.R_d": 5.6,
                                         "rules.alignment.beta": 0.12}
    assert len(plan.tasks) == 12
    assert [t.file for t in plan.tasks[:4]] == ["c00_r00.h5", "c00_r01.h5", "c00_r02.h5",
                                               "c01_r00.h5"]
    seeds = run_seeds(1, 3)  # examples/hexanematic.toml: run.seed = 1
    assert [t.seed for t in plan.tasks if t.condition == 3] == seeds  # paired conditions
    t = plan.tasks[-1]
    assert t.steps == 60
    scene = load_scene(SCENE, t.overrides)
    assert (scene.run.seed, scene.params("area_gate").R_d, scene.params("alignment").beta) == \
        (seeds[2], 5.6, 0.16)
    assert plan_ensemble(SCENE, tmp_path, runs=2).conditions[0].label == "hexanematic"


@pytest.mark.parametrize("kw, names", [
    ({"sweeps": ["rules.area_gate.Rd=4.8,5.6"]}, "--sweep, key 'rules.area_gate.Rd'"),
    ({"sweeps": ["rules.area_gate.R_d=-1,5"]}, "must be >= 0"),
    ({"sweeps": ["run.seed=1,2"]}, "seeds come from --runs"),
    ({"sweeps": ["rules.area_gate.R_d=4.8,,5"]}, "empty value"),
    ({"sweeps": ["rules.area_gate.R_d"]}, "dotted.key=v1,v2"),
    ({"sweeps": ["rules.area_gate.R_d=1,2", "rules.area_gate.R_d=3,4"]}, "swept twice"),
    ({"runs": 0}, "--runs must be >= 1"),
])
def test_bad_plans_are_scene_errors(tmp_path, kw, names):
    args = {"runs": 2, **kw}
    with pytest.raises(SceneError, match=None) as err:
        plan_ensemble(SCENE, tmp_path, overrides=SMALL, **args)
    assert names in str(err.value)


# -- running -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def reference(cluster, tmp_path_factory):
    """The reduced ensemble (2 conditions x 2 runs) on two worker processes."""
    out = tmp_path_factory.mktemp("ens") / "two"
    plan = small_plan(out)
    result = run_ensemble(plan, client=cluster)
    assert not result.failed
    return plan


@pytest.mark.dask
def test_ensemble_writes_one_file_per_run_and_an_index(reference):
    plan = reference
    files = sorted(p.name for p in plan.out.glob("*.h5"))
    assert files == ["c00_r00.h5", "c00_r01.h5", "c01_r00.h5", "c01_r01.h5"]
    index = read_index(plan.out)
    assert [c["values"] for c in index["conditions"]] == [{"rules.area_gate.R_d": 4.8},
                                                          {"rules.area_gate.R_d": 5.6}]
    assert index["n_runs"] == 2 and index["root_seed"] == 1
    assert {r["status"] for r in index["runs"]} == {"done"}
    for r in index["runs"]:
        with h5py.File(plan.out / r["file"], "r") as f:
            assert int(f.attrs["seed"]) == r["seed"]
            assert int(f["frames/step"][-1]) == 60
    # the same seed under both conditions: the same initial sheet (paired runs)
    with h5py.File(plan.out / "c00_r01.h5", "r") as a, h5py.File(plan.out / "c01_r01.h5") as b:
        np.testing.assert_array_equal(a["cells/position"][:64], b["cells/position"][:64])


@pytest.mark.dask
def test_a_run_is_the_run_cellsheet_run_makes_with_its_seed(reference, tmp_path):
    plan = reference
    task = plan.tasks[3]
    out = tmp_path / "single.h5"
    sets = []
    for o in task.overrides:
        if not o.startswith(("run.seed", "output.path")):
            sets += ["--set", o]
    assert main(["run", str(SCENE), *sets, "--seed", str(task.seed), "-o", str(out), "-q",
                 "--no-figure", "--set", 'output.path=""']) == 0
    assert_same_file(out, plan.path(task))


@pytest.mark.dask
def test_one_or_two_workers_give_identical_files(reference, threads, tmp_path):
    plan = small_plan(tmp_path / "one")
    run_ensemble(plan, client=threads)
    for task in plan.tasks:
        assert_same_file(plan.path(task), reference.path(task))


@pytest.mark.dask
def test_resume_redoes_only_the_missing_run(cluster, reference, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(reference.out, out)
    plan = small_plan(out)
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("*.h5")}
    (out / "c01_r00.h5").unlink()
    assert inspect_run(plan, plan.tasks[2]) == "new"
    result = run_ensemble(plan, client=cluster)
    assert result.ran == ("c01_r00.h5",)
    assert set(result.skipped) == {"c00_r00.h5", "c00_r01.h5", "c01_r01.h5"}
    after = {p.name: p.stat().st_mtime_ns for p in out.glob("*.h5")}
    assert {k: v for k, v in after.items() if k != "c01_r00.h5"} == \
        {k: v for k, v in before.items() if k != "c01_r00.h5"}
    assert_same_file(out / "c01_r00.h5", reference.out / "c01_r00.h5")
    index = json.loads((out / "index.json").read_text())
    assert {r["status"] for r in index["runs"]} == {"done"}
    # nothing left to do: nothing runs (no cluster is even needed)
    again = run_ensemble(plan)
    assert again.ran == () and len(again.skipped) == 4


@pytest.mark.dask
def test_partial_files_are_resumed_from_their_checkpoint_or_redone(threads, tmp_path):
    extra = ["output.checkpoint_every=30"]
    full = small_plan(tmp_path / "full", runs=1, sweeps=(), extra=extra)
    run_ensemble(full, client=threads)
    plan = small_plan(tmp_path / "partial", runs=1, sweeps=(), extra=extra)
    task = plan.tasks[0]
    plan.out.mkdir()
    # a run killed after step 45: its file holds frame 0 and the checkpoint of step 30
    scene = load_scene(plan.scene, task.overrides)
    writer = FrameWriter(plan.path(task), scene.output.every)
    sim = Simulation(scene, observers=[writer, Checkpointer(writer, 30)])
    sim.run(45)
    writer.file.close()  # no cellsheet_finish: as after SIGKILL
    writer.release()
    assert inspect_run(plan, task) == "resume"
    result = run_ensemble(plan, client=threads)
    assert result.status[task.file].get("resumed") is True
    assert_same_file(plan.path(task), full.path(task))
    # without a checkpoint, a partial file is run again from the start
    with h5py.File(plan.path(task), "a") as f:
        f["checkpoint/current"][...] = [-1, 0]
        for name in ("step", "time", "offset", "count"):
            f["frames/" + name].resize(1, axis=0)
    assert inspect_run(plan, task) == "redo"
    run_ensemble(plan, client=threads)
    assert_same_file(plan.path(task), full.path(task))


@pytest.mark.dask
def test_a_directory_of_another_ensemble_is_refused(reference, tmp_path):
    out = tmp_path / "other"
    shutil.copytree(reference.out, out)
    plan = small_plan(out, sweeps=["rules.area_gate.R_d=4.8,5.2"])
    with pytest.raises(OutputError, match="holds a different run"):
        run_ensemble(plan)


# -- the command line ----------------------------------------------------------------------
def cli_args(out, *extra):
    return ["ensemble", str(SCENE), "--set", SMALL[0], "--set", SMALL[1], "--steps", "60",
            "--runs", "2", "--sweep", SWEEP[0], "-o", str(out), *extra]


@pytest.mark.dask
def test_cli_on_an_existing_scheduler(cluster, reference, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(cli_args(out, "--scheduler", cluster.scheduler.address)) == 0
    assert "4 ran now, 0 already finished" in capsys.readouterr().out
    for task in reference.tasks:
        assert_same_file(out / task.file, reference.path(task))
    (out / "c00_r01.h5").unlink()
    assert main(cli_args(out, "--workers", "1")) == 0  # its own LocalCluster
    assert "1 ran now, 3 already finished" in capsys.readouterr().out
    assert_same_file(out / "c00_r01.h5", reference.out / "c00_r01.h5")


@pytest.mark.parametrize("extra, code, names", [
    (["--sweep", "rules.area_gate.Rd=1,2"], 2, "did you mean 'R_d'"),
    (["--workers", "0"], 2, "--workers must be >= 1"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], 2, "sizes a local cluster"),
    pytest.param(["--set", "run.max_step_fraction=1e-9"], 5, "2 of 2 runs failed",
                 marks=pytest.mark.dask),
])
def test_cli_errors_are_one_line(tmp_path, capsys, extra, code, names):
    args = cli_args(tmp_path / "bad", "--runs", "1", "-q", *extra)
    if "--sweep" in extra:
        args = [a for a in args if a != SWEEP[0]]
        args.remove("--sweep")
    assert main(args) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("cellsheet: error: ") and names in err


# -- progress: steps summed over the runs, from reports the running tasks write ---------------
def test_a_running_task_reports_the_step_it_has_reached(tmp_path):
    import types

    from cellsheet.ensemble import ProgressReporter, read_progress

    sim = types.SimpleNamespace(step_index=0)
    path = tmp_path / ".progress" / "c00_r00.json"
    assert read_progress(path) is None
    with ProgressReporter(path, sim, 500, interval=0.01):
        assert read_progress(path) == 0  # written at the start
        sim.step_index = 137  # the simulation advances; the thread reports it
        for _ in range(500):
            if read_progress(path) == 137:
                break
            time.sleep(0.01)
        assert read_progress(path) == 137
        assert json.loads(path.read_text())["steps"] == 500
        sim.step_index = 200
    assert read_progress(path) == 200  # and once more at the end


def test_progress_counts_steps_of_every_run_and_changes_no_file(reference, threads, tmp_path,
                                                               capsys):
    plan = small_plan(tmp_path / "progress")
    total = sum(t.steps for t in plan.tasks)
    result = run_ensemble(plan, client=threads, progress=True)
    assert not result.failed
    err = capsys.readouterr().err.replace("\r", "\n")
    last = [line for line in err.splitlines() if line.startswith("steps:")][-1]
    assert f"{total}/{total}" in last and f"runs {len(plan.tasks)}/{len(plan.tasks)} done" in last
    assert "step/s" in err or "s/step" in err  # a rate, so an ETA, in steps
    assert not (plan.out / ".progress").exists()  # the reports are removed
    for task in plan.tasks:
        assert_same_file(plan.path(task), reference.path(task))


def _member_threads(sets):
    """On a Dask worker: the kernel threads a member run of the reference scene takes."""
    from cellsheet.ensemble import worker_threads

    sim = Simulation(load_scene(SCENE, SMALL + ["output.path=''"] + sets))
    worker_threads(sim)
    return sim.threads


@pytest.mark.dask
def test_a_member_takes_its_workers_threads_not_every_core(threads):
    """run.threads = 0 (every core) becomes the worker's one task thread, so one process per
    core does not start a kernel thread per core in each; a count the scene sets is kept;
    outside a worker nothing changes."""
    from cellsheet import parallel

    assert threads.submit(_member_threads, [], pure=False).result() == 1
    assert threads.submit(_member_threads, ["run.threads=1"], pure=False).result() == 1
    if parallel.available() > 1:
        assert threads.submit(_member_threads, ["run.threads=2"],
                              pure=False).result() == 2
    assert _member_threads([]) == parallel.available()
