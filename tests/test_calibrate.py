"""cellsheet calibrate: a planted parameter is recovered from a synthetic target; the study is
the same whatever the number of workers, and a killed study resumes to the same trials;
bad targets files and --param are one-line errors naming file, line and key."""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cellsheet import load_scene
from cellsheet.calibration import (BASE, Targets, calibrate, evaluate, load_targets,
                                   plan_calibration, run_calibration, run_one, run_overrides,
                                   trial_rows)
from cellsheet.cli import main
from cellsheet.errors import CalibrationError

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "hexanematic.toml"
# 100 cells that divide within the first hour; a frame every 0.1 hr
SMALL = ["initial.columns=10", "initial.rows=10", "output.every=10", "rules.area_gate.R_d=3.0",
         "rules.division_timer.initial_max=0.5", "rules.division_timer.mean_cycle=0.5"]
U0 = "rules.pair_potential.U0"
PLANTED = 250.0
HORIZON = 0.6  # hr
# The mean speed over the steady window (0.12–0.6 hr of a 0.6 hr run) rises by ≈ 1 µm/hr per
# 100 µm²/hr² of U₀ around 250 (3.52, 3.66, 3.90 µm/hr at 230, 250, 270 for two seeds; 2.3
# at 100, 5.3 at 400), more than the ≈ 0.05 µm/hr between seeds: a tolerance of 0.15 µm/hr
# pins U₀ to about ± 16. One seed per trial (paired across trials) is enough; sampler seeds
# 0, 3, 7 and 21 all end within 7 of the planted 250 in 10 trials.
TOLERANCE = 0.15


def _client(n):
    from dask.distributed import Client, LocalCluster

    c = LocalCluster(n_workers=n, threads_per_worker=1, processes=False, dashboard_address=":0",
                     silence_logs=logging.ERROR)
    return c, Client(c, set_as_default=False)


@pytest.fixture(scope="module")
def threads():
    """One in-process worker (cheap to start)."""
    c, client = _client(1)
    yield client
    client.close()
    c.close()


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def study(scene, targets, params, *, trials, client=None, **kw):
    """``calibrate`` without writing the outputs (the PNG costs seconds)."""
    plan = plan_calibration(scene, targets, params, **kw)
    return run_calibration(plan, trials, client=client)


# -- recovering a planted value --------------------------------------------------------------
@pytest.fixture(scope="module")
def recovered(tmp_path_factory, threads):
    tmp = tmp_path_factory.mktemp("recover")
    # the synthetic target: the observable of runs at the planted value, as a trial runs them
    probe = write(tmp / "probe.toml", "[targets.speed]\nobservable = 'steady_speed'\n"
                                      "value = 0\ntolerance = 1\n")
    plan = plan_calibration(SCENE, probe, [f"{U0}=100:400"], runs=1, horizon=HORIZON,
                            overrides=SMALL, out=tmp / "probe")
    r = run_one({"scene": plan.scene_text, "source": plan.scene, "base_dir": str(ROOT),
                 "overrides": run_overrides(plan, {U0: PLANTED}, BASE, 0),
                 "h5": str(tmp / "planted.h5")})
    assert r["status"] == "done", r["error"]
    value = r["metrics"]["steady_speed"]
    targets = write(tmp / "targets.toml", f"""# the mean speed of U0 = {PLANTED}
[targets.speed]
observable = "steady_speed"
value = {value!r}
tolerance = {TOLERANCE}
""")
    start = time.perf_counter()
    result = calibrate(SCENE, targets, [f"{U0}=100:400"], trials=10, runs=1, horizon=HORIZON,
                       overrides=SMALL, out=tmp / "cal", startup=4, seed=3, client=threads)
    return result, value, time.perf_counter() - start


@pytest.mark.dask
def test_recovers_a_planted_parameter(recovered):
    result, value, _ = recovered
    best = result.best
    assert result.ran == 10 and len(result.study.trials) == 10
    # the best trial meets the target within its tolerance, at the planted value
    assert best.value <= 1.0
    assert abs(best.user_attrs["targets"]["speed"] - value) <= TOLERANCE
    assert abs(best.params[U0] - PLANTED) <= 20.0, best.params
    # and the observable is sensitive: far values miss it by many tolerances
    assert max(t.value for t in result.study.trials) > 25.0


