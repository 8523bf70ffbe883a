"""Run ``cellsheet run ARGS...`` and SIGKILL it *inside* its K-th checkpoint write (or,
with ``frame`` after N, its K-th frame write).

    python killer.py api K N [frame] -- ARGS...      kill before the N-th h5py call of that write
    python killer.py syscall K N [frame] -- ARGS...  kill before the N-th pwrite(2) of that write
                                             (needs LD_PRELOAD=pwrite_kill.so: inside
                                             HDF5's own flush, between two system calls)
    python killer.py count 0 0 [frame] -- ARGS...    no kill: print, per write, its
                                             h5py calls and pwrites (JSON, one line each)

If the write has fewer than N operations, the process is killed right after it returns.
A kill is SIGKILL sent by the process to itself: nothing runs after it (no finally, no
atexit, no HDF5 close), as when the kernel or a user kills a writer.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import sys

import h5py

import cellsheet.io.checkpoint as checkpoint
from cellsheet.cli import main
from cellsheet.io.hdf5 import FrameWriter


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def install(mode: str, k: int, n: int, target: str = "checkpoint") -> None:
    shim = ctypes.CDLL(None) if mode in ("syscall", "count") else None
    if shim is not None and not hasattr(shim, "faults_arm"):
        shim = None
        if mode == "syscall":
            sys.exit("killer.py syscall: LD_PRELOAD the pwrite_kill shim")
    state = {"writes": 0, "ops": 0, "armed": False}
    real_write = (checkpoint.write_checkpoint if target == "checkpoint"
                  else FrameWriter._write_frame)

    def op() -> None:
        if state["armed"]:
            state["ops"] += 1
            if mode == "api" and state["ops"] == n:
                _die()

    # the checkpoint writes through h5py's datasets, a frame through the writer's own
    # low-level steps (FrameWriter._extend, _put)
    for cls, name in ((h5py.Dataset, "__setitem__"), (h5py.Dataset, "resize"),
                      (h5py.File, "flush"), (FrameWriter, "_extend"), (FrameWriter, "_put")):
        real = getattr(cls, name)

        def wrapped(self, *a, _real=real, **kw):
            op()
            return _real(self, *a, **kw)

        setattr(cls, name, wrapped)

    def write_checkpoint(*args):
        sim = args[1]  # (h5, sim) of a checkpoint, (writer, sim, tissue, geometry) of a frame
        state["writes"] += 1
        here = state["writes"] == k or mode == "count"
        state["armed"], state["ops"] = here, 0
        if shim is not None:
            shim.faults_arm(ctypes.c_long(n if (here and mode == "syscall") else -1))
        real_write(*args)
        pwrites = int(shim.faults_count()) if shim is not None else None
        if shim is not None:
            shim.faults_disarm()
        state["armed"] = False
        if mode == "count":
            print(json.dumps({"write": state["writes"], "step": sim.step_index,
                              "ops": state["ops"], "pwrites": pwrites}), flush=True)
        elif here:
            _die()  # the write had fewer operations than N: kill right after it

    if target == "checkpoint":
        checkpoint.write_checkpoint = write_checkpoint
    else:
        FrameWriter._write_frame = write_checkpoint


if __name__ == "__main__":
    sep = sys.argv.index("--")
    mode, k, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    install(mode, k, n, sys.argv[4] if sep > 4 else "checkpoint")
    sys.exit(main(["run", *sys.argv[sep + 1:]]))
