"""The paper-against-cellsheet table (cellsheet.analysis.comparison): every metric on a
hand-made input whose answer is known, the table assembled from hand-made conditions, and
`cellsheet ensemble` + `cellsheet figures` on tiny ensembles writing every row."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cellsheet.analysis import Profiles, bin_centres
from cellsheet.analysis.comparison import PAPER, comparison_table, write_table
from cellsheet.analysis.conditions import (ConditionRuns, kappa_partner, reference_condition,
                                           sweep_group)
from cellsheet.analysis.metrics import (
    Windows, area_ratio, births, boundary_layer_start, bulk_bins, bulk_mean, defect_fraction,
    director_stats, division_peak, front_is_lowest, polarity_ratio, profile_drop, profile_peak,
    value_at, window_mean, window_peak)
from cellsheet.cli import main
from cellsheet.errors import WindowError

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "hexanematic.toml"
KAPPA0 = ROOT / "examples" / "ablations" / "kappa0.toml"

AREA = np.array([30.0, 10, 10, 10, 10, 12, 14, 20, 30, 50])  # bulk 10, front 50


# -- per-run metrics on known inputs ------------------------------------------------------
def test_bulk_and_front():
    assert bulk_bins().tolist() == [1, 2, 3, 4]
    assert bulk_mean(AREA) == 10.0
    assert area_ratio(AREA) == 5.0
    assert bulk_mean([np.nan, 4, np.nan, 8, 6, 0, 0, 0, 0, 0]) == 6.0  # empty bins skipped


def test_boundary_layer_start():
    # threshold 15: crossed between bin 6 (14, x = 0.65) and bin 7 (20, x = 0.75)
    assert boundary_layer_start(AREA) == pytest.approx(0.65 + 1 / 6 * 0.1)
    # the large rear bin (wall-side cells) is not the start
    assert boundary_layer_start(AREA) > 0.6
    assert math.isnan(boundary_layer_start(np.full(10, 7.0)))  # never exceeded
    step = np.array([7.0, 7, 7, 7, 7, 7, 30, 30, 30, 30])
    assert boundary_layer_start(step) == pytest.approx(0.55 + (10.5 - 7) / 23 * 0.1)
    assert math.isnan(boundary_layer_start(step, excess=5.0))  # 42 µm² is never reached


def test_hexatic_peak_and_drop():
    g = np.array([0.3, 0.8, 0.9, 0.85, 0.8, 0.7, 0.65, 0.6, 0.5, 0.4])
    assert profile_peak(g) == pytest.approx(0.25)
    assert profile_drop(g) == pytest.approx(0.5)
    assert front_is_lowest(g)
    g2 = g.copy()
    g2[5] = 0.2  # a dip in the middle: the front is no longer the lowest
    assert not front_is_lowest(g2)
    assert math.isnan(profile_peak(np.full(10, np.nan)))


def test_speed_windows():
    t = np.arange(0.0, 101.0)
    v = np.where(t < 8, 0.5 * t, np.where(t < 20, 4.0 - (t - 8) / 8, 2.5))  # peak 4 at 8 hr
    assert window_mean(t, v, 20, 100) == 2.5
    assert window_peak(t, v, 0, 20) == (4.0, 8.0)
    assert value_at(t, v, 100.0) == 2.5
    assert value_at(t, t * 2, 37.2) == 74.0  # nearest stored time
    # a window the run does not cover is an error naming the run and the window, not a NaN
    with pytest.raises(WindowError, match=r"^mean: run of 100 hr is shorter than the "
                                          r"200–300 hr window$"):
        window_mean(t, v, 200, 300)
    with pytest.raises(WindowError, match="run of 100 hr ends before t = 150 hr"):
        value_at(t, v, 150.0)
    # a peak needs two frames: the initial frame alone is no peak
    with pytest.raises(WindowError, match="the 0–0.5 hr window holds 1 frame, a peak needs 2"):
        window_peak(t, v, 0.0, 0.5)
    assert window_peak(t, v, 0.0, 1.0) == (0.5, 1.0)
    # a covered window whose values are all NaN is still NaN (e.g. no bulk cell)
    assert math.isnan(window_mean(t, np.full(t.shape, np.nan), 20, 100))


def test_windows_scale_with_short_runs():
    w = Windows.for_length(150.0)
    assert w.length == 100.0 and w.steady == (20.0, 100.0) and w.early == (0.0, 20.0)
    assert w.border_from == 10.0 and w.drift == ((20.0, 40.0), (80.0, 100.0))
    s = Windows.for_length(0.6)
    assert s.steady == pytest.approx((0.12, 0.6)) and s.border_from == pytest.approx(0.06)


def test_director_statistics():
    uniform = director_stats(np.linspace(-90, 90, 180, endpoint=False))
    assert uniform.resultant < 1e-12 and abs(uniform.forward) < 1e-12 and uniform.n == 180
    along_x = director_stats([0.0, 0.0, 0.0])
    assert along_x.resultant == pytest.approx(1) and along_x.forward == pytest.approx(1)
    assert along_x.mean_axis == pytest.approx(0)
    # nematic: +80° and −80° are 20° apart through ±90°, so their mean axis is 90°, not 0°
    wrap = director_stats([80.0, -80.0])
    assert wrap.mean_axis == pytest.approx(90.0)
    assert wrap.forward == pytest.approx(math.cos(math.radians(160)))
    assert director_stats([30.0]).mean_axis == pytest.approx(30.0)
    assert math.isnan(director_stats([np.nan]).resultant)


def test_polarity_ratio_and_defects():
    assert polarity_ratio([1.0, 1.0, 3.0, 3.0], [False, False, True, True]) == 3.0
    assert math.isnan(polarity_ratio([1.0, 2.0], [False, False]))  # no peripheral cell
    assert defect_fraction([0.1, 0.2], [0.05, 0.0]).tolist() == pytest.approx([0.15, 0.2])


def test_births_from_consecutive_frames():
    x0 = np.array([0.0, 10, 20, 30, 40, 50, 60, 70, 80, 90])  # one cell per bin
    a = np.ones(10)
    frames = [
        (0.0, np.arange(10), x0, a),
        # t = 1: a daughter (id 10) next to the front cell, x = 89 → bin 9 (of 11 cells)
        (1.0, np.r_[np.arange(10), 10], np.r_[x0, 89.0], np.r_[a, 1.0]),
        # t = 3: two more (11 at x = 45 → bin 5, 12 at x = 46 → bin 5)
        (3.0, np.r_[np.arange(13)], np.r_[x0, 89.0, 45.0, 46.0], np.ones(13)),
    ]
    b = births(frames)
    assert b.total == 3
    assert b.count.tolist() == [0, 0, 0, 0, 0, 2, 0, 0, 0, 1]
    # area-time: bin 5 holds 1 cell µm² for 1 hr, then 3 µm² for 2 hr → 7 µm² hr
    assert b.area_time[5] == pytest.approx(1 * 1 + 3 * 2)
    assert b.area_time[9] == pytest.approx(2 * 1 + 2 * 2)
    assert b.rate[5] == pytest.approx(2 / 7) and b.rate[9] == pytest.approx(1 / 6)
    assert division_peak(b) == pytest.approx(0.55)
    late = births(frames, t_min=1.0)  # only the interval ending at t = 3
    assert late.total == 2 and late.area_time[9] == pytest.approx(4.0)
    none = births(frames[:1])
    assert none.total == 0 and math.isnan(division_peak(none))


# -- the table from hand-made conditions ---------------------------------------------------
def _profiles(area, hexatic, defects, inner=None, growth=1.0):
    n = np.full(10, 100)
    inner = defects if inner is None else inner
    return Profiles(x=bin_centres(), count=n, area=np.asarray(area, float),
                    hexatic=np.asarray(hexatic, float),
                    n_plus=(n * defects * growth).astype(int), n_minus=np.zeros(10, int),
                    p_plus=np.asarray(defects, float), p_minus=np.zeros(10), speed=np.ones(10),
                    inner_count=n, inner_p_plus=np.asarray(inner, float),
                    inner_p_minus=np.zeros(10), motility=np.ones(10))


def _run(seed, *, speed, border_slope, n_end, bulk_speed, area_scale=1.0, birth_x=62.0,
         area=AREA, bulk_vx=None, peripheral_speed=4.0, hexatic=None, times=None):
    t = np.arange(0.0, 101.0) if times is None else np.asarray(times, dtype=np.float64)
    v = np.full(t.shape, speed)
    if len(t) > 5:
        v[5] = 1.5 * speed  # an early peak at 5 hr
    series = SimpleNamespace(time=t, mean_speed=v, border=100 + border_slope * t,
                             n_cells=np.linspace(1520, n_end, len(t)),
                             mean_area=np.full(t.shape, 7.1), bulk_speed=np.full(t.shape,
                                                                                 bulk_speed),
                             bulk_vx=np.full(t.shape, bulk_speed / 2 if bulk_vx is None
                                             else bulk_vx),
                             peripheral_speed=np.full(t.shape, peripheral_speed),
                             bulk_motility=np.full(t.shape, 2.0),
                             peripheral_motility=np.full(t.shape, 2.4))
    hexa = [0.3, 0.8, 0.9, 0.85, 0.8, 0.7, 0.65, 0.6, 0.5, 0.4] if hexatic is None else hexatic
    defects = np.array([0.5, 0.1, 0.1, 0.1, 0.1, 0.12, 0.14, 0.16, 0.2, 0.2])
    # the front bin without its ghost-bordered row: 0.15; defects grow 1.5x from 20 to 100 hr
    inner = np.r_[defects[:9], 0.15]
    prof = {tt: _profiles(area * area_scale, hexa, defects, inner, 1.0 + (tt - 20.0) / 160.0)
            for tt in (20.0, 60.0, 100.0)}
    angle = np.r_[np.linspace(-90, 90, 40, endpoint=False), np.zeros(5), np.full(5, 10.0)]
    peripheral = np.r_[np.zeros(40, bool), np.ones(10, bool)]
    magnitude = np.where(peripheral, 4.0, 1.0)
    frames = [(0.0, np.arange(10), np.arange(10.0) * 10, np.ones(10)),
              (100.0, np.r_[np.arange(10), 10], np.r_[np.arange(10.0) * 10, birth_x],
               np.ones(11))]
    return SimpleNamespace(seed=seed, series=series, profiles=prof,
                           polarity={"magnitude": magnitude, "angle": angle,
                                     "peripheral": peripheral},
                           births=births(frames))


def _scene(R_d=5.2, beta=0.16, kappa=1.0, mean_area=7.1):
    return {"run": {"seed": 1, "steps": 10000}, "initial": {"mean_area": mean_area},
            "rules": {"area_gate": {"R_d": R_d}, "alignment": {"beta": beta},
                      "propulsion": {"kappa": kappa, "enabled": True}}}


@pytest.fixture
def conditions():
    def cond(name, scene, **kw):
        return ConditionRuns(name, name, scene, [_run(s, **kw) for s in (11, 12, 13)])

    return [
        cond("R_d/c00", _scene(R_d=4.8), speed=2.5, border_slope=2.5, n_end=3300, bulk_speed=2),
        cond("R_d/c01", _scene(), speed=2.5, border_slope=2.5, n_end=3000, bulk_speed=2),
        cond("R_d/c02", _scene(R_d=5.6), speed=2.5, border_slope=2.5, n_end=2700, bulk_speed=2,
             area_scale=1.1),
        cond("beta/c00", _scene(beta=0.12), speed=3.0, border_slope=2.5, n_end=3000,
             bulk_speed=2),
        cond("kappa0/c00", _scene(kappa=0.0), speed=1.0, border_slope=2.0, n_end=3000,
             bulk_speed=0.4, bulk_vx=0.1),
        cond("low/c00", _scene(mean_area=10.0), speed=2.5, border_slope=2.5, n_end=3000,
             bulk_speed=2, area_scale=0.8),
    ]


def test_reference_groups_and_partner(conditions):
    ref = reference_condition(conditions)
    assert ref.name == "R_d/c01"
    g = sweep_group(conditions, "rules.area_gate.R_d", ref)
    assert [c.name for c in g] == ["R_d/c00", "R_d/c01", "R_d/c02"]
    g = sweep_group(conditions, "rules.alignment.beta", ref)
    assert [c.name for c in g] == ["beta/c00", "R_d/c01"]
    assert kappa_partner(conditions, conditions[-2]).name == "R_d/c01"
    # without the reference: the first full-model condition
    assert reference_condition(conditions[:1]).name == "R_d/c00"
    assert sweep_group(conditions[:1], "rules.area_gate.R_d") == []


def test_table_values_and_flags(conditions):
    rows, info = comparison_table(conditions)
    by = {r.key: r for r in rows}
    assert [r.key for r in rows] == list(PAPER)
    assert info["reference"] == "R_d/c01" and info["windows"].length == 100.0
    assert by["mean_area_t0"].mean == pytest.approx(7.1) and by["mean_area_t0"].flag == "agrees"
    assert by["area_ratio"].mean == pytest.approx(5.0) and by["area_ratio"].flag == "agrees"
    assert by["area_ratio"].n == 3 and by["area_ratio"].std == pytest.approx(0.0)
    assert by["boundary_layer"].mean == pytest.approx(0.65 + 0.1 / 6)
    assert by["boundary_layer"].flag == "agrees"
    assert by["hexatic_peak"].mean == pytest.approx(0.25) and by["hexatic_peak"].flag == "agrees"
    assert by["hexatic_drop"].mean == pytest.approx(0.5) and by["hexatic_drop"].flag == "agrees"
    assert by["steady_speed"].mean == pytest.approx(2.5) and by["steady_speed"].flag == "agrees"
    assert by["speed_drift"].mean == pytest.approx(1.0)
    assert by["speed_peak"].mean == pytest.approx(3.75) and by["speed_peak"].flag == "agrees"
    assert by["speed_peak_time"].mean == pytest.approx(5.0)
    assert by["border_speed"].mean == pytest.approx(2.5) and by["border_speed"].flag == "agrees"
    # R_d: N_t(100) 3300 > 3000 > 2700; (3300 − 2700)/2700; bulk area ×1.1 at R_d = 5.6
    assert by["rd_growth"].mean == pytest.approx(600 / 2700) and by["rd_growth"].n == 3
    assert by["rd_growth"].flag == "agrees"
    assert by["rd_area"].mean == pytest.approx(0.1) and by["rd_area"].flag == "agrees"
    # β: 0.16 against 0.12: speed 2.5 vs 3.0 (−1/6), border unchanged
    assert by["beta_speed"].mean == pytest.approx(-1 / 6) and by["beta_speed"].flag == "agrees"
    assert by["beta_border"].mean == pytest.approx(0.0) and by["beta_border"].flag == "agrees"
    # κ = 0 against the reference: net bulk migration 0.1 / 1, identical profiles
    assert by["kappa0_bulk_migration"].mean == pytest.approx(0.1)
    assert by["kappa0_bulk_migration"].flag == "agrees"
    assert by["kappa0_area"].mean == pytest.approx(0.0)
    assert by["kappa0_hexatic"].mean == pytest.approx(0.0)
    # polarity: |p| 4 vs 1; bulk angles uniform; peripheral along x (5 × 0°, 5 × 10°)
    assert by["polarity_ratio"].mean == pytest.approx(4.0)
    assert by["director_bulk"].mean == pytest.approx(0.0, abs=1e-12)
    assert by["director_front"].mean == pytest.approx(0.5 + 0.5 * math.cos(math.radians(20)))
    assert by["director_front"].flag == "agrees"
    assert by["defects_bulk"].mean == pytest.approx(0.1) and by["defects_bulk"].flag == "agrees"
    assert by["defects_near_front"].mean == pytest.approx(0.2)
    assert by["defects_front"].mean == pytest.approx(0.2)
    assert by["defects_front_inner"].mean == pytest.approx(0.15)
    assert by["defects_near_front_inner"].mean == pytest.approx(0.2)
    assert by["defect_growth"].mean == pytest.approx(1.5, rel=0.02)
    # peripheral 4 µm/hr against bulk 2; |m| 2.4 against 2
    assert by["speed_contrast"].mean == pytest.approx(2.0)
    assert by["motility_contrast"].mean == pytest.approx(1.2)
    assert by["rd_speed"].mean == pytest.approx(0.0) and by["rd_border"].mean == pytest.approx(0)
    assert by["beta_population"].mean == pytest.approx(0.0)
    # the low-density condition: the same area ratio and |γ6| fall
    assert by["low_density"].mean == pytest.approx(5.0) and by["low_density"].flag == "agrees"
    assert info["low_density"] == "low/c00"
    # one birth at x = 62 of 0 … 90 → bin 6 (x = 0.65), the boundary layer starts at 0.67
    assert by["division_peak"].mean == pytest.approx(0.65)
    assert by["division_peak"].flag == "agrees"
    assert all(r.flag == "agrees" for r in rows), [r.key for r in rows if r.flag != "agrees"]


def test_table_flags_differences_and_missing_conditions(conditions):
    fast = ConditionRuns("x/c00", "x", _scene(), [
        _run(s, speed=0.9, border_slope=4.0, n_end=3000, bulk_speed=2) for s in (1, 2)])
    rows, _ = comparison_table([fast])
    by = {r.key: r for r in rows}
    assert by["border_speed"].mean == pytest.approx(4.0) and by["border_speed"].flag == "differs"
    assert by["steady_speed"].flag == "differs" and by["steady_speed"].n == 2
    for key in ("rd_growth", "rd_area", "rd_speed", "rd_border", "beta_speed", "beta_border",
                "beta_population", "kappa0_bulk_migration", "kappa0_area", "kappa0_hexatic",
                "low_density"):
        assert by[key].flag == "n/a" and by[key].ours == "—"
    # births at the front in two runs and at x = 0.65 in the third: the per-run peaks average
    # to 0.85, within 0.2 of the boundary layer (0.79), but the mean rate peaks in the front
    # bin, so the division row differs
    late_layer = np.array([30.0, 10, 10, 10, 10, 10, 10, 12, 20, 50])
    front = ConditionRuns("f/c00", "f", _scene(), [
        _run(s, speed=2.5, border_slope=2.5, n_end=3000, bulk_speed=2, birth_x=x,
             area=late_layer) for s, x in ((1, 89.0), (2, 89.0), (3, 62.0))])
    rows = {r.key: r for r in comparison_table([front])[0]}
    assert rows["boundary_layer"].mean == pytest.approx(0.7875)
    row = rows["division_peak"]
    assert row.mean == pytest.approx(0.85) and row.flag == "differs"
    assert "peak of the mean rate: x = 0.95" in row.detail
    # pairs by seed: a κ = 0 condition with other seeds has nothing to pair with
    zero = ConditionRuns("k/c00", "k", _scene(kappa=0.0), [
        _run(s, speed=1, border_slope=2, n_end=3000, bulk_speed=0.1) for s in (7, 8)])
    by = {r.key: r for r in comparison_table([fast, zero])[0]}
    assert by["kappa0_bulk_migration"].n == 0 and by["kappa0_bulk_migration"].flag == "n/a"


def test_written_table(conditions, tmp_path):
    rows, info = comparison_table(conditions)
    md, path = write_table(rows, info, tmp_path / "figs")
    text = md.read_text(encoding="utf-8")
    table = [ln for ln in text.splitlines() if ln.startswith("| ") and not ln.startswith("| #")]
    assert len(table) == len(PAPER)
    # eight columns: the | of |γ6| and |p| inside a cell are escaped
    assert all(ln.replace("\\|", "").count("|") == 9 for ln in table), table
    assert "⟨\\|γ6(x)\\|⟩" in text
    assert "standard deviation between runs" in text and "33 rows agree" in text
    assert "2.50 ± 0.00 (n = 3)" in table[[r.key for r in rows].index("border_speed")]
    with open(path, newline="", encoding="utf-8") as fh:
        got = list(csv.DictReader(fh))
    assert [g["key"] for g in got] == list(PAPER)
    assert float(got[[g["key"] for g in got].index("rd_growth")]["mean"]) == \
        pytest.approx(600 / 2700)


# -- end to end: tiny ensembles → cellsheet figures → the table ---------------------------
TINY = ["--runs", "2", "--steps", "60", "--set", "initial.columns=8", "--set",
        "initial.rows=8", "--set", "output.every=10", "--workers", "1", "-q"]


@pytest.fixture(scope="module")
def tiny_ensembles(tmp_path_factory):
    root = tmp_path_factory.mktemp("cmp")
    assert main(["ensemble", str(SCENE), *TINY, "--sweep", "rules.area_gate.R_d=4.8,5.2",
                 "--sweep", "rules.alignment.beta=0.12,0.16", "-o", str(root / "sweeps")]) == 0
    assert main(["ensemble", str(KAPPA0), *TINY, "-o", str(root / "kappa0")]) == 0
    return root


@pytest.mark.dask
def test_figures_write_every_row(tiny_ensembles, tmp_path):
    # the table alone: the figures of an ensemble directory are test_figures.py's
    figdir = tmp_path / "figs"
    assert main(["figures", str(tiny_ensembles / "sweeps"), str(tiny_ensembles / "kappa0"),
                 "-o", str(figdir), "--times", "0.2,0.4,0.6", "--map-times", "0.6",
                 "--table-only", "-q"]) == 0
    assert sorted(p.name for p in figdir.iterdir()) == ["results_table.csv",
                                                       "results_table.md"]
    with open(figdir / "results_table.csv", newline="", encoding="utf-8") as fh:
        got = {g["key"]: g for g in csv.DictReader(fh)}
    assert list(got) == list(PAPER)
    # every comparison across conditions found its conditions and was computed
    for key in ("mean_area_t0", "area_ratio", "steady_speed", "border_speed", "rd_growth",
                "rd_area", "rd_speed", "rd_border", "beta_speed", "beta_border",
                "beta_population", "kappa0_bulk_migration", "kappa0_area", "kappa0_hexatic",
                "defects_bulk", "director_bulk"):
        assert got[key]["flag"] in ("agrees", "differs"), key
        assert got[key]["mean"] and np.isfinite(float(got[key]["mean"])), key
    assert got["rd_growth"]["n"] == "2" and "sweeps/c01" in got["rd_growth"]["condition"]
    assert "kappa0/c00" in got["kappa0_area"]["condition"]
    # the lattice's 6.9 µm², raised by the boundary cells, which are most of a tiny sheet and
    # reach r_offset = 7.2 µm out (8.6 µm² on the 8 × 8 sheets of this ensemble)
    assert 6.9 < float(got["mean_area_t0"]["mean"]) < 9.5
    md = (figdir / "results_table.md").read_text(encoding="utf-8")
    assert md.count("\n| ") == len(PAPER) + 1  # header and one line per row
    assert "scaled by 0.6/100" in md


@pytest.mark.dask
def test_runs_not_done_are_left_out(tiny_ensembles, tmp_path):
    import json
    import shutil

    from cellsheet.figures import discover

    ens = tmp_path / "sweeps"
    shutil.copytree(tiny_ensembles / "sweeps", ens)
    (fam,) = discover([ens])
    assert [len(c.files) for c in fam.conditions] == [2, 2, 2, 2]
    index = json.loads((ens / "index.json").read_text())
    for r in index["runs"]:
        if r["file"] == "c03_r01.h5":
            r["status"] = "running"  # e.g. an ensemble still going: its file holds frames
    (ens / "index.json").write_text(json.dumps(index))
    (fam,) = discover([ens])
    assert [len(c.files) for c in fam.conditions] == [2, 2, 2, 1]
    assert fam.conditions[3].files == [ens / "c03_r00.h5"]


def test_side_by_side_tables(conditions, tmp_path):
    """Two tables row by row, with the rows whose flag differs marked."""
    from cellsheet.analysis.comparison import write_side_by_side

    rows, info = comparison_table(conditions)
    write_table(rows, info, tmp_path / "a")
    slow = [ConditionRuns(c.name, c.label, c.scene,
                          [_run(s, speed=0.9 if c.name == "R_d/c01" else 2.5, border_slope=2.5,
                                n_end=3000, bulk_speed=2) for s in (11, 12, 13)])
            for c in conditions]
    rows_b, info_b = comparison_table(slow)
    write_table(rows_b, info_b, tmp_path / "b")
    out = write_side_by_side(tmp_path / "a" / "results_table.csv",
                             tmp_path / "b" / "results_table.csv", tmp_path / "c.md",
                             ("dt", "dt/2"))
    text = out.read_text()
    steady = next(line for line in text.splitlines() if "steady ⟨v̄⟩: mean" in line)
    assert "2.5 ± 0" in steady and "0.9 ± 0" in steady and steady.endswith("| **no** |")
    border = next(line for line in text.splitlines() if "border speed: slope" in line)
    assert border.endswith("| yes |")
    assert "dt: 33 of 33 rows agree" in text


def test_the_paper_targets_cover_every_row():
    """examples/targets/paper.toml holds a target for every row of the table (named after it,
    or NAME_*), and the calibration subset uses the same criteria."""
    from cellsheet.calibration import load_targets

    paper = load_targets(ROOT / "examples" / "targets" / "paper.toml", SCENE)
    names = {t.name for t in paper.targets}
    alias = {"speed_peak": "speed_peak_excess"}
    missing = [k for k in PAPER if alias.get(k, k) not in names
               and not any(n.startswith(k + "_") for n in names)]
    assert not missing
    sub = load_targets(ROOT / "examples" / "targets" / "calibration.toml", SCENE)
    def criterion(t):
        return t.criterion(), t.condition, t.relation, t.other

    by = {t.name: t for t in paper.targets}
    shared = [t for t in sub.targets if t.name in by]
    assert len(shared) >= 25
    assert all(criterion(t) == criterion(by[t.name]) for t in shared)


# -- not measured: windows the runs do not cover ---------------------------------------------
def test_a_window_longer_than_the_run_is_not_measured_and_never_differs(tmp_path):
    """Runs of 5 hr judged with the 100 hr windows: every row that needs a window the runs do
    not reach reads n/a and says why; none of them is judged."""
    short = ConditionRuns("s/c00", "s", _scene(), [
        _run(s, speed=2.5, border_slope=2.5, n_end=3000, bulk_speed=2,
             times=np.arange(0.0, 5.5, 0.5)) for s in (1, 2)])
    by = {r.key: r for r in comparison_table([short], Windows())[0]}
    expect = {"steady_speed": "20–100 hr", "speed_drift": "20–40 hr", "speed_peak": "0–20 hr",
              "speed_peak_time": "0–20 hr", "speed_contrast": "20–100 hr",
              "motility_contrast": "20–100 hr"}
    for key, window in expect.items():
        r = by[key]
        assert r.flag == "n/a" and r.ours == "—", key
        assert r.detail == f"not measured (run of 5 hr is shorter than the {window} window)", key
    assert by["border_speed"].flag == "n/a"
    assert by["border_speed"].detail == ("not measured (run of 5 hr is shorter than the fit "
                                         "window t ≥ 10 hr)")
    assert by["border_speed"].condition == "s/c00 (s)"
    # the rows that need no time window are still judged
    assert by["mean_area_t0"].flag == "agrees" and by["polarity_ratio"].flag == "agrees"
    # and the written table says it in the row
    md, _ = write_table(*comparison_table([short], Windows()), tmp_path / "figs")
    line = next(ln for ln in md.read_text(encoding="utf-8").splitlines()
                if ln.startswith("| 10 |"))  # the border speed
    assert "| —; not measured (run of 5 hr is shorter than the fit window t ≥ 10 hr) |" in line
    assert line.endswith("| n/a |")


def test_too_few_frames_in_a_window_is_not_measured():
    """Frames at 0 and 100 hr only: the early window holds only the initial frame (before,
    the table read an early peak 0.00 ± 0.00 that 'differs') and the border fit one frame."""
    sparse = ConditionRuns("p/c00", "p", _scene(), [
        _run(s, speed=2.5, border_slope=2.5, n_end=3000, bulk_speed=2, times=[0.0, 100.0])
        for s in (1, 2)])
    by = {r.key: r for r in comparison_table([sparse])[0]}
    assert by["speed_peak"].flag == "n/a" and by["speed_peak_time"].flag == "n/a"
    assert by["speed_peak"].detail == ("not measured (the 0–20 hr window holds 1 frame, a "
                                       "peak needs 2)")
    assert by["border_speed"].detail == ("not measured (the fit window t ≥ 10 hr holds 1 "
                                         "frame of this run, a line needs 2)")
    assert by["speed_drift"].detail == ("not measured (the 20–40 hr window holds 0 frames, "
                                        "a mean needs 1)")
    # one frame in 20–100 hr is a mean: measured and judged
    assert by["steady_speed"].mean == pytest.approx(2.5) and by["steady_speed"].flag == "agrees"
    # run_metrics (what the calibration reads) holds NaN for what was not measured
    from cellsheet.analysis.metrics import measure_run, run_metrics

    m, gaps = measure_run(sparse.runs[0], Windows())
    assert set(gaps) == {"speed_drift", "speed_peak", "speed_peak_time", "speed_peak_excess",
                         "border_speed"}
    assert all(math.isnan(m[k]) for k in gaps)
    assert math.isnan(run_metrics(sparse.runs[0], Windows())["speed_peak"])


def test_profiles_before_the_profile_window_are_not_measured():
    """Profiles only at 10 hr, before the t ≥ 20 hr window: the profile rows say so."""
    r = _run(1, speed=2.5, border_slope=2.5, n_end=3000, bulk_speed=2)
    r.profiles = {10.0: r.profiles[20.0]}
    by = {x.key: x for x in comparison_table([ConditionRuns("q/c00", "q", _scene(), [r])])[0]}
    for key in ("area_ratio", "boundary_layer", "hexatic_peak", "hexatic_drop", "defects_bulk",
                "defects_front_inner", "division_peak"):
        assert by[key].flag == "n/a", key
        assert by[key].detail == ("not measured (no profile time in the t ≥ 20 hr window; the "
                                  "profiles are at t = 10 hr)"), key
    assert by["defect_growth"].detail.startswith("not measured")
    assert by["steady_speed"].flag == "agrees"


# -- every row's printed rule is its judgement --------------------------------------------------
_NUM = r"−?\d+(?:\.\d+)?"


def _x(text: str) -> float:
    return float(text.replace("−", "-"))


def _clauses(rule: str) -> list[tuple[str, str]]:
    """(subject, clause) of each part of a printed rule; a part without a subject takes the
    one before it ("X in neither … and within ±0.2 of Y")."""
    out, subject = [], None
    starts = ("within", "in ", "≥", "≤", "inside", "|change|", "the front bin")
    for part in rule.split(" and "):
        m = re.match(r"^(.*?) ?(within ±|in \[|in \(|in neither|≥|≤|strictly decreasing)",
                     part)
        head = m.group(1) if m else ""
        if part.startswith(starts) or not head:
            out.append((subject if part.startswith("within ±") and subject and not
                        re.match(r"^within ±" + _NUM + r"( %)? of " + _NUM, part)
                        else None, part))
        else:
            subject = head
            out.append((head, part[len(head) + 1:]))
    return out


def _probes(subject: str | None, clause: str, windows):
    """(a setter, values the printed clause accepts, values it refuses) for one clause, read
    from the text alone; a setter puts a value where the clause's subject lives."""
    eps = 1e-6
    absolute = False
    if subject and subject.startswith("|") and subject.endswith("|"):
        subject, absolute = subject[1:-1], True

    def put(v):
        return ("mean", v) if subject is None else ("judged", subject, v)

    if m := re.fullmatch(rf"within ±({_NUM})( %)? of ({_NUM})(?: \(({_NUM})–({_NUM})\))?",
                         clause):
        t = _x(m.group(3))
        tol = _x(m.group(1)) / 100 * abs(t) if m.group(2) else _x(m.group(1))
        if m.group(4):  # the printed range is the tolerance
            assert (_x(m.group(4)), _x(m.group(5))) == pytest.approx((t - tol, t + tol))
        return put, [t, t - tol + eps, t + tol - eps], [t - tol - eps, t + tol + eps]
    if m := re.fullmatch(r"within ±(" + _NUM + r") of (.+)", clause):  # near another value
        tol, other = _x(m.group(1)), m.group(2)

        def put_near(offset):  # the other value, this far from wherever the subject is
            return ("offset", other, subject, offset)

        return put_near, [0.0, tol - eps, -tol + eps], [tol + eps, -tol - eps]
    if m := re.fullmatch(rf"in ([\[(])({_NUM}), ({_NUM})([\])])(?: \(.*\))?", clause):
        lo, hi = _x(m.group(2)), _x(m.group(3))
        inside = [(lo + hi) / 2, lo + eps, hi - eps]
        outside = [lo - eps, hi + eps]
        (outside if m.group(1) == "(" else inside).append(lo)
        (outside if m.group(4) == ")" else inside).append(hi)
        return put, inside, outside
    if m := re.fullmatch(rf"(≥|≤) ({_NUM})( %)?(°)?", clause):
        b = _x(m.group(2)) / (100 if m.group(3) else 1)
        more = [b, b + eps, b + 1]
        less = [b - eps, b - 1]
        ok, bad = (more, less) if m.group(1) == "≥" else (less + [b], [b + eps, b + 1])
        if absolute:  # |v| ≤ b: the same on the negative side
            ok, bad = ok + [-v for v in ok if v >= 0], bad + [-v for v in bad]
        return put, ok, bad
    if m := re.fullmatch(rf"\|change\| ≤ ({_NUM}) %", clause):
        b = _x(m.group(1)) / 100
        return put, [0.0, b - eps, -b + eps, b], [b + eps, -b - eps]
    if m := re.fullmatch(rf"inside \(({_NUM}), ({_NUM})\) hr, not at its end", clause):
        scale = windows.length / 100.0  # the rule is stated for 100 hr runs
        lo, hi = _x(m.group(1)) * scale, _x(m.group(2)) * scale
        return put, [lo + eps, (lo + hi) / 2, hi - eps], [lo, hi, hi + eps, lo - eps]
    if m := re.fullmatch(r"strictly decreasing in .+", clause):
        return put, [[3.0, 2.0, 1.0], [3.0, 1.0]], [[3.0, 3.0, 1.0], [1.0, 2.0, 3.0]]
    if clause == "the front bin is the lowest of bins 1–9":
        good = np.linspace(0.9, 0.4, 10)
        dip = good.copy()
        dip[5] = 0.1

        def put_profile(p):
            return ("judged", "profile", p)

        low_rear = good.copy()
        low_rear[0] = 0.0  # the rear bin does not count
        return put_profile, [good, low_rear], [dip]
    if clause == "in neither the first nor the last bin":
        c = bin_centres()
        return put, [c[1], c[-2], c[0] + eps], [c[0], c[-1]]
    raise AssertionError(f"a rule the test cannot read: {clause!r}")