@pytest.mark.dask
@pytest.mark.figures
def test_outputs(recovered):
    result, value, _ = recovered
    out = result.plan.out
    names = {p.name for p in result.files}
    assert names == {"trials.csv", "summary.json", "summary.md", "best_scene.toml",
                     "calibration.png"}
    with open(out / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["trial", "state", "loss", U0, "speed", "seconds", "error"]
    assert len(rows) == 10 and all(r["state"] == "complete" for r in rows)
    best = result.best
    r = rows[best.number]
    assert float(r["loss"]) == best.value and float(r[U0]) == best.params[U0]
    s = json.loads((out / "summary.json").read_text())
    assert s["best"]["trial"] == best.number and s["best"]["params"][U0] == best.params[U0]
    assert s["best"]["targets"][0]["value"] == value
    assert math.isclose(s["best"]["targets"][0]["term"], best.value)
    assert "| speed | steady_speed |" in (out / "summary.md").read_text()
    # the best scene runs as it is: the best value, the scene's own length (not the horizon)
    scene = load_scene(out / "best_scene.toml")
    assert scene.rules["pair_potential"].params.U0 == best.params[U0]
    assert scene.run.steps == load_scene(SCENE).run.steps
    assert scene.initial.columns == 10
    import matplotlib.image

    img = matplotlib.image.imread(out / "calibration.png")
    assert img.shape[0] > 200 and img.shape[1] > 600 and img[..., :3].std() > 0.05
    # only metrics are kept of each run
    runs = sorted((out / "runs").rglob("*"))
    assert not [p for p in runs if p.suffix == ".h5"]
    assert len([p for p in runs if p.suffix == ".json"]) == 10


@pytest.mark.dask
def test_score_reproduces_a_trials_loss(recovered, capsys):
    """`cellsheet score` with a trial's value given as --set runs what the trial ran (its
    seeds, its horizon) and gets its loss to the last bit."""
    result, value, _ = recovered
    best = result.best
    args = ["score", str(SCENE), "--targets", result.plan.targets.path, "--runs", "1",
            "--horizon", str(HORIZON), "--workers", "1"]
    for o in [*SMALL, f"{U0}={best.params[U0]!r}"]:
        args += ["--set", o]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"loss {best.value:.4g} (1 run per condition")
    from cellsheet.calibration import _fmt, score_scene

    line = next(x for x in out.splitlines() if x.split()[0] == "speed")
    assert line.split()[1] == _fmt(best.user_attrs["targets"]["speed"])

    s = score_scene(SCENE, result.plan.targets, runs=1, horizon=HORIZON, workers=1,
                    overrides=[*SMALL, f"{U0}={best.params[U0]!r}"])
    assert s.loss == best.value and s.values["speed"] == best.user_attrs["targets"]["speed"]


@pytest.mark.dask
def test_score_names_a_failed_run(tmp_path, capsys):
    targets = write(tmp_path / "t.toml", "[targets.speed]\nobservable = 'steady_speed'\n"
                                         "value = 1\ntolerance = 1\n")
    # far past the semi-implicit limit: the step guard stops the run
    args = ["score", str(SCENE), "--targets", str(targets), "--runs", "1", "--horizon", "0.2",
            "--workers", "1", "--set", "rules.pair_potential.U0=1e6"]
    for o in SMALL:
        args += ["--set", o]
    assert main(args) == 6
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cellsheet: error: base_r00 (condition base, "
                                               "seed ") and "numerical instability" in err[0]


@pytest.mark.dask
def test_rerun_with_other_targets_is_refused(recovered, tmp_path):
    result, value, _ = recovered
    other = write(tmp_path / "t.toml", f"[targets.speed]\nobservable = 'steady_speed'\n"
                                       f"value = {value!r}\ntolerance = 0.5\n")
    with pytest.raises(CalibrationError, match="another calibration .targets differ"):
        calibrate(SCENE, other, [f"{U0}=100:400"], trials=10, runs=1, horizon=HORIZON,
                  overrides=SMALL, out=result.plan.out, startup=4, seed=3)
    with pytest.raises(CalibrationError, match="params differ"):
        calibrate(SCENE, result.plan.targets, [f"{U0}=100:300"], trials=10, runs=1,
                  horizon=HORIZON, overrides=SMALL, out=result.plan.out, startup=4, seed=3)


@pytest.mark.dask
def test_more_trials_continue_the_study(recovered, threads):
    """The same command on a finished study runs nothing and keeps its trials."""
    result, _, _ = recovered
    again = study(SCENE, result.plan.targets, [f"{U0}=100:400"], trials=10, runs=1,
                      horizon=HORIZON, overrides=SMALL, out=result.plan.out, startup=4, seed=3,
                      client=threads)
    assert again.ran == 0 and again.best.number == result.best.number


