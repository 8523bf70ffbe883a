"""``run.reuse_memory``: large temporaries come from the heap (glibc's mmap threshold raised
once per process), and the numbers do not depend on it."""

from __future__ import annotations

import ctypes
import subprocess
import sys
import textwrap

import pytest

from cellsheet import heap


def test_keep_in_heap_is_idempotent_and_reports_what_it_did():
    first = heap.keep_in_heap()
    assert heap.keep_in_heap() is first
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6").mallopt
        except (OSError, AttributeError):
            return
        assert first is True  # glibc takes the threshold


@pytest.mark.subprocess
def test_a_run_is_the_same_with_and_without_reuse_memory():
    """Each setting in a fresh process (the threshold is process-wide): the same state, and
    the threshold raised exactly when asked."""
    code = textwrap.dedent("""
        import hashlib, sys
        import numpy as np
        import cellsheet
        from cellsheet import heap
        scene = cellsheet.load_scene("examples/hexanematic.toml", [
            "initial.columns=8", "initial.rows=10", "output.path=''",
            "rules.area_gate.R_d=3.0", "rules.division_timer.initial_max=0.05",
            f"run.reuse_memory={sys.argv[1]}"])
        sim = cellsheet.Simulation(scene).run(20)
        h = hashlib.sha256()
        for name in sorted(sim.tissue.columns):
            h.update(np.ascontiguousarray(sim.tissue[name]).tobytes())
        print(heap._applied, len(sim.tissue), h.hexdigest())
    """)
    out = {flag: subprocess.run([sys.executable, "-c", code, flag], capture_output=True,
                                text=True, check=True).stdout.split()
           for flag in ("true", "false")}
    assert out["false"][0] == "None"  # never tried
    assert out["true"][0] == str(heap.keep_in_heap())  # raised wherever this C library can
    assert out["true"][1:] == out["false"][1:]
    assert int(out["true"][1]) > 80  # cells divided
