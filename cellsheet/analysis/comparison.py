"""The paper against cellsheet: every result of Too et al. that docs/results.md compares, as a
metric computed from ensembles, next to the paper's value (``PAPER``).

Conventions shared by every metric (docs/results.md repeats them):

- **Profiles** are the ten-bin profiles of ``profiles`` (bin centres x = 0.05 … 0.95).
  *Bulk* = the bins whose centre lies in x ∈ [0.1, 0.5] (bins 1–4, centres 0.15 … 0.45);
  *front* = the last bin (x ∈ [0.9, 1]); *near front* = the bin before it (x ∈ [0.8, 0.9)).
- **Time windows** are stated for a run of T = 100 hr (the paper's 10⁴ steps): profiles are
  averaged over the profile times t ≥ 20 hr, the steady speed is the mean over 20–100 hr, the
  early peak the maximum over 0–20 hr, the border speed the slope of x_b(t) for t ≥ 10 hr.
  A shorter run (a test) scales every window by T/100 hr, T = its last frame time
  (``Windows.for_length``).
- **Ensemble value** = the mean over runs of the per-run value; the spread is the standard
  deviation between runs (ddof = 1) with n the number of runs. Metrics that compare two
  conditions (R_d, β, κ) are computed per pair of runs with the same seed (the ensembles
  give run k of every condition the same seed) and averaged over the n pairs.
- **Flag**: ``agrees`` when the ensemble value meets the row's stated criterion, ``differs``
  when it does not, ``n/a`` when the inputs lack the conditions (or frames) the row needs.

Per-run metrics are plain functions of arrays (tested on hand-made inputs in
tests/test_comparison.py); ``comparison_table`` assembles the rows from conditions of runs
(``ConditionRuns``), and ``write_table`` writes them as Markdown and CSV.
"""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path

import attrs
import numpy as np

from .profiles import NBINS, bin_centres, bin_index, normalised_x
from .series import border_speed

REFERENCE_LENGTH = 100.0  # hr: the paper's runs (10⁴ steps of 0.01 hr)
BULK = (0.1, 0.5)  # normalised x: bins whose centre lies in this range are the bulk
BOUNDARY_LAYER_EXCESS = 0.5  # the boundary layer starts where A(x) > (1 + 0.5) × bulk mean
REFERENCE_SCENE = {"rules.area_gate.R_d": 5.2, "rules.alignment.beta": 0.16}
R_D = "rules.area_gate.R_d"
BETA = "rules.alignment.beta"


# -- the paper's values ----------------------------------------------------------------------
@attrs.frozen
class PaperValue:
    quantity: str  # what is measured (the row's name)
    value: str  # the paper's value, as the paper states it
    source: str  # where in the paper
    criterion: str  # when we say our value agrees


