"""Adaptive time steps (run.tolerance): the noise that survives a rejection, the controller,
events at their times, reproducibility across a resume, and a stiff sheet."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from cellsheet.errors import NumericalInstabilityError, SceneError
from cellsheet.noise import NoisePaths
from cellsheet.runner import prepare_run, resume_run
from cellsheet.scene import load_scene
from cellsheet.scheduler import Simulation
from cellsheet.stability import stable_dt
from cellsheet.stepping import PIController

REFERENCE = "cellsheet:hexanematic"
HEUN = ["rules.semi_implicit_euler.enabled=false", "rules.stochastic_heun.enabled=true"]


def small(*extra, columns=10, rows=10):
    return load_scene(REFERENCE, HEUN + [f"initial.columns={columns}", f"initial.rows={rows}",
                                         "output.path=", "output.figure=false", *extra])


# -- the noise paths on their own -------------------------------------------------------------
def _ou_path(rule, n=20000, tau=1.0, seed=3, memory=True):
    """η of n independent cells sampled on a run of attempts that ``rule(drawn)`` rejects
    or accepts, landing exactly on t = 1.0 and t = 1.5; returns (η(1.0), η(1.5), rejections)."""
    rng = np.random.default_rng(seed)
    paths = NoisePaths(rng)
    ids = np.arange(n)
    eta = rng.normal(0.0, math.sqrt(0.5 / tau), (n, 2))
    t, marks, out, rejections = 0.0, [1.0, 1.5], {}, 0
    steer = np.random.default_rng(seed + 1)
    while marks:
        h = min(steer.uniform(0.05, 0.3), marks[0] - t)
        while True:
            trial = paths.ou("eta", tau, ids, eta, t, h)
            if rule(trial, h):
                break
            rejections += 1
            if memory:
                paths.reject()
            else:
                paths._pending.clear()  # what a memoryless retry would do: forget the draw
            h *= steer.uniform(0.3, 0.9)
        eta = trial
        t += h
        paths.accept(t)
        if math.isclose(t, marks[0], abs_tol=1e-12):
            out[marks.pop(0)] = eta.copy()
            t = float(round(t, 12))
    return out[1.0], out[1.5], rejections


def _check_ou(a, b, tau=1.0):
    var = 1.0 / (2.0 * tau)
    n = a.size
    assert abs(a.mean()) < 4.0 * math.sqrt(var / n)
    assert abs(a.var() / var - 1.0) < 4.0 * math.sqrt(2.0 / n)
    assert abs(b.var() / var - 1.0) < 4.0 * math.sqrt(2.0 / n)
    rho = np.corrcoef(a.ravel(), b.ravel())[0, 1]
    want = math.exp(-0.5 / tau)
    assert abs(rho - want) < 4.0 * (1.0 - want**2) / math.sqrt(n)


def test_ou_statistics_are_exact_whatever_the_rejections():
    """Half the attempts rejected at random: mean 0, variance 1/(2τ), correlation e^{-Δt/τ}."""
    flip = np.random.default_rng(11)
    a, b, rejections = _ou_path(lambda drawn, h: flip.random() < 0.5)
    assert rejections > 10
    _check_ou(a, b)


def test_rejections_that_depend_on_the_noise_do_not_bias_it():
    """Attempts rejected when the drawn values are large (50 cells per run, 160 runs): with
    memory (a rejected attempt's values are knots the path must pass through) the statistics
    stay exact; a retry that forgets them biases the variance low, so this test could fail."""

    def picky(drawn, h):
        return h < 0.04 or np.mean(drawn**2) < 0.5

    def many(memory):
        runs = [_ou_path(picky, n=50, seed=seed, memory=memory) for seed in range(80)]
        return (np.concatenate([r[0] for r in runs]), np.concatenate([r[1] for r in runs]),
                sum(r[2] for r in runs))

    a, b, rejections = many(True)
    assert rejections > 100
    _check_ou(a, b)
    a2, _, _ = many(False)
    assert a2.var() / 0.5 < 1.0 - 4.0 * math.sqrt(2.0 / a2.size)  # biased without memory


def test_wiener_bridge_keeps_increments_independent_and_of_variance_h():
    rng = np.random.default_rng(5)
    paths, n = NoisePaths(rng), 40000
    ids = np.arange(n)
    whole = paths.wiener("w", ids, 0.0, 1.0)  # attempt over [0, 1], rejected
    paths.reject()
    first = paths.wiener("w", ids, 0.0, 0.4)  # bridged
    paths.accept(0.4)
    second = paths.wiener("w", ids, 0.4, 0.6)  # ends on the knot
    paths.accept(1.0)
    np.testing.assert_allclose(first + second, whole, atol=1e-12)  # the path passes the knot
    for inc, h in ((first, 0.4), (second, 0.6)):
        assert abs(inc.var() / h - 1.0) < 4.0 * math.sqrt(2.0 / inc.size)
    assert abs(np.corrcoef(first.ravel(), second.ravel())[0, 1]) < 4.0 / math.sqrt(first.size)
    assert paths.knots == 0


def test_a_new_cell_draws_afresh_and_the_knots_round_trip_a_checkpoint():
    rng = np.random.default_rng(1)
    paths = NoisePaths(rng)
    x0 = np.zeros((3, 2))
    paths.ou("eta", 0.5, np.array([4, 7, 9]), x0, 0.0, 0.2)
    paths.reject()
    state = paths.state()
    again = NoisePaths(np.random.default_rng(2))
    again.load(state)
    assert again.state() == state
    # a cell born after the rejection (id 12) and a removed one (id 7) need no bookkeeping
    ids = np.array([4, 9, 12])
    rng_a, rng_b = np.random.default_rng(8), np.random.default_rng(8)
    paths.rng, again.rng = rng_a, rng_b
    np.testing.assert_array_equal(paths.ou("eta", 0.5, ids, np.zeros((3, 2)), 0.0, 0.2),
                                  again.ou("eta", 0.5, ids, np.zeros((3, 2)), 0.0, 0.2))


def test_fixed_steps_draw_what_the_rules_drew_before():
    """Without knots an increment is √h ξ with ξ = rng.standard_normal((N, 2))."""
    h = 0.01
    got = NoisePaths(np.random.default_rng(4)).wiener("eta", np.arange(5), 3.0, h)
    want = np.random.default_rng(4).standard_normal((5, 2)) * math.sqrt(h)
    np.testing.assert_array_equal(got, want)


# -- the controller ---------------------------------------------------------------------------
def test_only_runs_that_can_reject_a_step_keep_its_draws():
    """Fixed steps never reject one, so their draws are not copied for a redo; a rejection
    there would be a bug, and says so instead of drawing a new path silently."""
    fixed = Simulation(small())
    halving = Simulation(small("run.adaptive=true"))
    controlled = Simulation(small("run.tolerance=0.01"))
    assert (fixed.noise.remember, halving.noise.remember, controlled.noise.remember) == (
        False, True, True)
    fixed.run(3)
    halving.run(3)
    for sim in (fixed, halving):
        sim.noise.wiener("probe", np.arange(4), sim.time, 0.01)
    assert not fixed.noise._pending and set(halving.noise._pending) == {"probe"}
    with pytest.raises(RuntimeError, match="keep no draws"):
        fixed.noise.reject()


def test_controller_shrinks_on_rejection_and_never_grows_right_after_one():
    ctl = PIController(dt_min=1e-4, dt_max=0.05, h=0.01)
    ctl.rejected(0.01, 9.0)
    assert ctl.h < 0.01 * 0.9 / 3.0 + 1e-12
    shrunk = ctl.h
    ctl.accepted(shrunk, 1e-6)  # a tiny error right after a rejection: no growth
    assert ctl.h <= shrunk
    ctl.accepted(ctl.h, 1e-6)
    assert ctl.h == pytest.approx(2.0 * shrunk)  # then at most ×2
    ctl.h = 1.0
    assert ctl.propose() == 0.05


def test_stable_dt_is_where_heuns_spectral_radius_reaches_one():
    from cellsheet.stability import spectral_radius
    from cellsheet_rules.integrators import StochasticHeun

    step = StochasticHeun.oscillator_step
    lim = stable_dt(step, 1.53, 562.8)
    assert 0.02 < lim < 0.04
    assert spectral_radius(step, 1.53, 562.8, 0.99 * lim) <= 1.0 + 1e-12
    assert spectral_radius(step, 1.53, 562.8, 1.01 * lim) > 1.0


# -- in a run -------------------------------------------------------------------------------------
def test_tolerance_needs_an_integrator_with_an_error_estimate():
    scene = load_scene(REFERENCE, ["run.tolerance=0.01", "output.path=",
                                   "rules.semi_implicit_euler.enabled=false",
                                   "rules.euler_maruyama.enabled=true"])
    with pytest.raises(SceneError, match="run.tolerance.*euler_maruyama"):
        Simulation(scene)
    with pytest.raises(SceneError, match="run.adaptive"):
        Simulation(small("run.tolerance=0.01", "run.adaptive=true"))


def test_frames_land_on_their_times_and_divisions_on_accepted_states(tmp_path):
    scene = small("run.tolerance=0.003", "run.steps=150", "output.every=50",
                  "rules.area_gate.R_d=2.0")  # small cells divide too: divisions early
    run = prepare_run(scene, output=tmp_path / "a.h5")
    summary = run.execute()
    sim = run.sim
    assert summary.step == 150 and sim.time == 1.5
    with h5py.File(tmp_path / "a.h5", "r") as f:
        steps, times = f["frames/step"][:], f["frames/time"][:]
        np.testing.assert_array_equal(steps, np.arange(0, 151, 50))
        np.testing.assert_array_equal(times, steps * 0.01)  # exactly, not to round-off
        accepted = f["steps/time"][:]
        dt = f["steps/dt"][:]
        assert len(accepted) == sim.steps_taken
        assert accepted[-1] == 1.5 and np.all(np.diff(accepted) > 0)
        assert dt.max() > 0.0125  # it did take steps longer than run.dt
        assert f["steps/error"][:].max() <= 1.0
    births = sim.tissue["birth_time"][sim.tissue["parent"] >= 0]
    assert len(births)  # divisions happened, each at an accepted state
    assert np.isin(births, accepted).all()


def _forced(extra=()):
    # the displacement guard refuses every step that moves a cell by more than 10 % of a
    # radius: the controller grows into it again and again, so one attempt in seven is
    # rejected
    return small("run.tolerance=0.01", "run.max_step_fraction=0.1", "run.steps=120",
                 "output.every=40", "output.checkpoint_every=40", *extra, columns=8, rows=8)


def test_forced_rejections_rerun_and_resume_bit_identically(tmp_path):
    full = prepare_run(_forced(), output=tmp_path / "full.h5")
    full.execute()
    assert full.sim.steps_rejected > 15  # rejections happened
    assert full.sim.noise.from_knots > 15  # and their retries bridged what they had drawn
    again = prepare_run(_forced(), output=tmp_path / "again.h5")
    again.execute()
    half = prepare_run(_forced(["run.steps=80"]), output=tmp_path / "half.h5")
    half.execute()
    resumed = resume_run(tmp_path / "half.h5", steps=120)
    resumed.execute()
    with h5py.File(tmp_path / "full.h5", "r") as a:
        for other in ("again.h5", "half.h5"):
            with h5py.File(tmp_path / other, "r") as b:
                for name in ("frames/time", "cells/id", "cells/position", "cells/velocity",
                             "cells/motility", "steps/time", "steps/dt", "steps/rejected"):
                    np.testing.assert_array_equal(a[name][:], b[name][:], err_msg=other + name)
    np.testing.assert_array_equal(full.sim.tissue["eta"], resumed.sim.tissue["eta"])


def test_ou_statistics_of_a_run_with_forced_rejections():
    """η of every cell at the ticks 0.2 hr apart: variance 1/(2τ), correlation e^{-Δt/τ},
    in a run whose attempts are rejected often (the exact transition: scheme auto)."""
    tau = 0.1
    sim = Simulation(_forced([f"rules.ou_noise.tau={tau}"]))
    seen = {}

    class Eta:
        name, every, reads = "eta_probe", 20, frozenset({"eta"})

        from cellsheet.hooks import hookimpl

        @hookimpl
        def cellsheet_observe(self, sim, tissue):
            seen[sim.step_index] = dict(zip(tissue.ids.tolist(), tissue["eta"].copy()))

    sim.add_rule(Eta())
    sim.run(100)
    assert sim.steps_rejected > 15 and sim.noise.from_knots > 15
    var = 0.5 / tau
    ticks = (20, 40, 60, 80, 100)  # 0.2 hr = 2τ apart
    ids = sorted(set.intersection(*(set(seen[k]) for k in ticks)))  # cells there throughout
    values = np.array([[seen[k][i] for i in ids] for k in ticks])
    n = values.size
    assert abs(values.var() / var - 1.0) < 4.0 * math.sqrt(2.0 / n)
    lag = np.corrcoef(values[:-1].ravel(), values[1:].ravel())[0, 1]
    want = math.exp(-0.2 / tau)
    assert abs(lag - want) < 4.0 / math.sqrt(values[:-1].size)


def test_unreachable_tolerance_is_one_line_naming_the_keys():
    sim = Simulation(small("run.tolerance=1e-9", "run.dt_min=0.005"))
    with pytest.raises(NumericalInstabilityError, match="run.tolerance cannot be met.*run.dt_min"):
        sim.run(10)


@pytest.mark.parametrize("integrator", ["stochastic_heun", "semi_implicit_euler"])
def test_a_stiff_sheet_adaptive_stays_stable_where_the_fixed_step_of_equal_cost_fails(
        integrator):
    """A compressed (2.5 µm² cells), strongly jittered (0.45 spacings) 16 x 16 sheet near its
    stability limit, for 1 hr (benchmarks/bench_adaptive_stiff.py prints the figures): the
    adaptive run reaches the end; the same integrator at its mean step (the same number of
    steps tried), and even at 0.8 of it, is stopped by the displacement guard."""
    switch = HEUN if integrator == "stochastic_heun" else []
    stiff = ["initial.columns=16", "initial.rows=16", "initial.mean_area=2.5",
             "initial.jitter=0.45", "initial.x_start=4.0", "run.stability_check=off",
             "output.path="]
    run = prepare_run(load_scene(REFERENCE, switch + stiff + ["run.tolerance=0.01"]),
                      output=False)
    run.sim.run(100)
    sim = run.sim
    assert sim.time == 1.0
    mean_dt = sim.time / (sim.steps_taken + sim.steps_rejected)
    for factor in (1.0, 0.8):
        fixed = prepare_run(load_scene(REFERENCE, switch + stiff +
                                       [f"run.dt={factor * mean_dt!r}"]), output=False)
        with pytest.raises(NumericalInstabilityError, match="moved"):
            fixed.sim.run(int(round(1.0 / (factor * mean_dt))))


def test_a_run_stopped_between_ticks_resumes_bit_identically(tmp_path):
    """A stop request lands between two ticks of run.dt: the checkpoint holds that state (off
    the frames' grid), and the resumed run equals the uninterrupted one, /steps included."""
    from cellsheet.errors import Interrupted
    from cellsheet.hooks import hookimpl

    class StopOnce:
        name, reads = "stop_once", frozenset()  # no `every`: after every accepted step

        def __init__(self):
            self.seen = 0

        @hookimpl
        def cellsheet_observe(self, sim):
            self.seen += 1
            if self.seen == 25 and not sim._on_tick:
                sim.stop_requested = "test"

    full = prepare_run(_forced(), output=tmp_path / "full.h5")
    full.execute()
    stop = StopOnce()
    cut = prepare_run(_forced(), output=tmp_path / "cut.h5", observers=[stop])
    with pytest.raises(Interrupted):
        cut.execute()
    assert cut.sim.step_index < 120 and not cut.sim._on_tick  # stopped off the grid
    resumed = resume_run(tmp_path / "cut.h5")
    resumed.execute()
    with h5py.File(tmp_path / "full.h5", "r") as a, h5py.File(tmp_path / "cut.h5", "r") as b:
        for name in ("frames/time", "cells/id", "cells/position", "cells/velocity",
                     "steps/time", "steps/dt", "steps/error", "steps/rejected"):
            np.testing.assert_array_equal(a[name][:], b[name][:], err_msg=name)


def test_the_norm_is_the_rms_of_errors_over_their_tolerances():
    from types import SimpleNamespace

    from cellsheet.stepping import Tolerance

    run = SimpleNamespace(tolerance=0.01, tolerance_velocity=0.0, tolerance_relative=0.0,
                          dt=0.02)
    tol = Tolerance.of(run)
    assert tol.velocity == pytest.approx(0.5)  # tolerance / dt: the same position over one dt
    ex = np.array([[0.01, 0.0], [0.0, 0.0]])
    ev = np.array([[0.0, 0.0], [0.0, 1.0]])
    zero = np.zeros((2, 2))
    # scaled errors 1 and 2 among four components of two cells: √((1 + 4) / 8)
    assert tol.norm(ex, ev, zero, zero, zero) == pytest.approx(math.sqrt(5 / 8))
    rel = Tolerance(0.01, 0.5, relative=0.1)
    fast = np.array([[0.0, 0.0], [0.0, 5.0]])  # the second cell's speed 5: its scale 0.5 + 0.5
    assert rel.norm(ex, ev, zero, fast, zero) == pytest.approx(math.sqrt(2 / 8))
    assert Tolerance.of(SimpleNamespace(tolerance=0.0)) is None
