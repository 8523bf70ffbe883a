"""A kill can land anywhere, also inside a checkpoint write: the resume is then bit-identical
to the uninterrupted run, or refused with one line, never a silently different run.

The kill is injected (``tests/faults/killer.py``): SIGKILL before the N-th h5py call of the
K-th checkpoint write, or, with the ``pwrite_kill`` shim preloaded, before the N-th pwrite(2)
system call of that write, inside HDF5's own flush. ``-m slow`` runs 50 random kill points
(``test_kill_loop``); the default suite runs one of each kind of point.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from cellsheet.cli import main

pytestmark = pytest.mark.subprocess  # every test kills a child process

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "examples" / "hexanematic.toml"
KILLER = ROOT / "tests" / "faults" / "killer.py"
SHIM_SOURCE = ROOT / "tests" / "faults" / "pwrite_kill.c"
STEPS = 300
SETS = ["initial.columns=10", "initial.rows=10", "output.every=10", "output.checkpoint_every=25",
        "rules.area_gate.R_d=3.0", "rules.division_timer.initial_max=0.5",
        "rules.division_timer.mean_cycle=0.5"]
ARGS = [str(SCENE), *[a for s in SETS for a in ("--set", s)], "--steps", str(STEPS), "-q",
        "--no-figure"]
DATASETS = ["frames/step", "frames/time", "frames/offset", "frames/count", "cells/id",
            "cells/parent", "cells/position", "cells/velocity", "cells/motility", "cells/area",
            "cells/neighbours"]
OPS_PER_WRITE = 25  # h5py calls of one checkpoint write of this scene (killer.py count)


@pytest.fixture(scope="module")
def shim(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler for the pwrite shim")
    out = tmp_path_factory.mktemp("shim") / "pwrite_kill.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O1", "-o", str(out), str(SHIM_SOURCE), "-ldl"],
                   check=True)
    return out


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    path = tmp_path_factory.mktemp("full") / "full.h5"
    assert main(["run", *ARGS, "-o", str(path)]) == 0
    return path


def same_file(a: Path, b: Path) -> bool:
    with h5py.File(a, "r", libver="latest", swmr=True) as fa, \
            h5py.File(b, "r", libver="latest", swmr=True) as fb:
        return all(fa[n].shape == fb[n].shape and np.array_equal(fa[n][:], fb[n][:])
                   for n in DATASETS)


def kill_and_resume(tmp: Path, mode: str, k: int, n: int, shim: Path | None, full: Path,
                    capsys, tag: str = "") -> str:
    """'identical', 'refused' (one clean line) or a description of what went wrong."""
    out = tmp / f"{tag}{mode}_{k}_{n}.h5"
    env = dict(os.environ)
    if mode == "syscall":
        env["LD_PRELOAD"] = str(shim)
    proc = subprocess.run([sys.executable, str(KILLER), mode, str(k), str(n), "--", *ARGS,
                           "-o", str(out)], env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    # every flushed frame is readable, and finite
    with h5py.File(out, "r", libver="latest", swmr=True) as f:
        nf = f["frames/step"].shape[0]
        assert nf >= 1
        last = int(f["frames/offset"][nf - 1] + f["frames/count"][nf - 1])
        assert np.isfinite(f["cells/position"][:last]).all()
    capsys.readouterr()
    code = main(["run", "--resume", str(out), "-q", "--no-figure"])
    err = capsys.readouterr().err
    if code == 0:
        return "identical" if same_file(out, full) else "DIFFERENT after a resume that exited 0"
    lines = err.strip().splitlines()
    if len(lines) == 1 and lines[0].startswith("cellsheet: error: ") and "Traceback" not in err:
        return "refused"
    return f"exit {code} with {err!r}"


@pytest.mark.parametrize("n", [1, OPS_PER_WRITE - 2, OPS_PER_WRITE - 1, OPS_PER_WRITE,
                               OPS_PER_WRITE + 1])
def test_a_kill_between_the_calls_of_a_checkpoint_write(tmp_path, full, capsys, n):
    """before the first column, before the first flush (the slot only in HDF5's cache), after
    it (the pointer not yet switched), before the last flush, and right after the write."""
    assert kill_and_resume(tmp_path, "api", 4, n, None, full, capsys) == "identical"


@pytest.mark.parametrize("n", [1, 11, 21])
def test_a_kill_inside_hdf5s_flush_of_a_checkpoint(tmp_path, full, capsys, shim, n):
    assert kill_and_resume(tmp_path, "syscall", 5, n, shim, full, capsys) == "identical"


def test_the_kill_points_hit_the_checkpoint(tmp_path, shim):
    """The injection counts what it means to: each write is OPS_PER_WRITE h5py calls and
    some tens of pwrites, so the kill points above land inside it."""
    env = dict(os.environ, LD_PRELOAD=str(shim))
    proc = subprocess.run([sys.executable, str(KILLER), "count", "0", "0", "--", *ARGS,
                           "--steps", "60", "-o", str(tmp_path / "c.h5")], env=env,
                          capture_output=True, text=True, timeout=300, check=True)
    writes = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert [w["step"] for w in writes] == [0, 25, 50, 60]
    assert all(w["ops"] == OPS_PER_WRITE for w in writes)
    assert all(w["pwrites"] >= 21 for w in writes), writes


@pytest.mark.slow
def test_kill_loop(tmp_path, full, capsys, shim):
    """50 random kill points (kind, checkpoint, call): every resume identical or refused."""
    rng = np.random.default_rng(20261215)
    outcomes = []
    for i in range(50):
        mode = "syscall" if i % 2 else "api"
        k = int(rng.integers(1, 13))
        n = int(rng.integers(1, OPS_PER_WRITE + 2 if mode == "api" else 46))
        outcomes.append((mode, k, n, kill_and_resume(tmp_path, mode, k, n, shim, full,
                                                      capsys, tag=f"{i:02d}_")))
    counts = {o: sum(1 for *_, x in outcomes if x == o) for o in {x for *_, x in outcomes}}
    print("kill loop:", counts)
    bad = [o for o in outcomes if o[3] not in ("identical", "refused")]
    assert not bad, bad
