"""Large temporaries from the heap, not from fresh pages (``run.reuse_memory``).

A step of a large sheet allocates arrays of tens of MB (the edge list's separations, the pair
force's radii and exponents, the mesh's copies) and frees them before the next step. glibc
serves an allocation above its mmap threshold (at most 32 MiB, however it adapts) with fresh
pages from the kernel and gives them back when it is freed, so every step pays a page fault
for every 4 KiB of every such array again: at 972 800 cells that was a third of the step, and
it grows faster than the sheet (docs/performance.md, "Issue #16: where it stands"). Raising
the threshold keeps those arrays in the heap, where a freed block is reused by the next
step's array of the same size, and raising the trim threshold with it keeps the freed top of
the heap for the next step too (a threshold set by hand stops glibc adapting either). The
numbers do not change (the same arithmetic on the same values; no kernel reads memory it has
not written, which ``tests/test_heap.py`` checks with glibc's ``MALLOC_PERTURB_``).

The setting is the process's, not one simulation's: once raised it stays raised, and the
resident memory stays near the process's peak between steps instead of falling back.
``release`` (called when a simulation finishes) gives the freed memory back to the kernel.

Linux with glibc only; elsewhere nothing is changed. Older glibc releases refuse an mmap
threshold above 32 MiB (half their largest heap): they then get 32 MiB, which keeps the
arrays of sheets up to about 3·10⁵ cells in the heap (the largest, the edges' separations,
is about 100 bytes a cell).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # mallopt's parameter numbers (malloc.h)
# Blocks up to this size come from the heap: above any array a step of 10⁷ cells allocates,
# below a mapping so large that keeping it resident after it is freed would matter.
THRESHOLD = 1 << 30
OLD_GLIBC_LIMIT = 32 << 20  # the largest mmap threshold older glibc takes on 64 bits

_applied: int | None = None  # the mmap threshold set (0: none); None: not tried yet
_libc = None


def _c_library():
    global _libc
    if _libc is None and sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            libc.mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
            libc.mallopt.restype = ctypes.c_int
            libc.malloc_trim.argtypes = (ctypes.c_size_t,)
            libc.malloc_trim.restype = ctypes.c_int
        except (OSError, AttributeError):  # not glibc (musl has no mallopt)
            return None
        _libc = libc
    return _libc


def keep_in_heap() -> bool:
    """Raise glibc's trim and mmap thresholds once per process (to ``THRESHOLD``, or to 32 MiB
    where glibc refuses more); True if they are raised (now or before), False where this C
    library does not offer it. The trim threshold goes first: raised alone it only keeps
    freed memory, while an mmap threshold fixed with the trim threshold left at its default
    is the slow state this module exists to avoid."""
    global _applied
    if _applied is None:
        _applied = 0
        libc = _c_library()
        if libc is None:
            return False
        for size in (THRESHOLD, OLD_GLIBC_LIMIT):
            if libc.mallopt(M_TRIM_THRESHOLD, size) == 1 and \
                    libc.mallopt(M_MMAP_THRESHOLD, size) == 1:
                _applied = size
                break
    return _applied > 0


def applied_threshold() -> int:
    """The mmap threshold ``keep_in_heap`` set, in bytes (0: none)."""
    return _applied or 0


def release() -> None:
    """Give the heap's free memory back to the kernel (``malloc_trim``), if the thresholds
    were raised: a finished simulation's arrays need not stay resident."""
    if _applied:
        _c_library().malloc_trim(0)
