"""Ensemble averages ⟨·⟩ over independent runs (paper: "Different kind of averaging") and the
spread between runs.

Each run contributes one array (e.g. a profile A(x) or a time series v̄(t)); the mean over
runs is taken per element, ignoring runs where the element is NaN (an empty bin, a run that
ended earlier). The spread is the sample standard deviation between runs (ddof = 1) and the
standard error std / √n, n the number of runs with a value; both are NaN with fewer than two.
"""

from __future__ import annotations

import attrs
import numpy as np


@attrs.frozen
class EnsembleStats:
    mean: np.ndarray
    std: np.ndarray  # between runs, ddof = 1
    sem: np.ndarray  # std / sqrt(n)
    n: np.ndarray  # runs contributing to each element


def ensemble_stats(arrays) -> EnsembleStats:
    """⟨·⟩, standard deviation and standard error over the first axis (runs)."""
    a = np.asarray([np.asarray(x, dtype=np.float64) for x in arrays], dtype=np.float64)
    if a.ndim == 0 or a.shape[0] == 0:
        raise ValueError("ensemble_stats needs at least one run")
    ok = np.isfinite(a)
    n = ok.sum(axis=0)
    filled = np.where(ok, a, 0.0)
    mean = np.full(n.shape, np.nan)
    np.divide(filled.sum(axis=0), n, out=mean, where=n > 0)
    dev = np.where(ok, a - mean, 0.0)
    var = np.full(n.shape, np.nan)
    np.divide((dev ** 2).sum(axis=0), n - 1, out=var, where=n > 1)
    std = np.sqrt(var)
    sem = np.full(n.shape, np.nan)
    np.divide(std, np.sqrt(n), out=sem, where=n > 1)
    return EnsembleStats(mean=mean, std=std, sem=sem, n=n)


def on_common_times(series, *, decimals: int = 9):
    """Align per-run time series on the union of their times.

    ``series``: iterable of (time, values). Returns (times, (runs, T) array) with NaN where a
    run has no value at a time."""
    series = [(np.round(np.asarray(t, dtype=np.float64), decimals), np.asarray(v, np.float64))
              for t, v in series]
    times = np.unique(np.concatenate([t for t, _ in series])) if series else np.empty(0)
    out = np.full((len(series), len(times)), np.nan)
    for k, (t, v) in enumerate(series):
        out[k, np.searchsorted(times, t)] = v
    return times, out


def histogram_stats(samples, bins, *, density: bool = True, fraction: bool = False
                    ) -> tuple[np.ndarray, EnsembleStats]:
    """Histogram of each run's samples on common ``bins``, then ``ensemble_stats`` per bin.

    ``density``: each run's histogram integrates to 1; ``fraction`` (instead): each run's
    counts sum to 1. A run without samples gives NaN then. Returns (bin edges, stats)."""
    edges = np.asarray(bins, dtype=np.float64)
    hists = []
    for s in samples:
        s = np.asarray(s, dtype=np.float64)
        s = s[np.isfinite(s)]
        h, _ = np.histogram(s, bins=edges)
        h = h.astype(np.float64)
        if fraction or density:
            if h.sum():
                h = h / (h.sum() * (1.0 if fraction else np.diff(edges)))
            else:
                h = np.full(len(h), np.nan)
        hists.append(h)
    return edges, ensemble_stats(hists)
