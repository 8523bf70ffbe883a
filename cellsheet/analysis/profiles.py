"""Profiles over the normalised position along the sheet (paper: "Different kind of averaging").

x_norm = (x − x_min_cells) / (x_max_cells − x_min_cells), 0 at the rear cell and 1 at the
front cell (particle positions); ten bins of width 0.1, bin = min(floor(10 x_norm), 9), so the
front cell is in the last bin. Each bin spans the full height of the strip. A bin without
cells has N(x) = 0 and NaN means.
"""

from __future__ import annotations

import attrs
import numpy as np

NBINS = 10


def normalised_x(x) -> np.ndarray:
    """(x − min x) / (max x − min x) over the given cells; all zeros when they share one x."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return x.copy()
    lo, hi = x.min(), x.max()
    if hi <= lo:
        return np.zeros_like(x)
    return (x - lo) / (hi - lo)


def bin_index(x_norm, nbins: int = NBINS) -> np.ndarray:
    """Bin of each normalised position: min(floor(nbins · x_norm), nbins − 1), clipped at 0."""
    b = np.floor(np.asarray(x_norm, dtype=np.float64) * nbins).astype(np.int64)
    return np.clip(b, 0, nbins - 1)


def bin_centres(nbins: int = NBINS) -> np.ndarray:
    """Centre of each bin in normalised x: (k + 1/2) / nbins."""
    return (np.arange(nbins) + 0.5) / nbins


def binned_count(bins, nbins: int = NBINS, mask=None) -> np.ndarray:
    """Number of cells in each bin (only those where ``mask`` is true, if given)."""
    bins = np.asarray(bins)
    if mask is not None:
        bins = bins[np.asarray(mask, dtype=bool)]
    return np.bincount(bins, minlength=nbins)[:nbins]


def binned_mean(bins, values, nbins: int = NBINS) -> np.ndarray:
    """Mean of ``values`` over the cells of each bin; NaN in empty bins (NaN values ignored)."""
    bins = np.asarray(bins)
    values = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(values)
    n = np.bincount(bins[ok], minlength=nbins)[:nbins].astype(np.float64)
    s = np.bincount(bins[ok], weights=values[ok], minlength=nbins)[:nbins]
    out = np.full(nbins, np.nan)
    np.divide(s, n, out=out, where=n > 0)
    return out


@attrs.frozen
class Profiles:
    """Binned profiles of one configuration; every array has one value per bin."""

    x: np.ndarray  # bin centres, normalised x
    count: np.ndarray  # N(x)
    area: np.ndarray  # A(x), µm²
    hexatic: np.ndarray  # |γ6(x)|
    n_plus: np.ndarray  # N+(x): cells with s = 6 − z > 0
    n_minus: np.ndarray  # N−(x): cells with s < 0
    p_plus: np.ndarray  # P(s+)(x) = N+(x) / N(x)
    p_minus: np.ndarray  # P(s−)(x) = N−(x) / N(x)
    speed: np.ndarray  # mean |v| per bin, µm/hr
    # the same fractions without the ghost-bordered outermost rows (the inset of the paper's
    # Fig. 5D leaves those out): N±(x) and N(x) counted over cells touching no ghost
    inner_count: np.ndarray = None
    inner_p_plus: np.ndarray = None
    inner_p_minus: np.ndarray = None
    motility: np.ndarray = None  # mean |m| per bin


def profiles(snapshot, nbins: int = NBINS) -> Profiles:
    """A(x), |γ6(x)|, N±(x), P(s±)(x) and the speed profile of a ``Snapshot``."""
    b = bin_index(normalised_x(snapshot.position[:, 0]), nbins)
    count = binned_count(b, nbins)
    s = snapshot.charge
    n_plus = binned_count(b, nbins, s > 0)
    n_minus = binned_count(b, nbins, s < 0)
    p_plus = np.full(nbins, np.nan)
    p_minus = np.full(nbins, np.nan)
    np.divide(n_plus, count, out=p_plus, where=count > 0)
    np.divide(n_minus, count, out=p_minus, where=count > 0)
    inner = ~np.asarray(snapshot.ghost_contact, dtype=bool)
    inner_count = binned_count(b, nbins, inner)
    inner_p_plus = np.full(nbins, np.nan)
    inner_p_minus = np.full(nbins, np.nan)
    np.divide(binned_count(b, nbins, inner & (s > 0)), inner_count, out=inner_p_plus,
              where=inner_count > 0)
    np.divide(binned_count(b, nbins, inner & (s < 0)), inner_count, out=inner_p_minus,
              where=inner_count > 0)
    m = snapshot.motility
    return Profiles(x=bin_centres(nbins), count=count, area=binned_mean(b, snapshot.area, nbins),
                    hexatic=binned_mean(b, snapshot.hexatic, nbins), n_plus=n_plus,
                    n_minus=n_minus, p_plus=p_plus, p_minus=p_minus,
                    speed=binned_mean(b, snapshot.speed, nbins), inner_count=inner_count,
                    inner_p_plus=inner_p_plus, inner_p_minus=inner_p_minus,
                    motility=binned_mean(b, np.hypot(m[:, 0], m[:, 1]), nbins))
