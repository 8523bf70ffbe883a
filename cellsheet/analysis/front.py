"""Roughness of the front: its profile along y, its width and its fingers.

The strip is periodic in y and the sheet grows towards +x. The front profile h(y) is the
largest x of the cells in each bin of y (``bin_width`` µm; the strip's height is split into
round(height / bin_width) equal bins). From it:

- the **width** W = sqrt(⟨(h - ⟨h⟩)²⟩) over the bins, the interface width of a rough front
  (a straight front has W ≈ 0, one digitated by fingers of length ℓ has W of order ℓ);
- the **base** h₀ = the median of h, the level of the front between the fingers;
- the **fingers**: the maximal runs of adjacent bins (periodically in y) where h > h₀ +
  ``min_length``; each finger's length is max h - h₀ over its run (µm), its tip the y of that
  maximum, its width the run's extent (bins × bin width).

``front_roughness(positions, height)`` computes it for one configuration (a frame's
``position`` and the file's ``height``, or ``sim.tissue.position`` and
``sim.boundary.height``); ``FrontRoughnessSeries`` is an observer rule that records it during
a run.
"""

from __future__ import annotations

import attrs
import numpy as np

from ..hooks import Rule, hookimpl

BIN_WIDTH = 5.0  # µm, about two cell diameters of the reference sheet
MIN_LENGTH = 10.0  # µm: a protrusion shorter than this above the base is no finger


@attrs.frozen
class Finger:
    tip: float  # y of its tip, µm
    length: float  # max h - base, µm
    width: float  # extent along y, µm


@attrs.frozen
class FrontRoughness:
    y: np.ndarray  # (B,) bin centres, µm
    h: np.ndarray  # (B,) front position per bin (largest x), µm
    mean: float  # ⟨h⟩, µm
    width: float  # W = std of h, µm
    base: float  # median of h, µm
    fingers: tuple  # Finger, ordered by tip

    @property
    def count(self) -> int:
        return len(self.fingers)

    @property
    def lengths(self) -> np.ndarray:
        return np.array([f.length for f in self.fingers], dtype=float)


def front_profile(positions, height: float, bin_width: float = BIN_WIDTH):
    """(y, h): bin centres along y and the largest x in each bin. A bin without cells gets
    the value of the nearest bin that has some (periodically); no cells at all is a
    ValueError."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    if not len(pos):
        raise ValueError("front_profile: no cells")
    if not (height > 0 and bin_width > 0):
        raise ValueError(f"front_profile: height ({height}) and bin_width ({bin_width}) "
                         f"must be positive")
    nbins = max(int(round(height / bin_width)), 1)
    edge = height / nbins
    b = np.clip((np.mod(pos[:, 1], height) // edge).astype(np.int64), 0, nbins - 1)
    h = np.full(nbins, -np.inf)
    np.maximum.at(h, b, pos[:, 0])
    empty = ~np.isfinite(h)
    if empty.any():
        full = np.flatnonzero(~empty)
        for k in np.flatnonzero(empty):
            d = np.abs(full - k)
            d = np.minimum(d, nbins - d)
            h[k] = h[full[np.argmin(d)]]
    return (np.arange(nbins) + 0.5) * edge, h


def _runs(above: np.ndarray) -> list[np.ndarray]:
    """Maximal runs of True in a periodic boolean array, as arrays of indices."""
    n = len(above)
    if above.all():
        return [np.arange(n)]
    start = int(np.flatnonzero(~above)[0])  # rotate so no run wraps
    order = (np.arange(n) + start) % n
    runs, cur = [], []
    for k in order:
        if above[k]:
            cur.append(k)
        elif cur:
            runs.append(np.array(cur))
            cur = []
    if cur:
        runs.append(np.array(cur))
    return runs


def front_roughness(positions, height: float, *, bin_width: float = BIN_WIDTH,
                    min_length: float = MIN_LENGTH) -> FrontRoughness:
    """The front's profile, width, base and fingers (see the module's docstring)."""
    y, h = front_profile(positions, height, bin_width)
    base = float(np.median(h))
    edge = height / len(h)
    fingers = []
    for run in _runs(h > base + min_length):
        top = run[int(np.argmax(h[run]))]
        fingers.append(Finger(tip=float(y[top]), length=float(h[top] - base),
                              width=float(len(run) * edge)))
    fingers.sort(key=lambda f: f.tip)
    return FrontRoughness(y=y, h=h, mean=float(h.mean()), width=float(h.std()), base=base,
                          fingers=tuple(fingers))


class FrontRoughnessSeries(Rule):
    """Observer: ``series`` gets (time in hr, FrontRoughness) every ``every`` steps (and at
    the first and last state)::

        rough = FrontRoughnessSeries(every=100)
        cellsheet.Simulation(scene, observers=[rough]).run()
        widths = [r.width for _, r in rough.series]
    """

    name = "front_roughness"
    reads = frozenset({"position"})

    def __init__(self, params=None, *, every: int = 100, bin_width: float = BIN_WIDTH,
                 min_length: float = MIN_LENGTH):
        super().__init__(params)
        self.every = int(every)
        self.bin_width, self.min_length = float(bin_width), float(min_length)
        self.series: list[tuple[float, FrontRoughness]] = []

    @hookimpl
    def cellsheet_observe(self, sim, tissue):
        self.series.append((sim.time, front_roughness(
            tissue.position, sim.boundary.height, bin_width=self.bin_width,
            min_length=self.min_length)))