PAPER: dict[str, PaperValue] = {
    "mean_area_t0": PaperValue(
        "⟨Ā⟩ at t = 0 (µm²)", "≈ 7.1", "Results, first paragraph",
        "within ±5 % of 7.1"),
    "area_ratio": PaperValue(
        "front/bulk area ratio A(front)/A(bulk), largest over t = 20–100 hr",
        "up to ≈ 5", "Results (Fig. 2D–F text)", "within ±40 % of 5 (3–7)"),
    "boundary_layer": PaperValue(
        "boundary-layer start: first x where ⟨A(x)⟩ > 1.5 × bulk mean",
        "≈ 0.6 (“beyond ~60 % of the sheet length”)", "Results (Fig. 2D–F text)",
        "within ±0.15 of 0.6"),
    "hexatic_peak": PaperValue(
        "x of the maximum of ⟨|γ6(x)|⟩", "x ≈ 0.1–0.3", "Results (Fig. 2G–I text)",
        "in [0.05, 0.35] (0.1–0.3 widened by half a bin)"),
    "hexatic_drop": PaperValue(
        "fall of ⟨|γ6(x)|⟩ from its peak to the front bin",
        "decreases progressively to its minimum near the front", "Results (Fig. 2G–I text)",
        "≥ 0.1, and the front bin is the lowest of bins 1–9"),
    "steady_speed": PaperValue(
        "steady ⟨v̄⟩: mean over 20–100 hr (µm/hr)", "2–3 after ≈ 20 hr",
        "Results (Fig. 3D text)", "in [2, 3]"),
    "speed_drift": PaperValue(
        "steadiness: ⟨v̄⟩ over 80–100 hr / over 20–40 hr", "≈ 1 (steady after ≈ 20 hr)",
        "Results (Fig. 3D text)", "within ±20 % of 1"),
    "speed_peak": PaperValue(
        "early peak of ⟨v̄⟩: max over 0–20 hr (µm/hr)",
        "rises sharply, peaks, then decays to the steady value", "Results (Fig. 3D text)",
        "≥ 1.1 × the steady ⟨v̄⟩"),
    "speed_peak_time": PaperValue(
        "time of the early peak (hr)", "early (during the initial equilibration, < 20 hr)",
        "Results (Fig. 3D text)", "inside (0, 20) hr, not at its end"),
    "border_speed": PaperValue(
        "border speed: slope of x_b(t) for t ≥ 10 hr (µm/hr)", "≈ 2.5",
        "Results (Fig. 3E, H text)", "within ±20 % of 2.5 (2.0–3.0)"),
    "rd_growth": PaperValue(
        "R_d: (N_t(100) at smallest R_d − at largest) / at largest",
        "> 0: N_t grows faster for smaller R_d", "Results (Fig. 3C text)",
        "⟨N_t(100)⟩ strictly decreasing in R_d"),
    "rd_area": PaperValue(
        "R_d: relative change of bulk ⟨A⟩ (t ≥ 20 hr), largest vs smallest R_d",
        "≈ 0: R_d “does not significantly alter” ⟨A(x)⟩", "Results (Fig. 2D–F text)",
        "|change| ≤ 20 %"),
    "beta_speed": PaperValue(
        "β: relative change of steady ⟨v̄⟩, largest vs smallest β",
        "< 0: larger β “strongly reduces” ⟨v̄⟩", "Results (Fig. 3G text)", "≤ −10 %"),
    "beta_border": PaperValue(
        "β: relative change of x_b(100 hr), largest vs smallest β",
        "≈ 0: x_b “largely insensitive to β”", "Results (Fig. 3H text)", "|change| ≤ 10 %"),
    "kappa0_bulk_migration": PaperValue(
        "κ = 0: net migration of bulk cells, steady mean v_x (A < 27.8 µm², 20–100 hr) / the "
        "full model's", "≈ 0: bulk migration “essentially abolished”", "Results; SI Fig. 5",
        "≤ 0.3"),
    "kappa0_area": PaperValue(
        "κ = 0: largest relative difference of ⟨A(x)⟩ (t ≥ 20 hr) from the full model",
        "≈ 0: profiles “closely resemble” the full model's", "Results; SI Fig. 5",
        "≤ 0.25"),
    "kappa0_hexatic": PaperValue(
        "κ = 0: largest difference of ⟨|γ6(x)|⟩ (t ≥ 20 hr) from the full model",
        "≈ 0: profiles “closely resemble” the full model's", "Results; SI Fig. 5",
        "≤ 0.1"),
    "polarity_ratio": PaperValue(
        "mean |p| of peripheral / bulk cells at t = 100 hr",
        "> 1: peripheral cells clearly more polarised", "Results (Fig. 4C, D text)",
        "≥ 1.5"),
    "director_bulk": PaperValue(
        "bulk director uniformity R = |⟨e^{2iθ}⟩| at t = 100 hr",
        "≈ 0: “near uniform angular distribution”", "Results (Fig. 4E, F text)", "≤ 0.1"),
    "director_front": PaperValue(
        "peripheral director forward alignment ⟨cos 2θ⟩ at t = 100 hr",
        "> 0, small: “slightly peaked in the forward direction”",
        "Results (Fig. 4E, F text)", "≥ 0.05 and mean axis |θ̄| ≤ 30°"),
    "defects_bulk": PaperValue(
        "defect fraction P(s ≠ 0) in the bulk (t ≥ 20 hr)", "≈ 0.10",
        "Results (Fig. 5D, E text)", "within ±0.05 of 0.10"),
    "defects_near_front": PaperValue(
        "defect fraction P(s ≠ 0) near the front, x ∈ [0.8, 0.9)", "≈ 0.20",
        "Results (Fig. 5D, E text)", "within ±0.10 of 0.20"),
    "defects_front": PaperValue(
        "defect fraction P(s ≠ 0) in the front bin, x ∈ [0.9, 1]", "≈ 0.20",
        "Results (Fig. 5D, E text)", "within ±0.10 of 0.20"),
    "defects_near_front_inner": PaperValue(
        "defect fraction near the front, x ∈ [0.8, 0.9), without the ghost-bordered outermost "
        "row", "≈ 0.20", "Results (Fig. 5D inset, which leaves the boundary rows out)",
        "within ±0.10 of 0.20"),
    "defects_front_inner": PaperValue(
        "defect fraction in the front bin without the ghost-bordered outermost row", "≈ 0.20",
        "Results (Fig. 5D inset)", "within ±0.10 of 0.20"),
    "defect_growth": PaperValue(
        "N± growth: number of defects at t = 100 hr / at t = 20 hr",
        "increases moderately with time", "Results (Fig. 5B, C text)", "in (1, 3]"),
    "speed_contrast": PaperValue(
        "peripheral / bulk mean speed, steady (20–100 hr)",
        "peripheral cells “significantly faster than bulk cells”", "Results (Fig. 3A text)",
        "≥ 1.5"),
    "motility_contrast": PaperValue(
        "peripheral / bulk mean |m|, steady (20–100 hr)",
        "no clear front–bulk separation of the motility field", "Results (Fig. 3B text)",
        "in [0.67, 1.5]"),
    "rd_speed": PaperValue(
        "R_d: relative change of steady ⟨v̄⟩, largest vs smallest R_d",
        "≈ 0: “little effect on the mean speed”", "Results (Fig. 3D text)", "|change| ≤ 20 %"),
    "rd_border": PaperValue(
        "R_d: relative change of x_b(100 hr), largest vs smallest R_d",
        "“varies only modestly across division thresholds”", "Results (Fig. 3E text)",
        "|change| ≤ 20 %"),
    "beta_population": PaperValue(
        "β: relative change of N_t(100 hr), largest vs smallest β",
        "≈ 0: “little effect on population size”", "Results (Fig. 3F text)",
        "|change| ≤ 10 %"),
    "low_density": PaperValue(
        "lower initial density: front/bulk area ratio and fall of ⟨|γ6(x)|⟩",
        "“a consistent morphology trend”", "Results (first paragraph); SI",
        "area ratio ≥ 2 and |γ6| fall ≥ 0.1"),
    "division_peak": PaperValue(
        "x where births per unit area over the run peak",
        "at the periphery–bulk interface", "Discussion (first limitation)",
        "the ensemble-mean rate peaks in neither the first nor the last bin, within ±0.2 of "
        "our boundary-layer start"),
}


# -- time windows ----------------------------------------------------------------------------
@attrs.frozen
class Windows:
    """The time windows of the metrics for runs of length ``length`` hr (stated for 100 hr)."""

    length: float = REFERENCE_LENGTH

    @classmethod
    def for_length(cls, t_end: float) -> Windows:
        """Windows of the paper for runs reaching 100 hr; scaled by t_end/100 for shorter runs."""
        return cls(float(min(REFERENCE_LENGTH, t_end)) if t_end > 0 else REFERENCE_LENGTH)

    def _at(self, hours: float) -> float:
        return hours * self.length / REFERENCE_LENGTH

    @property
    def profiles_from(self) -> float:  # 20 hr
        return self._at(20.0)

    @property
    def steady(self) -> tuple[float, float]:  # 20–100 hr
        return self._at(20.0), self._at(100.0)

    @property
    def early(self) -> tuple[float, float]:  # 0–20 hr
        return 0.0, self._at(20.0)

    @property
    def drift(self) -> tuple[tuple[float, float], tuple[float, float]]:  # 20–40 vs 80–100 hr
        return (self._at(20.0), self._at(40.0)), (self._at(80.0), self._at(100.0))

    @property
    def border_from(self) -> float:  # 10 hr
        return self._at(10.0)

    @property
    def end(self) -> float:  # 100 hr
        return self.length


# -- per-run metrics on arrays ---------------------------------------------------------------
def bulk_bins(nbins: int = NBINS) -> np.ndarray:
    """Indices of the bulk bins: centres in x ∈ [0.1, 0.5] (1, 2, 3, 4 for ten bins)."""
    c = bin_centres(nbins)
    return np.flatnonzero((c >= BULK[0] - 1e-12) & (c <= BULK[1] + 1e-12))


def bulk_mean(profile) -> float:
    """Mean of a ten-bin profile over the bulk bins (NaN bins skipped)."""
    p = np.asarray(profile, dtype=np.float64)
    v = p[bulk_bins(len(p))]
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def front_value(profile) -> float:
    """The last bin (x ∈ [0.9, 1])."""
    return float(np.asarray(profile, dtype=np.float64)[-1])


