"""``run.reuse_memory``: large temporaries come from the heap (glibc's mmap and trim
thresholds raised once per process), and the numbers do not depend on it."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from cellsheet import heap


def _glibc() -> tuple[int, ...] | None:
    try:
        name, version = os.confstr("CS_GNU_LIBC_VERSION").split()
    except (AttributeError, ValueError, OSError):
        return None
    return tuple(int(x) for x in version.split(".")[:2]) if name == "glibc" else None


def test_keep_in_heap_is_idempotent_and_takes_what_glibc_allows():
    first = heap.keep_in_heap()
    assert heap.keep_in_heap() is first
    version = _glibc()
    if version is None:
        assert first is False and heap.applied_threshold() == 0
        return
    assert first is True
    # glibc 2.36 takes 1 GiB (seen); older releases may refuse more than 32 MiB
    allowed = {heap.THRESHOLD} if version >= (2, 36) else {heap.THRESHOLD,
                                                           heap.OLD_GLIBC_LIMIT}
    assert heap.applied_threshold() in allowed
    heap.release()  # gives memory back, changes nothing else
    assert heap.keep_in_heap() is True


@pytest.mark.subprocess
def test_a_run_is_the_same_with_and_without_reuse_memory_and_perturbed_memory():
    """A 3040-cell sheet (arrays above glibc's default mmap threshold) with divisions, each
    setting in a fresh process (the thresholds are process-wide), and each also with glibc
    filling every allocation with a byte pattern (``MALLOC_PERTURB_``): the same state every
    time, so no kernel reads memory it did not write."""
    code = textwrap.dedent("""
        import hashlib, sys
        import numpy as np
        import cellsheet
        from cellsheet import heap
        scene = cellsheet.load_scene("examples/hexanematic.toml", [
            "initial.rows=80", "output.path=''", "rules.area_gate.R_d=3.0",
            "rules.division_timer.initial_max=0.05", f"run.reuse_memory={sys.argv[1]}"])
        sim = cellsheet.Simulation(scene).run(12)
        h = hashlib.sha256()
        for name in sorted(sim.tissue.columns):
            h.update(np.ascontiguousarray(sim.tissue[name]).tobytes())
        print(heap.applied_threshold(), len(sim.tissue), h.hexdigest())
    """)
    out = {}
    for flag in ("true", "false"):
        for perturb in (None, "165"):
            env = dict(os.environ)
            env.pop("MALLOC_PERTURB_", None)
            if perturb:
                env["MALLOC_PERTURB_"] = perturb
            out[flag, perturb] = subprocess.run(
                [sys.executable, "-c", code, flag], capture_output=True, text=True,
                check=True, env=env).stdout.split()
    assert out["false", None][0] == "0"  # never tried
    assert int(out["true", None][0]) == heap.applied_threshold()  # raised where glibc can
    assert len({tuple(v[1:]) for v in out.values()}) == 1, out
    assert int(out["true", None][1]) > 3040  # cells divided
