"""Large temporaries from the heap, not from fresh pages (``run.reuse_memory``).

A step of a large sheet allocates arrays of tens of MB (the edge list's separations, the pair
force's radii and exponents, the mesh's copies) and frees them before the next step. glibc
serves an allocation above its mmap threshold (at most 32 MiB, however it adapts) with fresh
pages from the kernel and gives them back when it is freed, so every step pays a page fault
for every 4 KiB of every such array again: at 972 800 cells that was a third of the step, and
it grows faster than the sheet (docs/performance.md, "10⁶ cells"). Raising the threshold keeps
those arrays in the heap, where a freed block is reused by the next step's array of the same
size, and raising the trim threshold with it keeps the freed top of the heap for the next
step too. The numbers do not change (the same arithmetic on the same values); the resident memory
stays near its peak between steps instead of falling back, which a simulation process holds
anyway.

Linux with glibc only; elsewhere (and when the C library refuses) nothing is changed.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # mallopt's parameter numbers (malloc.h)
# Blocks up to this size come from the heap: above any array a step of 10⁷ cells allocates,
# below a mapping so large that keeping it resident after it is freed would matter.
THRESHOLD = 1 << 30

_applied: bool | None = None  # None: not tried yet


def keep_in_heap() -> bool:
    """Raise glibc's mmap and trim thresholds to ``THRESHOLD`` once per process; True if they
    are raised (now or before), False where this C library does not offer it."""
    global _applied
    if _applied is None:
        _applied = False
        if sys.platform.startswith("linux"):
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                mallopt = libc.mallopt
            except (OSError, AttributeError):  # not glibc (musl has no mallopt)
                return False
            mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
            mallopt.restype = ctypes.c_int
            # a threshold set by hand stops glibc adapting the trim threshold too: without
            # raising it, a freed block at the top of the heap goes back to the kernel and
            # the next step faults it in again
            _applied = (mallopt(M_MMAP_THRESHOLD, THRESHOLD) == 1
                        and mallopt(M_TRIM_THRESHOLD, THRESHOLD) == 1)
    return _applied