# -- reproducibility and resume ----------------------------------------------------------------
# five trials, one run each under two conditions (the scene and κ = 0), two in flight
REPRO_TARGETS = """
[conditions.kappa0]
set = ["rules.propulsion.kappa=0"]

[targets.speed]
observable = "steady_speed"
value = 4.0
tolerance = 0.5

[targets.kappa0_speed]
observable = "steady_speed"
condition = "kappa0"
change_from = "base"
value = -0.5
tolerance = 0.2
"""
REPRO = dict(trials=5, runs=1, horizon=0.5, startup=2, seed=11, in_flight=2)


def _study_rows(result_or_plan, study=None):
    rows = trial_rows(result_or_plan.plan, result_or_plan.study) if study is None else \
        trial_rows(result_or_plan, study)
    for r in rows:
        r.pop("seconds")
    return rows


@pytest.fixture(scope="module")
def repro(tmp_path_factory, threads):
    tmp = tmp_path_factory.mktemp("repro")
    targets = write(tmp / "targets.toml", REPRO_TARGETS)
    result = study(SCENE, targets, [f"{U0}=100:400"], overrides=SMALL, out=tmp / "one",
                   client=threads, **REPRO)
    return targets, _study_rows(result)


@pytest.mark.dask
def test_same_study_whatever_the_number_of_workers(repro, tmp_path):
    targets, rows = repro
    assert [r["state"] for r in rows] == ["complete"] * 5
    c, client = _client(2)
    try:
        result = study(SCENE, targets, [f"{U0}=100:400"], overrides=SMALL,
                       out=tmp_path / "two", client=client, keep_runs=True, **REPRO)
    finally:
        client.close()
        c.close()
    assert _study_rows(result) == rows
    # --keep-runs keeps each run's file beside its metrics, and changes no number
    kept = sorted(p.name for p in (tmp_path / "two" / "runs" / "trial_0004").iterdir())
    assert kept == ["base_r00.h5", "base_r00.json", "kappa0_r00.h5", "kappa0_r00.json"]


def _finished(directory: Path) -> int:
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    journal = directory / "study.journal"
    if not journal.exists():
        return 0
    storage = JournalStorage(JournalFileBackend(str(journal)))
    if "calibration" not in optuna.get_all_study_names(storage):
        return 0
    study = optuna.load_study(study_name="calibration", storage=storage)
    return sum(t.state.is_finished() for t in study.get_trials(deepcopy=False))


def _kill_when_two_done(cmd, out: Path) -> int:
    """Start ``cmd`` in its own session, SIGKILL it (and every process it started) once the
    journal shows two finished trials; the number finished then."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and _finished(out) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        err = proc.communicate()[1].decode()
    done = _finished(out)
    assert 2 <= done < 5, f"the study ended before it could be killed ({done} trials): {err}"
    return done


def _journal_study(out: Path):
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return optuna.load_study(study_name="calibration", storage=JournalStorage(
        JournalFileBackend(str(out / "study.journal"))))


KILLED = """
import json, logging, sys
from dask.distributed import Client, LocalCluster
from cellsheet.calibration import plan_calibration, run_calibration
kw = json.loads(sys.argv[1])
trials = kw.pop("trials")
c = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0",
                 silence_logs=logging.ERROR)
