"""Noise paths that survive a rejected step: ``sim.noise``.

A rule that needs random increments over a step asks ``sim.noise`` for them instead of
drawing from ``sim.rng`` itself:

- ``wiener(key, ids, t0, h)``: the Wiener increments W(t0 + h) − W(t0), one per cell and
  component, (N, 2);
- ``ou(key, tau, ids, x0, t0, h)``: the value at t0 + h of the Ornstein-Uhlenbeck process
  τ dη = −η dt + dW that is ``x0`` at t0, by its exact Gaussian transition.

Both are Gauss-Markov processes with a transition X(t+h) | X(t) = x ~ N(ρ(h) x, v(h))
(Wiener: ρ = 1, v = h; OU: ρ = e^{−h/τ}, v = (1 − ρ²)/(2τ)). Each call draws one standard
normal per cell and component from ``sim.rng``, so the random stream advances by the same
amount whatever happens; on a fixed-step run that is exactly ``rng.standard_normal((N, 2))``
per step, the draw the rules made before this module existed.

**Rejection with memory.** When the scheduler rejects an attempted step (``reject``), every
value drawn during the attempt is kept as a *knot* (t1, ids, values): knowledge of the path's
future. A later request that ends before a knot is sampled from the process's bridge,
conditioned on the last known value and on the knot; one that ends on a knot returns it; one
that ends past it starts from it (the process is Markov). A rejected step therefore never
throws away a random value it drew: the accepted path is a sample of the same process,
whatever the steps (Rackauckas & Nie 2017's rejection sampling with memory, for Gaussian
Markov processes; with the exact transition the OU statistics do not depend on the step).
``accept(t)`` drops the knots at or before the accepted time.

Knots are keyed by cell id, so division and removal between steps need no bookkeeping: a
daughter (a new id) draws afresh; a removed cell's knots expire with their time.

The state (the knots) is part of a checkpoint (``state`` / ``load``), so a resumed run
continues bit-identically.
"""

from __future__ import annotations

import copy
import math

import numpy as np
from numba import njit

from . import parallel

TIME_EPS = 1e-12  # relative: two times closer than this (in hr, scaled by 1 + |t|) are one


def _same(a: float, b: float) -> bool:
    return abs(a - b) <= TIME_EPS * (1.0 + abs(a) + abs(b))


class _Knot:
    """Values of one path at time ``t`` for the cells ``ids`` (sorted)."""

    __slots__ = ("t", "ids", "values")

    def __init__(self, t: float, ids: np.ndarray, values: np.ndarray):
        order = np.argsort(ids, kind="stable")
        self.t = float(t)
        self.ids = np.ascontiguousarray(ids[order], dtype=np.int64)
        self.values = np.ascontiguousarray(values[order], dtype=np.float64)

    def lookup(self, ids: np.ndarray):
        """(mask of ``ids`` this knot holds, their values; rows of ``ids`` order)."""
        pos = np.searchsorted(self.ids, ids)
        pos[pos >= len(self.ids)] = 0
        hit = (self.ids[pos] == ids) if len(self.ids) else np.zeros(len(ids), dtype=bool)
        return hit, self.values[pos]


@njit(cache=True, nogil=True)  # nogil: drawn ahead on a spare thread (NoisePaths.ahead)
def _normals(gen, n):
    out = np.empty((n, 2))
    for i in range(n):
        out[i, 0] = gen.standard_normal()
        out[i, 1] = gen.standard_normal()
    return out


COMPILED_NORMALS = 1000  # cells from which the compiled draw is faster (its call costs ~5 µs)


def standard_normals(rng: np.random.Generator, n: int) -> np.ndarray:
    """``rng.standard_normal((n, 2))``, the same numbers and the same state after (numba's
    Generator runs numpy's ziggurat on the same bit generator, in the same order): numpy took
    25 µs for 1 520 cells and 1.58 ms for 10⁵ here, the compiled loop 12.8 µs and 0.46 ms
    (its call costs ~5 µs, so small sheets keep numpy's). A generator numba does not take
    (not a ``numpy.random.Generator``) draws with numpy."""
    if n >= COMPILED_NORMALS and type(rng) is np.random.Generator:
        return _normals(rng, int(n))
    return rng.standard_normal((n, 2))


def _same_state(a, b) -> bool:
    """Two ``bit_generator.state`` values alike (dicts of ints, strings and, for Philox and
    MT19937, arrays)."""
    if isinstance(a, dict):
        return (isinstance(b, dict) and a.keys() == b.keys()
                and all(_same_state(a[k], b[k]) for k in a))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    return type(a) is type(b) and a == b