def _measured(setters, windows):
    from cellsheet.analysis.metrics import Measured

    mean, judged, offsets = 1.0, {}, []
    for item in setters:
        if item[0] == "mean":
            mean = item[1]
        elif item[0] == "offset":
            offsets.append(item[1:])
        else:
            judged[item[1]] = item[2]
    for other, subject, offset in offsets:  # once every subject has its value
        judged[other] = judged[subject] + offset
    return Measured(mean=mean, judged=judged, windows=windows)


@pytest.mark.parametrize("windows", [Windows(), Windows(0.6)], ids=["100hr", "0.6hr"])
@pytest.mark.parametrize("key", list(PAPER))
def test_each_rows_printed_rule_and_its_judgement_agree(key, windows):
    """Read each row's printed criterion as text, and put values just inside and just outside
    what the text says (1e-6 from each edge) into the row's criterion: it agrees exactly where
    the printed rule says it should."""
    crit = PAPER[key].criterion
    parts = [_probes(subj, clause, windows) for subj, clause in _clauses(str(crit))]
    assert parts, key
    # a value every part accepts, then each part's probes with the others held there
    base = [put(ok[0]) for put, ok, _ in parts]
    assert crit(_measured(base, windows)) is True, (key, str(crit))
    for k, (put, ok, bad) in enumerate(parts):
        others = base[:k] + base[k + 1:]
        for v in ok:
            assert crit(_measured(others + [put(v)], windows)) is True, (key, str(crit), v)
        for v in bad:
            assert crit(_measured(others + [put(v)], windows)) is False, (key, str(crit), v)


@pytest.mark.parametrize("key", list(PAPER))
def test_a_criterion_without_its_value_is_not_judged(key):
    """NaN (or a missing judged value) is n/a, never 'differs'."""
    from cellsheet.analysis.metrics import Measured

    assert PAPER[key].criterion(Measured(mean=math.nan, windows=Windows())) is None


def test_every_row_is_data():
    """Each row names its paper value, source, a criterion object and a metric; the text in
    the table is the criterion's own."""
    from cellsheet.analysis.comparison import ROWS
    from cellsheet.analysis.criteria import Criterion

    assert [r.key for r in ROWS] == list(PAPER) and len(ROWS) == 33
    for r in ROWS:
        assert isinstance(r.criterion, Criterion) and callable(r.metric)
        assert r.paper and r.source and r.quantity
    # the rule text in a produced row is str(criterion)
    fast = ConditionRuns("x/c00", "x", _scene(), [
        _run(s, speed=2.5, border_slope=2.5, n_end=3000, bulk_speed=2) for s in (1, 2)])
    for row in comparison_table([fast])[0]:
        assert row.criterion == str(PAPER[row.key].criterion)