def area_ratio(area_profile) -> float:
    """A(front) / mean A over the bulk bins."""
    b = bulk_mean(area_profile)
    return front_value(area_profile) / b if b > 0 else math.nan


def boundary_layer_start(area_profile, excess: float = BOUNDARY_LAYER_EXCESS) -> float:
    """The first normalised x (beyond the rear bin) where A(x) exceeds the bulk mean by
    ``excess`` (50 %): searching bins 1, 2, … for the first A_k > (1 + excess)·bulk, the
    crossing is interpolated linearly between the centres of bins k − 1 and k (the paper's
    piecewise-linear curve); x_1 if bin 1 already exceeds it; NaN if no bin does."""
    a = np.asarray(area_profile, dtype=np.float64)
    thr = (1.0 + excess) * bulk_mean(a)
    if not np.isfinite(thr):
        return math.nan
    x = bin_centres(len(a))
    for k in range(1, len(a)):
        if np.isfinite(a[k]) and a[k] > thr:
            prev = a[k - 1]
            if k == 1 or not np.isfinite(prev) or prev >= thr:
                return float(x[k])
            return float(x[k - 1] + (thr - prev) / (a[k] - prev) * (x[k] - x[k - 1]))
    return math.nan


def profile_peak(profile) -> float:
    """Bin centre of the largest value of a profile (NaN bins skipped; NaN if none)."""
    p = np.asarray(profile, dtype=np.float64)
    if not np.isfinite(p).any():
        return math.nan
    return float(bin_centres(len(p))[int(np.nanargmax(p))])


def profile_drop(profile) -> float:
    """Largest value of a profile minus its front bin."""
    p = np.asarray(profile, dtype=np.float64)
    return float(np.nanmax(p) - p[-1]) if np.isfinite(p).any() else math.nan


def front_is_lowest(profile) -> bool:
    """True when the front bin is the lowest of bins 1 … 9 (the rear bin 0 aside)."""
    p = np.asarray(profile, dtype=np.float64)[1:]
    return bool(np.isfinite(p[-1]) and p[-1] <= np.nanmin(p))


