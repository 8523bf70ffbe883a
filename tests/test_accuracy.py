"""The accuracy study (cellsheet accuracy): a reduced study on a small sheet gives the
theoretical deterministic orders, the table has its columns, the CLI writes the files, bad
knobs are one-line errors, and the weak errors tell a real difference from noise."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from cellsheet.accuracy import (CSV_COLUMNS, integrator_orders, parse_knobs, pareto, plan_study,
                                run_study, weak_error, write_outputs)
from cellsheet.cli import main
from cellsheet.errors import SceneError

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "hexanematic.toml"
SMALL = ["initial.columns=8", "initial.rows=8"]
LADDER = "dt=0.02,0.01,0.005,0.0025"


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    plan = plan_study(SCENE, overrides=SMALL, horizon=0.2, runs=3,
                      knobs=parse_knobs([LADDER, "boundary.ghost_spacing=1,2",
                                         "tolerance=0.01"]))
    s = run_study(plan)
    out = tmp_path_factory.mktemp("accuracy")
    write_outputs(s, out)
    return s, out


@pytest.mark.parametrize("integrator", ["euler_maruyama", "stochastic_heun",
                                        "semi_implicit_euler"])
def test_fitted_deterministic_order_is_the_theoretical_one(study, integrator):
    s, _ = study
    order = s.orders[integrator]
    theory = integrator_orders()[integrator]["deterministic"]  # what the rule declares
    assert abs(order["fitted"] - theory) < 0.25, order
    assert order["dts"] == [0.0025, 0.005, 0.01, 0.02]
    errors = order["errors"]
    assert all(0 < a < b for a, b in zip(errors, errors[1:]))  # smaller dt, smaller error


def test_the_references_are_finer_than_every_setting(study):
    s, _ = study
    p = s.plan
    assert p.stochastic_reference.dt == 0.0025 and p.deterministic_reference.dt == 0.0025 / 4
    assert p.deterministic_reference.integrator == "stochastic_heun"
    # noise and division are off in the deterministic runs
    off = {o.split(".")[1] for o in p.deterministic_off}
    assert off == {"ou_noise", "division", "division_timer", "area_gate", "velocity_gate",
                   "shape_gate"}


def test_csv_has_one_row_per_knob_value_and_every_column(study):
    s, out = study
    with open(out / "accuracy.csv") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == tuple(CSV_COLUMNS)
    body = [dict(zip(rows[0], r)) for r in rows[1:]]
    # four dt for each of three integrators, two spacings, the reference (Heun at the finest
    # dt with the noise's exact transition)
    assert len(body) == 4 * 3 + 2 + 1 + 2  # and one tolerance for each of two integrators
    assert [r["knob"] for r in body].count("boundary.ghost_spacing") == 2
    for r in body:
        assert r["status"] == "ok"
        for col in ("wall_seconds", "cpu_seconds", "wall_seconds_run", "cpu_seconds_run"):
            assert float(r[col]) > 0
        assert float(r["strong_error"]) > 0
    ref = [r for r in body if r["reference"] == "stochastic"]
    assert len(ref) == 1 and ref[0]["integrator"] == "stochastic_heun" and \
        float(ref[0]["dt"]) == 0.0025 and ref[0]["knob"] == "reference" and \
        "scheme='exact'" in ref[0]["set"]
    coarse = next(r for r in body if r["integrator"] == "euler_maruyama" and r["dt"] == "0.02")
    for name in ("mean_speed", "border", "area_profile", "hexatic_profile"):
        assert float(coarse[f"{name}_ci"]) > 0 and float(coarse[f"{name}_spread"]) > 0
    assert (out / "accuracy.png").stat().st_size > 10_000
    assert (out / "summary.json").exists()


def test_tolerance_rows_are_adaptive_runs_on_the_same_axes(study):
    """The tolerance knob runs each integrator with an error estimate; its rows carry the
    steps tried, and the recommendation compares the loosest tolerance inside the spread
    with the cheapest fixed step inside it."""
    s, _ = study
    rows = [r for r in s.table if r["knob"] == "tolerance"]
    assert sorted(r["integrator"] for r in rows) == ["semi_implicit_euler", "stochastic_heun"]
    for r in rows:
        assert r["status"] == "ok" and r["set"] == "run.tolerance=0.01"
        # 0.2 hr in steps the controller chose: fewer than the 20 of the scene's dt
        assert 2 <= r["attempts_run"] < 20 and np.isfinite(r["strong_error"])
    fixed = {r["attempts_run"] for r in s.table if r["knob"] == "dt" and r["dt"] == 0.01}
    assert fixed == {20.0}
    rec = s.recommendation["tolerance"]
    if rec.get("tolerance") is not None and "cheapest_fixed" in rec:
        assert rec["cpu_vs_cheapest_fixed"] == pytest.approx(
            rec["cpu_seconds_run"] / rec["cheapest_fixed_cpu_seconds_run"])


def test_weak_error_tells_a_real_difference_from_noise():
    rng = np.random.default_rng(0)
    ref = rng.normal(5.0, 1.0, 8)
    noise = rng.normal(0.0, 0.3, 8)
    noisy = ref + (noise - noise.mean()) + 0.02  # a true difference far below the noise
    within = weak_error(noisy, ref)
    assert within.within_noise and abs(within.error) < within.ci
    assert within.spread == pytest.approx(np.std(ref, ddof=1))
    shifted = weak_error(noisy + 1.0, ref)
    assert not shifted.within_noise and shifted.error == pytest.approx(within.error + 1.0)
    # profiles: one shifted bin out of ten is found, and reported as the largest
    prof = rng.normal(0.0, 1.0, (8, 10))
    jitter = rng.normal(0.0, 0.1, (8, 10))
    other = prof + jitter - jitter.mean(axis=0)
    assert weak_error(other, prof).within_noise
    other[:, 7] += 2.0
    w = weak_error(other, prof)
    assert not w.within_noise and w.error == pytest.approx(2.0, abs=0.2)


def test_profile_intervals_are_corrected_for_the_number_of_bins():
    """A bin difference beyond its own 95 % interval but inside the Bonferroni-corrected one
    is noise for a ten-bin profile, not for a single value."""
    from scipy import stats

    rng = np.random.default_rng(1)
    d = rng.normal(0.0, 1.0, (8, 10))
    d = (d - d.mean(axis=0)) / d.std(axis=0, ddof=1)  # every bin: mean 0, sd 1
    single = stats.t.ppf(0.975, 7) / np.sqrt(8)
    corrected = stats.t.ppf(1 - 0.025 / 10, 7) / np.sqrt(8)
    d[:, 3] += 0.5 * (single + corrected)
    ref = rng.normal(0.0, 1.0, (8, 10))
    assert weak_error(ref + d, ref).within_noise
    assert not weak_error(ref[:, 3] + d[:, 3], ref[:, 3]).within_noise


def test_pareto_front():
    pts = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (0.5, 9.0), (5.0, 1.0)]
    assert pareto(pts) == [4, 0, 1, 3]


@pytest.mark.figures
def test_cli_writes_the_study(tmp_path, capsys):
    out = tmp_path / "acc"
    code = main(["accuracy", str(SCENE), *[a for s in SMALL for a in ("--set", s)],
                 "-o", str(out), "--horizon", "0.1", "--runs", "2",
                 "--knobs", "dt=0.02,0.01", "boundary.tessellation"])
    assert code == 0
    text = capsys.readouterr().out
    assert "euler_maruyama: fitted order" in text and "stochastic_heun: fitted order" in text
    with open(out / "accuracy.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["knob"], r["value"], r["integrator"]) for r in rows] == [
        # every installed integrator that declares its orders, by name
        ("dt", "0.02", "euler_maruyama"), ("dt", "0.02", "semi_implicit_euler"),
        ("dt", "0.02", "stochastic_heun"),
        ("dt", "0.01", "euler_maruyama"), ("dt", "0.01", "semi_implicit_euler"),
        ("dt", "0.01", "stochastic_heun"),
        ("boundary.tessellation", "track", "stochastic_heun"),
        ("boundary.tessellation", "insert", "stochastic_heun"),
        ("boundary.tessellation", "rebuild", "stochastic_heun"),
        ("reference", "0.01", "stochastic_heun")]  # at the finest dt, exact noise
    # the three ways of refreshing the tessellation give the same tessellation
    assert len({r["strong_error"] for r in rows[6:9]}) == 1
    assert (out / "accuracy.png").exists()


@pytest.mark.parametrize("args, message", [
    (["--knobs", "dtt"], "--knobs: unknown knob 'dtt' (did you mean 'dt'?)"),
    (["--knobs", "dt=0.01,-1"], "--knobs dt: expected a positive number, got '-1'"),
    (["--knobs", "integrator=rk4"], "--knobs integrator: 'rk4' is not an integrator rule"),
    (["--horizon", "0.015", "--knobs", "dt=0.01"], "is not a whole number of steps"),
    (["--runs", "1"], "--runs must be >= 2"),
    (["--knobs", "boundary.r_offset=0.5", "--set", "boundary.ghost_spacing=-1"],
     "key 'boundary.ghost_spacing': must be > 0.0"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, args, message):
    out = tmp_path / "acc"
    assert main(["accuracy", str(SCENE), "-o", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cellsheet: error: ") and message in err
    assert err.count("\n") == 1
    assert not out.exists()  # nothing ran, nothing written


def test_missing_output_directory_is_an_error(capsys):
    assert main(["accuracy", str(SCENE), "--knobs", "dt"]) == 2
    assert "give the output directory with -o DIR" in capsys.readouterr().err


def test_parse_knobs_keeps_order_and_rejects_repeats():
    assert parse_knobs(["dt=0.02,0.01", "integrator"]) == [("dt", (0.02, 0.01)),
                                                           ("integrator", None)]
    with pytest.raises(SceneError, match="named twice"):
        parse_knobs(["dt", "dt=0.01"])
