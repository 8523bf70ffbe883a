"""Threads of the compiled kernels: how many, and when a kernel's parallel version is used.

The kernels that carry the cost of a step on a large sheet have a parallel twin (numba's
``prange`` over fixed chunks). Each output element of a twin is computed by one thread with
exactly the serial kernel's operations in the serial kernel's order, and nothing is summed
across threads, so the numbers do not depend on the thread count (tested to the last bit).
Below ``MIN_CELLS`` cells the serial kernels run: a parallel launch costs microseconds, more
than it saves on a small sheet.

``run.threads`` (0 = every core numba offers) is applied by ``Simulation`` with
``set_threads``; code that builds geometries without a simulation runs serial unless it calls
``set_threads`` itself.
"""

from __future__ import annotations

import os

# Threads that wait for work sleep instead of spinning (GNU OpenMP spins by default; on a
# machine with more busy processes than cores the spinning threads take the cores from the
# ones with work: a step of a 129-cell sheet took 25 times longer). Read when the OpenMP
# runtime loads, at the first parallel kernel; a value set by the user is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402
import numpy as np  # noqa: E402

from .errors import SceneError

# sheets below this run the serial kernels (tests lower it). Measured on the 2-core AMD
# machine of docs/performance.md ("Threads", bench_threads.py): 2 threads ran the reference
# strip 0.95x as fast at 36 480 cells, 1.07x at 60 800 and 1.15x at 97 280 (every twin taken
# at any size: 0.70x at 6 080, 0.90x at 12 160), so the twins start where they pay (200 000
# before the twins and loop fixes of 2026-12-24, when 2 threads were slower at 10^5 cells)
MIN_CELLS = 50_000
CHUNK = 1024  # rows per parallel task (fixed: the split never depends on the thread count)

_threads = 1  # the count set_threads last asked for (1: serial kernels)
_applied = 0  # the count last given to numba (0: none yet)


def available() -> int:
    """The most threads numba can run here (``NUMBA_NUM_THREADS``, by default every core)."""
    return int(numba.config.NUMBA_NUM_THREADS)


def resolve(requested: int) -> int:
    """``run.threads`` as a thread count: 0 is every core; more than numba offers is an error
    (one line, naming the key)."""
    top = available()
    if requested == 0:
        return top
    if requested > top:
        raise SceneError(f"run.threads = {requested}, but this machine runs at most {top} "
                         f"(NUMBA_NUM_THREADS); use 0 for all of them", key="run.threads")
    return int(requested)


def set_threads(n: int) -> None:
    """Run the parallel kernels on ``n`` threads (1: the serial kernels everywhere). numba is
    told at the first parallel kernel (``use``): starting its threads costs ~0.1 s, which a
    run of a small sheet never pays."""
    global _threads
    _threads = int(n)


def threads() -> int:
    return _threads


def corner_parts() -> int:
    """Triangle ranges of the per-cell pass's corner lists (``corner_lists_parallel``), one
    a thread but at most 4 (each range keeps a count per cell); the lists are the same for
    any count."""
    return max(1, min(_threads, 4))


def use(cells: int) -> bool:
    """Whether a kernel over a sheet of ``cells`` cells runs its parallel version (and if so,
    numba runs ``threads()`` threads)."""
    global _applied
    if _threads > 1 and cells >= MIN_CELLS:
        if _applied != _threads:
            numba.set_num_threads(_threads)
            _applied = _threads
        return True
    return False


_pool = None  # Python threads for numpy's own loops (exp_inplace), made at the first use
_pool_size = 0
_spare = None  # one Python thread for work drawn ahead of its use (``ahead``)


def _forget_pool() -> None:
    """A forked child has none of its parent's threads: its first ``exp_inplace`` makes its
    own pool (the parent's would wait forever on threads that do not exist there)."""
    global _pool, _pool_size, _spare
    _pool, _pool_size, _spare = None, 0, None


os.register_at_fork(after_in_child=_forget_pool)


def ahead(fn, *args):
    """``fn(*args)`` started on a spare Python thread (its own, apart from ``exp_inplace``'s
    pool, so the two never queue behind each other): a future, or None where no thread can
    be had (the interpreter shutting down). For work whose order is serial by definition but
    which can run beside the step, on a core the step leaves idle in its serial parts (the
    noise's normal draws: ``NoisePaths.ahead``)."""
    global _spare
    if _spare is None:
        from concurrent.futures import ThreadPoolExecutor

        _spare = ThreadPoolExecutor(1, thread_name_prefix="cellsheet-ahead")
    try:
        return _spare.submit(fn, *args)
    except RuntimeError:
        return None


def exp_inplace(x):
    """``np.exp(x, out=x)`` on ``threads()`` contiguous pieces of ``x`` at once (numpy
    releases the GIL in its loops). numpy's exp is computed element by element, the same
    wherever a piece starts (its vector loop masks the tail), so the numbers are those of
    one call (tested). For the parallel path only: the pair force's gaussian of every edge
    stays numpy's exp, which a compiled kernel cannot reproduce to the last bit (4.7 ms on
    one thread at 6·10⁶ edges). Where no pool can be had (the interpreter shutting down),
    one call does it."""
    global _pool, _pool_size
    k = _threads
    if k <= 1 or x.ndim != 1 or len(x) < 2 * k * CHUNK:
        return np.exp(x, out=x)
    if _pool is None or _pool_size != k:
        from concurrent.futures import ThreadPoolExecutor

        _pool, _pool_size = ThreadPoolExecutor(k, thread_name_prefix="cellsheet-numpy"), k
    cut = [len(x) * p // k for p in range(k + 1)]
    done = []
    for a, b in zip(cut, cut[1:]):
        try:
            done.append(_pool.submit(np.exp, x[a:b], out=x[a:b]))
        except RuntimeError:  # no new threads after interpreter shutdown: this piece here
            np.exp(x[a:b], out=x[a:b])
    for d in done:
        d.result()
    return x