def _draw_ahead(twin: np.random.Generator, n: int):
    """The normals ``standard_normals(twin, n)`` and the state of ``twin`` after them."""
    z = _normals(twin, n)
    return z, twin.bit_generator.state


class NoisePaths:
    """The noise paths of one run (see the module docstring)."""

    def __init__(self, rng: np.random.Generator, *, remember: bool = True):
        self.rng = rng
        # keep each attempt's draws for a rejection (``reject``); a run whose steps are never
        # rejected (fixed steps without run.adaptive) skips the copies: 1.3 ms a step at 10⁶
        self.remember = remember
        self._knots: dict[str, list[_Knot]] = {}
        # values drawn during the current attempt: (t1, ids, values) as drawn
        self._pending: dict[str, tuple] = {}
        self._relative: dict[str, bool] = {}  # Wiener knots are increments from the accepted time
        self.from_knots = 0  # requests answered from knots (a diagnostic, not checkpointed)
        # the next draw, begun on a spare thread (ahead): (rows, rng state it starts from,
        # future of (normals, rng state after them)), or None
        self._ahead = None
        self._drew = False  # a draw since the last ``ahead``
        self.drawn_ahead = 0  # draws answered by an ahead draw (a diagnostic)

    # -- the processes ------------------------------------------------------------------------
    def wiener(self, key: str, ids: np.ndarray, t0: float, h: float) -> np.ndarray:
        """W(t0 + h) − W(t0) for each cell, (N, 2)."""
        n = len(ids)
        self._relative[key] = True
        return self._sample(key, ids, np.zeros((n, 2)), t0, h,
                            lambda h: np.ones_like(np.asarray(h, dtype=np.float64)),
                            lambda h: np.asarray(h, dtype=np.float64))

    def ou(self, key: str, tau: float, ids: np.ndarray, x0: np.ndarray, t0: float,
           h: float) -> np.ndarray:
        """η(t0 + h) for τ dη = −η dt + dW with η(t0) = ``x0``, (N, 2); exact in
        distribution."""
        self._relative[key] = False
        tau = float(tau)

        def rho(h):
            return np.exp(-np.asarray(h) / tau)

        def var(h):
            return -np.expm1(-2.0 * np.asarray(h) / tau) / (2.0 * tau)

        return self._sample(key, ids, np.asarray(x0, dtype=np.float64), t0, h, rho, var)

    # -- the draws ------------------------------------------------------------------------------
    def ahead(self, n: int) -> None:
        """Begin the stream's next ``standard_normals(rng, n)`` now, on a spare thread, from a
        copy of the generator: a step on several threads (``run.threads``) calls this at its
        start, and the draw (serial by definition: its order defines the numbers; 20 ms at
        10⁶ cells) then runs beside the step's serial parts. The next draw takes it only if it
        is of ``n`` rows and the generator is still in the state the copy started from, i.e.
        it is exactly the draw it would have made, and then leaves the generator where that
        draw would have; anything else (another size, a rule or division that drew from
        ``sim.rng`` in between, a restored state) draws as always. Only where the previous
        step drew (a scene without noise starts no thread), on several threads, from
        ``parallel.MIN_CELLS`` cells and for numpy's own ``Generator``."""
        drew, self._drew = self._drew, False
        self._drop_ahead()
        if (not drew or parallel.threads() < 2 or n < parallel.MIN_CELLS
                or type(self.rng) is not np.random.Generator):
            return
        state = self.rng.bit_generator.state
        future = parallel.ahead(_draw_ahead, copy.deepcopy(self.rng), int(n))
        if future is not None:
            self._ahead = (int(n), state, future)

    def _drop_ahead(self) -> None:
        if self._ahead is not None:
            self._ahead[2].cancel()  # a draw not yet begun is not made; a begun one is ignored
            self._ahead = None

    def _normals(self, n: int) -> np.ndarray:
        """The next ``standard_normals(rng, n)`` of the stream: the one drawn ahead if it is
        that draw (``ahead``), else drawn here."""
        self._drew = True
        pending, self._ahead = self._ahead, None
        if pending is not None:
            rows, state, future = pending
            if rows == n and _same_state(self.rng.bit_generator.state, state):
                z, after = future.result()
                self.rng.bit_generator.state = after
                self.drawn_ahead += 1
                return z
            future.cancel()
        return standard_normals(self.rng, n)

    def _sample(self, key, ids, x0, t0, h, rho, var) -> np.ndarray:
        ids = np.asarray(ids, dtype=np.int64)
        n = len(ids)
        z = self._normals(n)  # always one draw per cell and component
        knots = self._knots.get(key)
        h = float(h)  # the step itself: (t0 + h) − t0 need not round to h
        t1 = float(t0) + h
        if not knots:  # the common case: nothing known beyond t0
            if self._relative[key]:
                out = np.multiply(z, math.sqrt(h), out=z)  # √h · ξ, in the fresh draws
            else:
                out = float(rho(h)) * x0 + math.sqrt(float(var(h))) * z
        else:
            self.from_knots += 1
            out = self._from_knots(knots, ids, x0, float(t0), t1, z, rho, var)
        # kept as drawn (copies: the caller may change its arrays), a knot only if the step
        # is rejected: most steps are accepted, and sorting by id costs more than the draw
        if self.remember:
            self._pending[key] = (t1, ids.copy(), out.copy())
        return out

    @staticmethod
    def _from_knots(knots, ids, x0, t0, t1, z, rho, var) -> np.ndarray:
        n = len(ids)
        start_t = np.full(n, t0)
        start_x = x0.copy()
        end_t = np.full(n, np.inf)
        end_x = np.zeros((n, 2))
        exact = np.zeros(n, dtype=bool)
        for k in knots:  # in time order
            hit, vals = k.lookup(ids)
            if not hit.any():
                continue
            if _same(k.t, t1):
                exact |= hit
                start_x[hit] = vals[hit]
            elif k.t < t1:  # passed: the process starts afresh from it
                start_t[hit] = k.t
                start_x[hit] = vals[hit]
            else:  # the first knot after t1 for these cells is the bridge's end
                first = hit & ~np.isfinite(end_t)
                end_t[first] = k.t
                end_x[first] = vals[first]
        out = np.empty((n, 2))
        out[exact] = start_x[exact]
        free = ~exact & ~np.isfinite(end_t)  # nothing known after t1: the transition
        h1 = t1 - start_t
        r1, v1 = rho(h1), var(h1)
        out[free] = (r1 * start_x.T).T[free] + (np.sqrt(v1) * z.T).T[free]
        bridge = ~exact & np.isfinite(end_t)  # a knot after t1: the bridge to it
        if bridge.any():
            b = np.flatnonzero(bridge)
            h2 = end_t[b] - t1
            r1b, v1b = np.broadcast_to(r1, (n,))[b], np.broadcast_to(v1, (n,))[b]
            r2, v2 = np.broadcast_to(rho(h2), h2.shape), var(h2)
            prec = 1.0 / v1b + r2 * r2 / v2
            mean = ((r1b / v1b)[:, None] * start_x[b] + (r2 / v2)[:, None] * end_x[b]) \
                / prec[:, None]
            out[b] = mean + np.sqrt(1.0 / prec)[:, None] * z[b]
        return out

    # -- what the scheduler tells it ------------------------------------------------------------
    def reject(self) -> None:
        """The attempted step is rejected: what it drew becomes knowledge of the future."""
        if not self.remember:  # its draws were not kept: a redo would draw a new path
            raise RuntimeError("NoisePaths.reject: this run's paths keep no draws "
                               "(remember=False); only runs that never reject a step may")
        for key, (t1, ids, values) in self._pending.items():
            knots = self._knots.setdefault(key, [])
            knots.append(_Knot(t1, ids, values))
            knots.sort(key=lambda k: k.t)
        self._pending.clear()

    def accept(self, t: float) -> None:
        """The attempted step is accepted at time ``t``: knots at or before it are spent."""
        for key, knots in list(self._knots.items()):
            keep = [k for k in knots if k.t > t and not _same(k.t, t)]
            pend = self._pending.get(key)
            if keep and self._relative.get(key) and pend is not None:
                pend = _Knot(*pend)
                for k in keep:  # increments from the new accepted time
                    hit, vals = pend.lookup(k.ids)
                    k.values = k.values - np.where(hit[:, None], vals, 0.0)
            if keep:
                self._knots[key] = keep
            else:
                del self._knots[key]
        self._pending.clear()

    @property
    def knots(self) -> int:
        """How many knots (remembered future values) the paths hold."""
        return sum(len(k) for k in self._knots.values())

    # -- checkpoints ----------------------------------------------------------------------------
    def state(self) -> dict:
        """The knots as plain data (JSON: floats round-trip exactly through ``repr``)."""
        return {key: {"relative": self._relative.get(key, False),
                      "knots": [{"t": k.t, "ids": k.ids.tolist(),
                                 "values": k.values.tolist()} for k in knots]}
                for key, knots in self._knots.items()}

    def load(self, state: dict | None) -> None:
        self._knots.clear()
        self._pending.clear()
        for key, path in (state or {}).items():
            self._relative[key] = bool(path["relative"])
            self._knots[key] = [_Knot(k["t"], np.asarray(k["ids"], dtype=np.int64),
                                      np.asarray(k["values"], dtype=np.float64).reshape(-1, 2))
                                for k in path["knots"]]