def window_mean(time, values, lo: float, hi: float) -> float:
    """Mean of the values at lo ≤ t ≤ hi (NaN values skipped)."""
    t = np.asarray(time, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    sel = (t >= lo - 1e-9) & (t <= hi + 1e-9) & np.isfinite(v)
    return float(v[sel].mean()) if sel.any() else math.nan


def window_peak(time, values, lo: float, hi: float) -> tuple[float, float]:
    """(largest value, its time) at lo ≤ t ≤ hi."""
    t = np.asarray(time, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    sel = np.flatnonzero((t >= lo - 1e-9) & (t <= hi + 1e-9) & np.isfinite(v))
    if not sel.size:
        return math.nan, math.nan
    k = sel[int(np.argmax(v[sel]))]
    return float(v[k]), float(t[k])


def value_at(time, values, t: float) -> float:
    """The value at the stored time nearest to t."""
    tt = np.asarray(time, dtype=np.float64)
    if not tt.size:
        return math.nan
    return float(np.asarray(values, dtype=np.float64)[int(np.argmin(np.abs(tt - t)))])


@attrs.frozen
class DirectorStats:
    """Circular statistics of nematic angles θ (degrees, from the x axis) through 2θ."""

    n: int
    resultant: float  # R = |⟨e^{2iθ}⟩|: 0 for a uniform distribution, 1 for all parallel
    mean_axis: float  # θ̄ = ½ arg⟨e^{2iθ}⟩, degrees in [−90, 90]
    forward: float  # ⟨cos 2θ⟩: +1 all along x (forward), −1 all along y, 0 uniform


def director_stats(angle_deg) -> DirectorStats:
    """R, θ̄ and ⟨cos 2θ⟩ of a set of director angles (NaN skipped)."""
    a = np.deg2rad(np.asarray(angle_deg, dtype=np.float64))
    a = a[np.isfinite(a)]
    if not a.size:
        return DirectorStats(0, math.nan, math.nan, math.nan)
    z = np.exp(2j * a).mean()
    axis = 0.5 * math.degrees(math.atan2(z.imag, z.real))
    return DirectorStats(int(a.size), float(abs(z)), float(axis), float(z.real))


def polarity_ratio(magnitude, peripheral) -> float:
    """Mean |p| of the peripheral cells over the mean |p| of the bulk cells."""
    m = np.asarray(magnitude, dtype=np.float64)
    per = np.asarray(peripheral, dtype=bool)
    ok = np.isfinite(m)
    if not (ok & per).any() or not (ok & ~per).any():
        return math.nan
    b = m[ok & ~per].mean()
    return float(m[ok & per].mean() / b) if b > 0 else math.nan


def defect_fraction(p_plus, p_minus) -> np.ndarray:
    """P(s ≠ 0)(x) = P(s⁺)(x) + P(s⁻)(x) per bin."""
    return np.asarray(p_plus, dtype=np.float64) + np.asarray(p_minus, dtype=np.float64)


@attrs.frozen
class Births:
    """Births over a run, binned over the normalised x of the frame that first holds them."""

    count: np.ndarray  # births per bin
    area_time: np.ndarray  # Σ over frame intervals of the bin's tissue area × Δt, µm² hr
    total: int

    @property
    def rate(self) -> np.ndarray:
        """Births per unit area and time, 1/(µm² hr); NaN where the bin had no area."""
        out = np.full(len(self.count), np.nan)
        np.divide(self.count, self.area_time, out=out, where=self.area_time > 0)
        return out


def births(frames, nbins: int = NBINS, t_min: float = -math.inf,
           t_max: float = math.inf) -> Births:
    """Births from consecutive frames. ``frames``: iterable of (time, ids, x, area) in time
    order. A cell is born in the interval (t_{k−1}, t_k] when its id is in frame k but not in
    frame k − 1 (a division keeps the mother's id and gives the daughter a new one); it is
    binned at its normalised x in frame k. Each interval adds its frame-k tissue area per bin
    × (t_k − t_{k−1}) to ``area_time``. Only intervals with t_min < t_k ≤ t_max count."""
    count = np.zeros(nbins)
    area_time = np.zeros(nbins)
    prev_ids, prev_t = None, None
    for t, ids, x, area in frames:
        ids = np.asarray(ids)
        if prev_ids is not None and t_min < t <= t_max + 1e-9:
            b = bin_index(normalised_x(x), nbins)
            new = ~np.isin(ids, prev_ids)
            count += np.bincount(b[new], minlength=nbins)[:nbins]
            area_time += np.bincount(b, weights=np.asarray(area, np.float64),
                                     minlength=nbins)[:nbins] * (t - prev_t)
        prev_ids, prev_t = ids, float(t)
    return Births(count, area_time, int(count.sum()))


def run_births(run, nbins: int = NBINS) -> Births:
    """``births`` of a ``RunFile`` (ids, x and areas of every stored frame)."""
    h5 = run.h5
    offset = h5["frames/offset"][:]
    count = h5["frames/count"][:]
    rows = int(offset[-1] + count[-1]) if len(count) else 0
    ids = h5["cells/id"][:rows]
    x = h5["cells/position"][:rows, 0]
    area = h5["cells/area"][:rows]
    times = h5["frames/time"][:]
    frames = ((times[k], ids[o:o + c], x[o:o + c], area[o:o + c])
              for k, (o, c) in enumerate(zip(offset, count)))
    return births(frames, nbins)


def division_peak(b: Births) -> float:
    """Bin centre where births per unit area peak; NaN without births."""
    if b.total == 0:
        return math.nan
    return profile_peak(b.rate)


# -- one run's summary -----------------------------------------------------------------------
def mean_profile(profiles: dict, field: str, t_from: float) -> np.ndarray:
    """Per-bin mean of a profile field over the profile times t ≥ t_from (all times if none
    is); ``profiles``: time → ``Profiles``."""
    times = sorted(profiles)
    use = [t for t in times if t >= t_from - 1e-9] or times
    return np.nanmean(np.array([getattr(profiles[t], field) for t in use], dtype=np.float64),
                      axis=0)


def run_metrics(rd, w: Windows) -> dict:
    """Every per-run value of the table. ``rd`` has ``series`` (a ``TimeSeries``),
    ``profiles`` (time → ``Profiles``), ``polarity`` (dict of magnitude, angle, peripheral, or
    None) and ``births`` (``Births`` or None)."""
    s = rd.series
    m: dict = {"mean_area_t0": float(s.mean_area[0]) if len(s.mean_area) else math.nan}
    prof_times = [t for t in sorted(rd.profiles) if t >= w.profiles_from - 1e-9]
    with np.errstate(invalid="ignore", divide="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ratios = [area_ratio(rd.profiles[t].area) for t in prof_times]
            m["area_ratio"] = float(np.nanmax(ratios)) if np.isfinite(ratios).any() else math.nan
            area = mean_profile(rd.profiles, "area", w.profiles_from) if rd.profiles else None
            hexa = mean_profile(rd.profiles, "hexatic", w.profiles_from) if rd.profiles else None
            pdef = None
            if rd.profiles:
                pdef = np.nanmean(np.array(
                    [defect_fraction(rd.profiles[t].p_plus, rd.profiles[t].p_minus)
                     for t in (prof_times or sorted(rd.profiles))]), axis=0)
    nan_prof = np.full(NBINS, np.nan)
    area = nan_prof if area is None else area
    hexa = nan_prof if hexa is None else hexa
    pdef = nan_prof if pdef is None else pdef
    m["area_profile"], m["hexatic_profile"], m["defect_profile"] = area, hexa, pdef
    m["boundary_layer"] = boundary_layer_start(area)
    m["bulk_area"] = bulk_mean(area)
    m["hexatic_peak"] = profile_peak(hexa)
    m["hexatic_drop"] = profile_drop(hexa)
    m["steady_speed"] = window_mean(s.time, s.mean_speed, *w.steady)
    (a0, a1), (b0, b1) = w.drift
    early, late = window_mean(s.time, s.mean_speed, a0, a1), window_mean(s.time, s.mean_speed,
                                                                          b0, b1)
    m["speed_drift"] = late / early if early > 0 else math.nan
    m["speed_peak"], m["speed_peak_time"] = window_peak(s.time, s.mean_speed, *w.early)
    m["speed_peak_excess"] = (m["speed_peak"] / m["steady_speed"]
                              if m["steady_speed"] > 0 else math.nan)
    m["border_speed"] = border_speed(s.time, s.border, t_min=w.border_from).slope
    m["n_end"] = value_at(s.time, s.n_cells, w.end)
    m["border_end"] = value_at(s.time, s.border, w.end)
    m["bulk_speed"] = window_mean(s.time, s.bulk_speed, *w.steady)
    pol = rd.polarity
    if pol is not None:
        per = np.asarray(pol["peripheral"], dtype=bool)
        m["polarity_ratio"] = polarity_ratio(pol["magnitude"], per)
        db = director_stats(np.asarray(pol["angle"])[~per])
        dp = director_stats(np.asarray(pol["angle"])[per])
        m["director_bulk"] = db.resultant
        m["director_bulk_forward"] = db.forward
        m["director_front"] = dp.forward
        m["director_front_axis"] = dp.mean_axis
        m["director_front_resultant"] = dp.resultant
        m["peripheral_cells"] = int(per.sum())
    for k in ("polarity_ratio", "director_bulk", "director_bulk_forward", "director_front",
              "director_front_axis", "director_front_resultant"):
        m.setdefault(k, math.nan)
    m.setdefault("peripheral_cells", 0)
    m["defects_bulk"] = bulk_mean(pdef)
    m["defects_near_front"] = float(pdef[-2])
    m["defects_front"] = float(pdef[-1])
    # the same without the ghost-bordered outermost rows (the inset of the paper's Fig. 5D)
    inner = nan_prof
    if rd.profiles and getattr(rd.profiles[sorted(rd.profiles)[0]], "inner_p_plus", None) \
            is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            inner = np.nanmean(np.array(
                [defect_fraction(rd.profiles[t].inner_p_plus, rd.profiles[t].inner_p_minus)
                 for t in (prof_times or sorted(rd.profiles))]), axis=0)
    m["inner_defect_profile"] = inner
    m["defects_bulk_inner"] = bulk_mean(inner)
    m["defects_near_front_inner"] = float(inner[-2])
    m["defects_front_inner"] = float(inner[-1])
    # N±: the number of defects (all cells) at the last profile time over the first (t ≥ 20)
    if len(prof_times) >= 2:
        first, last = rd.profiles[prof_times[0]], rd.profiles[prof_times[-1]]
        n0 = float(np.sum(first.n_plus) + np.sum(first.n_minus))
        n1 = float(np.sum(last.n_plus) + np.sum(last.n_minus))
        m["defect_growth"] = n1 / n0 if n0 > 0 else math.nan
    else:
        m["defect_growth"] = math.nan
    # kinematics by population (paper Fig. 3A, B): net migration of the bulk, and how much
    # faster (velocity) and how much more motile (|m|) the peripheral cells are
    def steady(values):
        return window_mean(s.time, values, *w.steady) if values is not None else math.nan

    m["bulk_vx"] = steady(getattr(s, "bulk_vx", None))
    per_v = steady(getattr(s, "peripheral_speed", None))
    bulk_v = steady(getattr(s, "bulk_speed", None))
    m["speed_contrast"] = per_v / bulk_v if bulk_v > 0 else math.nan
    per_m, bulk_m = (steady(getattr(s, "peripheral_motility", None)),
                     steady(getattr(s, "bulk_motility", None)))
    m["motility_contrast"] = per_m / bulk_m if bulk_m > 0 else math.nan
    b = getattr(rd, "births", None)
    m["division_peak"] = division_peak(b) if b is not None else math.nan
    m["births_rate"] = b.rate if b is not None else nan_prof
    m["births_total"] = b.total if b is not None else 0
    return m


# -- conditions ------------------------------------------------------------------------------
@attrs.define
class ConditionRuns:
    """One condition: its name (``family/cNN``), label, stored scene (a dict) and runs (each
    with ``seed`` and the attributes ``run_metrics`` reads)."""

    name: str
    label: str
    scene: dict
    runs: list


def dotted(scene: dict) -> dict:
    from ..scene import dotted_items

    return dotted_items(scene)


def kappa(scene: dict) -> float:
    """κ of a stored scene: 0 when the propulsion rule is absent or switched off."""
    p = scene.get("rules", {}).get("propulsion")
    if p is None or not p.get("enabled", True):
        return 0.0
    return float(p.get("kappa", 1.0))


_IGNORED = ("run.seed", "output.path")


def scene_distance(a: dict, b: dict, also_ignore=()) -> int:
    """Number of scene values (dotted keys) in which two scenes differ, seed and output path
    aside, and any key starting with one of ``also_ignore``."""
    la, lb = dotted(a), dotted(b)
    keys = {k for k in set(la) | set(lb)
            if k not in _IGNORED and not any(k.startswith(p) for p in also_ignore)}
    return sum(1 for k in keys if la.get(k) != lb.get(k))


def reference_condition(conds: list) -> ConditionRuns | None:
    """The paper's reference (κ ≠ 0, R_d = 5.2 µm, β = 0.16): the first such condition; else
    the first κ ≠ 0 condition; else the first."""
    if not conds:
        return None
    full = [c for c in conds if kappa(c.scene) != 0.0]
    for c in full:
        d = dotted(c.scene)
        if all(_close(d.get(k), v) for k, v in REFERENCE_SCENE.items()):
            return c
    return (full or conds)[0]


def _close(a, b) -> bool:
    try:
        return a is not None and abs(float(a) - float(b)) < 1e-9
    except (TypeError, ValueError):
        return False


def sweep_group(conds: list, key: str, reference=None) -> list:
    """κ ≠ 0 conditions that differ from each other only in ``key``, one per value, sorted by
    it: the largest such group (ties: the one holding ``reference``, then the first)."""
    full = [c for c in conds if kappa(c.scene) != 0.0 and key in dotted(c.scene)]
    best: list = []
    for c in full:
        group = [d for d in full if scene_distance(c.scene, d.scene, also_ignore=(key,)) == 0]
        by_value: dict = {}
        for d in group:
            by_value.setdefault(float(dotted(d.scene)[key]), d)
        g = [by_value[v] for v in sorted(by_value)]
        if len(g) > len(best) or (len(g) == len(best) and reference is not None
                                  and reference in g and reference not in best):
            best = g
    return best if len(best) >= 2 else []


def kappa_partner(conds: list, zero) -> ConditionRuns | None:
    """The full-model condition whose scene differs least from the κ = 0 condition ``zero``
    (the propulsion rule's own settings aside)."""
    full = [d for d in conds if kappa(d.scene) != 0.0]
    if not full:
        return None
    return min(full, key=lambda d: scene_distance(zero.scene, d.scene,
                                                  also_ignore=("rules.propulsion.",)))


# -- the table -------------------------------------------------------------------------------
@attrs.frozen
class Row:
    key: str
    quantity: str
    paper: str
    source: str
    criterion: str
    condition: str  # the condition(s) the value comes from
    mean: float
    std: float  # between runs (or run pairs), ddof = 1
    n: int  # runs (or run pairs)
    unit_format: str  # how to print mean and std
    detail: str  # further numbers (e.g. the per-condition values)
    flag: str  # "agrees", "differs", "n/a"

    @property
    def ours(self) -> str:
        if not np.isfinite(self.mean):
            return "—"
        f = self.unit_format
        s = f"{self.mean:{f}}"
        if self.n > 1 and np.isfinite(self.std):
            s += f" ± {self.std:{f}}"
        return s + f" (n = {self.n})"


def _stats(values) -> tuple[float, float, int]:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if not v.size:
        return math.nan, math.nan, 0
    std = float(v.std(ddof=1)) if v.size > 1 else math.nan
    return float(v.mean()), std, int(v.size)


def _pairs(a: list, b: list) -> list:
    """(a run's metrics, b run's metrics) for the seeds both conditions hold."""
    bs = {m["seed"]: m for m in b}
    return [(m, bs[m["seed"]]) for m in a if m["seed"] in bs]


def _rel(new: float, old: float) -> float:
    return (new - old) / old if old and np.isfinite(old) and np.isfinite(new) else math.nan


def comparison_table(conds: list, windows: Windows | None = None) -> tuple[list[Row], dict]:
    """Every row of ``PAPER`` from the conditions ``conds`` (``ConditionRuns``). Returns the
    rows and a dict describing what was used (reference and groups, windows)."""
    if windows is None:
        ends = [float(r.series.time[-1]) for c in conds for r in c.runs if len(r.series.time)]
        windows = Windows.for_length(min(ends) if ends else REFERENCE_LENGTH)
    w = windows
    metrics = {}
    for c in conds:
        ms = []
        for r in c.runs:
            m = run_metrics(r, w)
            m["seed"] = int(getattr(r, "seed", len(ms)))
            ms.append(m)
        metrics[c.name] = ms
    rows: list[Row] = []

    def name(c):
        return f"{c.name} ({c.label})"

    def add(key, mean, std, n, cond, ok, fmt=".2f", detail=""):
        p = PAPER[key]
        flag = "n/a" if ok is None or not np.isfinite(mean) else ("agrees" if ok else "differs")
        rows.append(Row(key, p.quantity, p.value, p.source, p.criterion, cond, mean, std, n,
                        fmt, detail, flag))

    def single(key, cond, ok_fn, fmt=".2f", detail_fn=None):
        if cond is None:
            add(key, math.nan, math.nan, 0, "—", None, fmt, "no condition")
            return
        mean, std, n = _stats(m[key] for m in metrics[cond.name])
        ok = ok_fn(mean) if np.isfinite(mean) else None
        add(key, mean, std, n, name(cond), ok, fmt, detail_fn(cond) if detail_fn else "")

    def ens(cond, key):
        return _stats(m[key] for m in metrics[cond.name])

    ref = reference_condition(conds)
    info = {"windows": w, "reference": ref.name if ref else None}

    single("mean_area_t0", ref, lambda v: abs(v - 7.1) <= 0.05 * 7.1)
    single("area_ratio", ref, lambda v: 3.0 <= v <= 7.0)
    single("boundary_layer", ref, lambda v: abs(v - 0.6) <= 0.15,
           detail_fn=lambda c: _undefined(metrics[c.name], "boundary_layer"))

    def hex_detail(c):
        prof = _mean_of_profiles(metrics[c.name], "hexatic_profile")
        return f"⟨|γ6(x)|⟩ = {_fmt_profile(prof)}" if prof is not None else ""

    single("hexatic_peak", ref, lambda v: 0.05 - 1e-9 <= v <= 0.35 + 1e-9, detail_fn=hex_detail)
    if ref is not None:
        prof = _mean_of_profiles(metrics[ref.name], "hexatic_profile")
        mean, std, n = ens(ref, "hexatic_drop")
        ok = (mean >= 0.1 and front_is_lowest(prof)) if np.isfinite(mean) else None
        det = (f"front bin lowest of bins 1–9: {'yes' if front_is_lowest(prof) else 'no'}"
               if prof is not None else "")
        add("hexatic_drop", mean, std, n, name(ref), ok, detail=det)
    else:
        single("hexatic_drop", None, None)
    single("steady_speed", ref, lambda v: 2.0 <= v <= 3.0)
    single("speed_drift", ref, lambda v: abs(v - 1.0) <= 0.2)
    if ref is not None:
        mean, std, n = ens(ref, "speed_peak")
        ex, ex_s, _ = ens(ref, "speed_peak_excess")
        ok = ex >= 1.1 if np.isfinite(ex) else None
        sd = "" if not np.isfinite(ex_s) else f" ± {ex_s:.2f}"
        add("speed_peak", mean, std, n, name(ref), ok,
            detail=f"peak / steady = {ex:.2f}{sd}")
        lo, hi = w.early
        mean, std, n = ens(ref, "speed_peak_time")
        ok = (lo < mean < hi - 1e-6 * max(hi, 1.0)) if np.isfinite(mean) else None
        add("speed_peak_time", mean, std, n, name(ref), ok, fmt=".1f")
    else:
        single("speed_peak", None, None)
        single("speed_peak_time", None, None)
    single("border_speed", ref, lambda v: 2.0 <= v <= 3.0)

    def sweep_change(key, g, param, symbol, metric, label, digits, criterion):
        """Row ``key``: the relative change of ``metric`` from the first to the last
        condition of the sweep ``g`` over ``param``, seed pair by seed pair, judged by
        ``criterion``; the detail lists each condition's ensemble value."""
        pairs = _pairs(metrics[g[0].name], metrics[g[-1].name])
        mean, std, n = _stats(_rel(b[metric], a[metric]) for a, b in pairs)
        det = f"{label}: " + "; ".join(
            f"{symbol} = {dotted(c.scene)[param]:g}: {v[0]:.{digits}f} ± {v[1]:.{digits}f}"
            for c, v in zip(g, (ens(c, metric) for c in g)))
        add(key, mean, std, n, _group_name(g, param),
            criterion(mean) if np.isfinite(mean) else None, fmt=".3f", detail=det)

    # R_d: growth and area
    g = sweep_group(conds, R_D, ref)
    info["R_d"] = [c.name for c in g]
    if g:
        lo_c, hi_c = g[0], g[-1]
        ns = [ens(c, "n_end") for c in g]
        rel = [_rel(a["n_end"], b["n_end"]) for a, b in _pairs(metrics[lo_c.name],
                                                                metrics[hi_c.name])]
        mean, std, n = _stats(rel)
        ordered = all(ns[i][0] > ns[i + 1][0] for i in range(len(ns) - 1))
        det = "⟨N_t(100)⟩: " + "; ".join(
            f"R_d = {dotted(c.scene)[R_D]:g}: {v[0]:.0f} ± {v[1]:.0f}" for c, v in zip(g, ns))
        add("rd_growth", mean, std, n, _group_name(g, R_D), ordered, fmt=".3f", detail=det)
        sweep_change("rd_area", g, R_D, "R_d", "bulk_area", "bulk ⟨A⟩ (µm²)", 1,
                     lambda m: abs(m) <= 0.2)
        sweep_change("rd_speed", g, R_D, "R_d", "steady_speed", "steady ⟨v̄⟩ (µm/hr)", 2,
                     lambda m: abs(m) <= 0.2)
        sweep_change("rd_border", g, R_D, "R_d", "border_end", "x_b(100) (µm)", 1,
                     lambda m: abs(m) <= 0.2)
    else:
        for key in ("rd_growth", "rd_area", "rd_speed", "rd_border"):
            add(key, math.nan, math.nan, 0, "—", None,
                detail="needs ≥ 2 conditions differing only in R_d")

    # β: speed and border
    g = sweep_group(conds, BETA, ref)
    info["beta"] = [c.name for c in g]
    if g:
        sweep_change("beta_speed", g, BETA, "β", "steady_speed", "steady ⟨v̄⟩ (µm/hr)", 2,
                     lambda m: m <= -0.1)
        sweep_change("beta_border", g, BETA, "β", "border_end", "x_b(100) (µm)", 1,
                     lambda m: abs(m) <= 0.1)
        sweep_change("beta_population", g, BETA, "β", "n_end", "N_t(100)", 0,
                     lambda m: abs(m) <= 0.1)
    else:
        for key in ("beta_speed", "beta_border", "beta_population"):
            add(key, math.nan, math.nan, 0, "—", None,
                detail="needs ≥ 2 conditions differing only in β")

    # κ = 0 against its nearest full-model condition
    zeros = [c for c in conds if kappa(c.scene) == 0.0]
    partner = kappa_partner(conds, zeros[0]) if zeros else None
    if zeros and partner is not None:
        zero = zeros[0]
        info["kappa0"] = (zero.name, partner.name)
        pairs = _pairs(metrics[zero.name], metrics[partner.name])
        cname = f"{name(zero)} vs {name(partner)}"
        # net migration (mean v_x), not mean |v|, which counts vibration too
        mean, std, n = _stats(a["bulk_vx"] / b["bulk_vx"] if b["bulk_vx"] > 0
                              else math.nan for a, b in pairs)
        vz, vf = ens(zero, "bulk_vx"), ens(partner, "bulk_vx")
        bz, bf = ens(zero, "bulk_speed"), ens(partner, "bulk_speed")
        add("kappa0_bulk_migration", mean, std, n, cname,
            mean <= 0.3 if np.isfinite(mean) else None, fmt=".3f",
            detail=f"bulk v_x (µm/hr): κ = 0: {vz[0]:.3f} ± {vz[1]:.3f}; full: "
                   f"{vf[0]:.3f} ± {vf[1]:.3f}; bulk mean |v|: κ = 0: {bz[0]:.2f}, full: "
                   f"{bf[0]:.2f}")
        with np.errstate(invalid="ignore", divide="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                da = [np.nanmax(np.abs(a["area_profile"] - b["area_profile"]) / b["area_profile"])
                      for a, b in pairs]
                dh = [np.nanmax(np.abs(a["hexatic_profile"] - b["hexatic_profile"]))
                      for a, b in pairs]
        mean, std, n = _stats(da)
        add("kappa0_area", mean, std, n, cname, mean <= 0.25 if np.isfinite(mean) else None,
            fmt=".3f")
        mean, std, n = _stats(dh)
        add("kappa0_hexatic", mean, std, n, cname, mean <= 0.1 if np.isfinite(mean) else None,
            fmt=".3f")
    else:
        for key in ("kappa0_bulk_migration", "kappa0_area", "kappa0_hexatic"):
            add(key, math.nan, math.nan, 0, "—", None,
                detail="needs a κ = 0 condition and a full-model one")

    # polarity, at the last map time
    def pol_detail(c):
        ms = metrics[c.name]
        return f"peripheral cells per run: {np.mean([m['peripheral_cells'] for m in ms]):.0f}"

    single("polarity_ratio", ref, lambda v: v >= 1.5, detail_fn=pol_detail)

    def bulk_dir_detail(c):
        f, fs, _ = ens(c, "director_bulk_forward")
        return f"bulk ⟨cos 2θ⟩ = {f:.3f}" + (f" ± {fs:.3f}" if np.isfinite(fs) else "")

    single("director_bulk", ref, lambda v: v <= 0.1, fmt=".3f", detail_fn=bulk_dir_detail)
    if ref is not None:
        mean, std, n = ens(ref, "director_front")
        ax, ax_s, _ = ens(ref, "director_front_axis")
        r = ens(ref, "director_front_resultant")[0]
        ok = (mean >= 0.05 and abs(ax) <= 30.0) if np.isfinite(mean) else None
        add("director_front", mean, std, n, name(ref), ok, fmt=".3f",
            detail=f"mean axis θ̄ = {ax:.0f}°" + (f" ± {ax_s:.0f}°" if np.isfinite(ax_s) else "")
                   + f", R = {r:.2f}")
    else:
        single("director_front", None, None)

    # defects
    def defect_detail(c):
        prof = _mean_of_profiles(metrics[c.name], "defect_profile")
        return f"⟨P(s ≠ 0)(x)⟩ = {_fmt_profile(prof)}" if prof is not None else ""

    single("defects_bulk", ref, lambda v: abs(v - 0.10) <= 0.05 + 1e-12, fmt=".3f",
           detail_fn=defect_detail)
    single("defects_near_front", ref, lambda v: abs(v - 0.20) <= 0.10 + 1e-12, fmt=".3f")
    single("defects_front", ref, lambda v: abs(v - 0.20) <= 0.10 + 1e-12, fmt=".3f")

    def inner_detail(c):
        prof = _mean_of_profiles(metrics[c.name], "inner_defect_profile")
        return f"⟨P(s ≠ 0)(x)⟩ without the outermost rows = {_fmt_profile(prof)}" \
            if prof is not None else ""

    single("defects_near_front_inner", ref, lambda v: abs(v - 0.20) <= 0.10 + 1e-12,
           fmt=".3f", detail_fn=inner_detail)
    single("defects_front_inner", ref, lambda v: abs(v - 0.20) <= 0.10 + 1e-12, fmt=".3f")
    single("defect_growth", ref, lambda v: 1.0 < v <= 3.0)

    # kinematics by population (Fig. 3A, B)
    def speed_detail(c):
        ms = metrics[c.name]
        return f"bulk v_x (net migration) = {np.nanmean([m['bulk_vx'] for m in ms]):.2f} µm/hr"

    single("speed_contrast", ref, lambda v: v >= 1.5, detail_fn=speed_detail)
    single("motility_contrast", ref, lambda v: 0.67 <= v <= 1.5)

    # the same morphology at a lower initial density: a condition that differs from the
    # reference only in initial.mean_area, with a larger one
    low = _low_density(conds, ref)
    info["low_density"] = low.name if low is not None else None
    if low is not None:
        ra, ra_s, n = ens(low, "area_ratio")
        hd, hd_s, _ = ens(low, "hexatic_drop")
        a0 = ens(low, "mean_area_t0")[0]
        ok = (ra >= 2.0 and hd >= 0.1) if np.isfinite(ra) and np.isfinite(hd) else None
        add("low_density", ra, ra_s, n, name(low), ok,
            detail=f"⟨Ā⟩(t = 0) = {a0:.1f} µm²; |γ6| fall = {hd:.2f}"
                   + (f" ± {hd_s:.2f}" if np.isfinite(hd_s) else ""))
    else:
        add("low_density", math.nan, math.nan, 0, "—", None,
            detail="needs a condition differing from the reference only in a larger "
                   "initial.mean_area")

    # the division peak against our own periphery–bulk interface
    if ref is not None:
        mean, std, n = ens(ref, "division_peak")
        bl = ens(ref, "boundary_layer")[0]
        rate = _mean_of_profiles(metrics[ref.name], "births_rate")
        births_n = np.mean([m["births_total"] for m in metrics[ref.name]])
        peak_of_mean = (profile_peak(rate) if rate is not None and births_n > 0
                        else math.nan)
        ok = None
        if np.isfinite(mean) and np.isfinite(bl) and np.isfinite(peak_of_mean):
            c = bin_centres(NBINS)
            ok = bool(c[0] + 1e-9 < peak_of_mean < c[-1] - 1e-9
                      and abs(peak_of_mean - bl) <= 0.2)
        det = (f"births per run: {births_n:.0f}; peak of the mean rate: x = {peak_of_mean:.2f}; "
               f"interface (boundary-layer start): {bl:.2f}")
        if rate is not None:
            det += f"; rate (10⁻³ /µm²/hr) = {_fmt_profile(rate * 1e3)}"
        add("division_peak", mean, std, n, name(ref), ok, detail=det)
    else:
        single("division_peak", None, None)
    order = list(PAPER)
    rows.sort(key=lambda r: order.index(r.key))
    return rows, info


def _low_density(conds: list, ref):
    """The condition that differs from ``ref`` only in a larger ``initial.mean_area``."""
    if ref is None:
        return None
    key = "initial.mean_area"
    a_ref = dotted(ref.scene).get(key)
    best = None
    for c in conds:
        a = dotted(c.scene).get(key)
        if c is ref or a is None or a_ref is None or not float(a) > float(a_ref):
            continue
        if scene_distance(ref.scene, c.scene, also_ignore=(key, "domain.height")) == 0:
            best = c if best is None or float(a) < float(dotted(best.scene)[key]) else best
    return best


def _undefined(ms, key) -> str:
    bad = sum(1 for m in ms if not np.isfinite(m[key]))
    return f"{bad} of {len(ms)} runs: no bin exceeds the threshold" if bad else ""


def _mean_of_profiles(ms, key):
    rows = [m[key] for m in ms if m.get(key) is not None]
    if not rows:
        return None
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(np.array(rows, dtype=np.float64), axis=0)


def _fmt_profile(p) -> str:
    return " ".join("—" if not np.isfinite(v) else f"{v:.2f}" for v in p)


def _group_name(g, key) -> str:
    short = key.rsplit(".", 1)[-1]
    vals = ", ".join(f"{dotted(c.scene)[key]:g}" for c in g)
    return f"{' / '.join(c.name for c in g)} ({short} = {vals})"


# -- writing ---------------------------------------------------------------------------------
def _cell(text: str) -> str:
    """A Markdown table cell: | inside it (|γ6|, |p|) escaped."""
    return str(text).replace("|", "\\|")


CSV_FIELDS = ["key", "quantity", "paper", "source", "criterion", "condition", "mean", "std",
              "n", "flag", "detail"]


def write_table(rows: list[Row], info: dict, figdir) -> tuple[Path, Path]:
    """``FIGDIR/results_table.md`` and ``FIGDIR/results_table.csv``."""
    figdir = Path(figdir)
    figdir.mkdir(parents=True, exist_ok=True)
    md, csv_path = figdir / "results_table.md", figdir / "results_table.csv"
    w: Windows = info["windows"]
    scale = "" if w.length == REFERENCE_LENGTH else (
        f" These runs end at {w.length:g} hr, so every window is scaled by {w.length:g}/100.")
    lines = [
        ("| # | quantity | paper | source | cellsheet: mean ± std (n) | condition | criterion "
         "| flag |"),
        "|---|---|---|---|---|---|---|---|",
    ]
    for k, r in enumerate(rows, 1):
        ours = r.ours + (f"; {r.detail}" if r.detail else "")
        cells = [str(k), r.quantity, r.paper, r.source, ours, r.condition, r.criterion, r.flag]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    agree = sum(r.flag == "agrees" for r in rows)
    differ = sum(r.flag == "differs" for r in rows)
    na = sum(r.flag == "n/a" for r in rows)
    head = [
        "<!-- written by `cellsheet figures` (cellsheet.analysis.comparison) -->",
        "",
        ("Mean ± standard deviation between runs (ddof = 1); n = runs, or pairs of runs with "
         "the same seed for rows that compare two conditions. Windows are those of a 100 hr "
         "run (profiles averaged over t ≥ 20 hr, steady speed 20–100 hr, early peak "
         f"0–20 hr, border fit t ≥ 10 hr).{scale} Bulk: bins with centre in x ∈ [0.1, 0.5]; "
         f"front: the last bin. Reference condition: {info.get('reference') or '—'}."),
        "",
        f"{agree} rows agree, {differ} differ, {na} not available.",
        "",
    ]
    md.write_text("\n".join(head + lines) + "\n", encoding="utf-8")
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(CSV_FIELDS)
        for r in rows:
            wr.writerow([r.key, r.quantity, r.paper, r.source, r.criterion, r.condition,
                         "" if not np.isfinite(r.mean) else repr(float(r.mean)),
                         "" if not np.isfinite(r.std) else repr(float(r.std)), r.n, r.flag,
                         r.detail])
    return md, csv_path


def _read_table(path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _ours_from_csv(r: dict) -> str:
    if not r["mean"]:
        return "—"
    mean = float(r["mean"])
    s = f"{mean:.3g}"
    if r["std"]:
        s += f" ± {float(r['std']):.2g}"
    return s + f" (n = {r['n']})"


def write_side_by_side(table_a, table_b, out, labels=("A", "B")) -> Path:
    """Two results tables (their CSV files) row by row: each row's value and flag under both,
    and whether the flag is the same (e.g. the same ensembles at Δt and at Δt/2)."""
    a, b = _read_table(table_a), _read_table(table_b)
    by_b = {r["key"]: r for r in b}
    la, lb = labels
    lines = [f"| # | quantity | criterion | {la} | flag | {lb} | flag | same flag |",
             "|---|---|---|---|---|---|---|---|"]
    changed = 0
    for k, r in enumerate(a, 1):
        o = by_b.get(r["key"])
        same = o is not None and o["flag"] == r["flag"]
        changed += not same
        cells = [str(k), r["quantity"], r["criterion"], _ours_from_csv(r), r["flag"],
                 _ours_from_csv(o) if o else "—", o["flag"] if o else "—",
                 "yes" if same else "**no**"]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    agree_a = sum(r["flag"] == "agrees" for r in a)
    agree_b = sum(r["flag"] == "agrees" for r in b)
    head = ["<!-- written by `cellsheet figures --compare` (cellsheet.analysis.comparison) -->",
            "", f"{la}: {agree_a} of {len(a)} rows agree; {lb}: {agree_b} of {len(b)}; "
            f"{changed} flag{'s' * (changed != 1)} differ between the two.", ""]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(head + lines) + "\n", encoding="utf-8")
    return out