run_calibration(plan_calibration(**kw), trials, client=Client(c))
"""


@pytest.mark.subprocess
@pytest.mark.dask
def test_killed_study_resumes_the_same_study(repro, tmp_path, threads):
    """SIGKILL a process running a study once two trials are done; the same call then runs
    only the rest (the trials that were running again, then the new ones), and the study
    equals the uninterrupted one."""
    targets, rows = repro
    out = tmp_path / "cal"
    kw = dict(scene=str(SCENE), targets=str(targets), params=[f"{U0}=100:400"],
              overrides=SMALL, out=str(out), **REPRO)
    done = _kill_when_two_done([sys.executable, "-c", KILLED, json.dumps(kw)], out)
    again = study(client=threads, **kw)
    assert again.ran == 5 - done < 5
    assert len(again.study.trials) == 5
    assert all(t.state.name == "COMPLETE" for t in again.study.trials)
    assert _study_rows(again) == rows


@pytest.mark.subprocess
@pytest.mark.dask
@pytest.mark.slow
def test_killed_command_resumes_the_same_study(repro, tmp_path):
    """The same through ``cellsheet calibrate`` on a local cluster of worker processes."""
    targets, rows = repro
    out = tmp_path / "cal"
    cmd = [sys.executable, "-m", "cellsheet.cli", "calibrate", str(SCENE), "--targets",
           str(targets), "--param", f"{U0}=100:400", "--trials", "5", "--runs", "1",
           "--horizon", "0.5", "--startup", "2", "--seed", "11", "--in-flight", "2",
           "--workers", "1", "-o", str(out)] + [a for s in SMALL for a in ("--set", s)]
    done = _kill_when_two_done(cmd, out)
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"5 trials in {out} ({5 - done} ran now, {done} already done" in again.stdout, \
        again.stdout
    study = _journal_study(out)
    assert len(study.trials) == 5 and all(t.state.name == "COMPLETE" for t in study.trials)
    plan = plan_calibration(SCENE, targets, [f"{U0}=100:400"], overrides=SMALL, out=out,
                            **{k: v for k, v in REPRO.items() if k != "trials"})
    assert _study_rows(plan, study) == rows


@pytest.mark.dask
def test_failed_trials_are_recorded(tmp_path, threads):
    """A trial whose runs fail (here a time step far too large) is a failed trial with its
    error; it counts towards --trials and is not run again."""
    targets = write(tmp_path / "t.toml", GOOD)
    kw = dict(runs=1, horizon=3.0, overrides=["initial.columns=8", "initial.rows=8",
                                                "output.every=1"], out=tmp_path / "cal")
    result = study(SCENE, targets, ["run.dt=0.3:0.6"], trials=2, client=threads, **kw)
    assert result.best is None and result.ran == 2
    rows = trial_rows(result.plan, result.study)
    assert [r["state"] for r in rows] == ["fail", "fail"]
    assert all(r["error"].startswith("base_r00: numerical instability at step") for r in rows)
    assert study(SCENE, targets, ["run.dt=0.3:0.6"], trials=2, client=threads, **kw).ran == 0


# -- the loss -----------------------------------------------------------------------------
def test_loss_of_values_ratios_and_changes(tmp_path):
    t = load_targets(write(tmp_path / "t.toml", """
[conditions.k0]
set = ["rules.propulsion.kappa=0"]
[conditions.unused]
set = ["rules.alignment.beta=0.1"]
[targets.a]
observable = "steady_speed"
value = 2.0
tolerance = 0.5
[targets.front]
observable = "area_profile[9]"
value = 30
tolerance = 10
[targets.ratio]
observable = "bulk_speed"
condition = "k0"
relative_to = "base"
value = 0.1
tolerance = 0.1
[targets.change]
observable = "n_end"
condition = "k0"
change_from = "base"
value = 0
tolerance = 0.05
"""))
    assert list(t.conditions) == ["base", "k0"]  # only the conditions the targets use
    prof = [1.0] * 10
    base = [{"steady_speed": 2.5, "bulk_speed": 2.0, "n_end": 100, "area_profile": prof[:9] + [20]},
            {"steady_speed": 3.5, "bulk_speed": 4.0, "n_end": 120, "area_profile": prof[:9] + [40]}]
    k0 = [{"steady_speed": 1.0, "bulk_speed": 0.5, "n_end": 110, "area_profile": prof},
          {"steady_speed": None, "bulk_speed": 0.7, "n_end": 110, "area_profile": prof}]
    results = {(c, k): m for c, runs in (("base", base), ("k0", k0)) for k, m in enumerate(runs)}
    loss, values, error = evaluate(t, results, 2)
    assert error is None
    assert values == pytest.approx({"a": 3.0, "front": 30.0, "ratio": 0.6 / 3.0,
                                    "change": 0.0})
    assert loss == pytest.approx(((3.0 - 2.0) / 0.5) ** 2 + 0 + ((0.2 - 0.1) / 0.1) ** 2 + 0)
    # an observable that is NaN in every run fails the trial, naming the target
    results[("base", 0)]["steady_speed"] = results[("base", 1)]["steady_speed"] = None
    loss, _, error = evaluate(t, results, 2)
    assert math.isnan(loss) and error.startswith("target a: steady_speed is undefined")


# -- bad input ------------------------------------------------------------------------------
GOOD = "[targets.speed]\nobservable = \"steady_speed\"\nvalue = 2.5\ntolerance = 0.5\n"
BAD_TARGETS = [
    ("[targets.speed]\nobservable = \"steady_sped\"\nvalue = 2.5\ntolerance = 0.5\n",
     ":2, key 'targets.speed.observable': unknown observable 'steady_sped' (did you mean "
     "'steady_speed'?)"),
    ("[targets.speed]\nobservable = \"steady_speed\"\nvalue = 2.5\n",
     ":1, key 'targets.speed': missing 'tolerance'"),
    ("[targets.speed]\nobservable = \"steady_speed\"\nvalue = 2.5\ntolerance = 0\n",
     ":4, key 'targets.speed.tolerance': must be > 0"),
    ("[targets.speed]\nobservable = \"steady_speed\"\nvalue = \"fast\"\ntolerance = 1\n",
     ":3, key 'targets.speed.value': expected a finite number, got 'fast'"),
    ("[targets.speed]\nobservable = \"steady_speed\"\nvalue = 2.5\ntolerence = 0.5\n",
     ":4, key 'targets.speed.tolerence': unknown key (did you mean 'tolerance'?)"),
    ("[targets.front]\nobservable = \"area_profile\"\nvalue = 30\ntolerance = 5\n",
     "key 'targets.front.observable': area_profile is a profile of 10 bins: pick one, e.g. "
     "area_profile[9]"),
    ("[targets.front]\nobservable = \"area_profile[10]\"\nvalue = 30\ntolerance = 5\n",
     "index 10 outside the 10 bins of area_profile (0 to 9)"),
    ("[targets.speed]\nobservable = \"steady_speed[2]\"\nvalue = 2.5\ntolerance = 1\n",
     "steady_speed is a number, not a profile: drop [2]"),
    (GOOD + "condition = \"kappa\"\n",
     ":5, key 'targets.speed.condition': unknown condition 'kappa'; conditions: base"),
    ("[conditions.k0]\nset = [\"rules.propulsion.kappa=0\"]\n" + GOOD
     + "condition = \"k0\"\nrelative_to = \"base\"\nchange_from = \"base\"\n",
     ":3, key 'targets.speed': give relative_to or change_from, not both"),
    (GOOD + "relative_to = \"base\"\n",
     ":5, key 'targets.speed.relative_to': relative_to names the target's own condition"),
    ("[conditions.k0]\nset = [\"rules.propulsion.kapa=0\"]\n" + GOOD + "condition = \"k0\"\n",
     ":2, key 'conditions.k0.set': rules.propulsion.kapa: unknown key (did you mean 'kappa'?)"),
    ("[conditions.k0]\nset = [\"run.seed=3\"]\n" + GOOD,
     ":2, key 'conditions.k0.set': cannot set run.seed"),
    ("[conditions.base]\nset = []\n" + GOOD,
     ":1, key 'conditions.base': 'base' is the scene itself"),
    ("[target.speed]\nobservable = \"steady_speed\"\n",
     ":1, key 'target': unknown section (did you mean 'targets'?)"),
    ("[targets.loss]\nobservable = \"steady_speed\"\nvalue = 2.5\ntolerance = 0.5\n",
     "key 'targets.loss': 'loss' is a column of trials.csv"),
    ("[conditions.k0]\nset = []\n", ": no targets"),
    ("[targets.speed]\nobservable = steady_speed\n", ":2: not valid TOML"),
]


def _cli_error(capsys, argv) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return code, lines[0]


@pytest.mark.parametrize("text, expect", BAD_TARGETS)
def test_bad_targets_file_is_one_line(tmp_path, capsys, text, expect):
    path = write(tmp_path / "targets.toml", text)
    code, line = _cli_error(capsys, ["calibrate", str(SCENE), "--targets", str(path),
                                     "--param", f"{U0}=100:400", "--trials", "2", "--runs",
                                     "1", "-o", str(tmp_path / "out")])
    assert code == 6
    assert line.startswith(f"cellsheet: error: {path}"), line
    assert expect in line, line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("param, expect", [
    ("rules.pair_potential.U00=1:2", "--param, key 'rules.pair_potential.U00': not a key of "
                                     "the scene (did you mean 'rules.pair_potential.U0'?)"),
    ("initial.kind=1:2", "key 'initial.kind': not a number (the scene has 'hexagonal')"),
    ("rules.velocity_gate.enabled=0:1", "not a number (the scene has True)"),
    (f"{U0}=400:100", "LO must be below HI, got '400:100'"),
    (f"{U0}=0:100:log", "a log range needs LO > 0"),
    (f"{U0}=1:100:lin", "expected LO:HI or LO:HI:log"),
    (f"{U0}=a:100", "LO and HI must be numbers"),
    ("initial.columns=5.5:10", "LO and HI must be integers"),
    ("run.seed=1:10", "cannot be calibrated: run seeds are those of the ensemble"),
    ("output.every=1:10", "cannot be calibrated: each run writes its own file"),
    (f"{U0}=-10:100", f"{U0}=-10 is not a valid value: must be >= 0"),
    (f"{U0}", "expected KEY=LO:HI[:log]"),
])
def test_bad_param_is_one_line(tmp_path, capsys, param, expect):
    path = write(tmp_path / "targets.toml", GOOD)
    code, line = _cli_error(capsys, ["calibrate", str(SCENE), "--targets", str(path),
                                     "--param", param, "--trials", "2", "--runs", "1",
                                     "-o", str(tmp_path / "out")])
    assert code == 6 and expect in line, line


def test_params_given_twice_and_integer_params(tmp_path):
    path = write(tmp_path / "targets.toml", GOOD)
    with pytest.raises(CalibrationError, match="given twice"):
        plan_calibration(SCENE, path, [f"{U0}=1:2", f"{U0}=3:4"], runs=1, out=tmp_path)
    plan = plan_calibration(SCENE, path, ["initial.columns=5:10:log", f"{U0}=1:2"], runs=3,
                            out=tmp_path, horizon=0.5)
    cols, u0 = plan.params
    assert cols.integer and cols.log and not u0.integer
    assert cols.override(7) == "initial.columns=7" and u0.override(1.5) == f"{U0}=1.5"
    assert isinstance(plan.targets, Targets) and len(plan.seeds) == 3
    ov = run_overrides(plan, {"initial.columns": 7, U0: 1.5}, BASE, 2)
    assert ov[-4:] == ["run.steps=50", f"run.seed={plan.seeds[2]}", 'output.path=""',
                       "output.checkpoint_every=0"]


def test_band_targets(tmp_path):
    """min/max: no loss inside the band, the distance to it in tolerances outside."""
    from cellsheet.calibration import load_targets

    path = tmp_path / "t.toml"
    path.write_text('[targets.fast]\nobservable = "speed_contrast"\nmin = 1.5\ntolerance = 0.5\n'
                    '[targets.speed]\nobservable = "steady_speed"\nmin = 2\nmax = 3\n'
                    'tolerance = 0.5\n')
    fast, speed = load_targets(path).targets
    assert fast.term(1.7) == 0.0 and fast.term(1.0) == pytest.approx(1.0)
    assert speed.term(2.5) == 0.0 and speed.term(3.5) == pytest.approx(1.0)
    assert speed.term(1.0) == pytest.approx(4.0)
    assert speed.criterion() == "in [2, 3] (± 0.5)" and fast.criterion() == "≥ 1.5 (± 0.5)"
    for body, words in (('min = 3\nmax = 2\n', "is above max"),
                        ('value = 2\nmin = 1\n', "not both"), ('', "missing 'value'")):
        path.write_text(f'[targets.x]\nobservable = "steady_speed"\ntolerance = 1\n{body}')
        with pytest.raises(CalibrationError, match=words):
            load_targets(path)


def test_an_undefined_observable_is_scored_at_its_stated_value(tmp_path):
    """``undefined``: a NaN ensemble value is scored as that value (a finite loss TPE can
    learn from) instead of failing the trial."""
    from cellsheet.calibration import evaluate, load_targets

    path = tmp_path / "t.toml"
    path.write_text('[targets.layer]\nobservable = "boundary_layer"\nmin = 0.45\nmax = 0.75\n'
                    'tolerance = 0.15\nundefined = 1.0\n'
                    '[targets.speed]\nobservable = "steady_speed"\nvalue = 2\ntolerance = 1\n')
    targets = load_targets(path)
    loss, values, error = evaluate(targets, {("base", 0): {"boundary_layer": math.nan,
                                                           "steady_speed": 2.0}}, 1)
    assert error is None and values["layer"] == 1.0
    assert loss == pytest.approx(((1.0 - 0.75) / 0.15) ** 2)
    path.write_text('[targets.layer]\nobservable = "boundary_layer"\nvalue = 0.6\n'
                    'tolerance = 0.15\n')
    loss, _, error = evaluate(load_targets(path), {("base", 0): {"boundary_layer": math.nan}},
                              1)
    assert math.isnan(loss) and "undefined" in error
