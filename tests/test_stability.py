"""``cellsheet check``: the integrators' stability limits against their closed forms, the
lattice analysis against a hand computation, the predicted growth rate against the one a short
noise-free run shows, and the command line (the report, and the warning of ``cellsheet run``)."""

from __future__ import annotations

import math
import re
from pathlib import Path
from types import SimpleNamespace

import attrs
import numpy as np
import pytest
from scipy.optimize import brentq

import cellsheet
from cellsheet.cli import main
from cellsheet.hooks import available_rules
from cellsheet.stability import (check_scene, equilibrium_area, hand_omega2, lattice_constants,
                                 oscillator_limit, run_check, spacing, spectral_radius)
from cellsheet_rules.forces import PairPotential, pair_force
from cellsheet_rules.integrators import EulerMaruyama, SemiImplicitEuler, StochasticHeun

ROOT = Path(__file__).resolve().parents[1]
# The numbers checked here are those of the previous reference (euler_maruyama, U0 = 200,
# U1 = 1, r_a = 1.5), kept as a variant; the calibrated reference is checked at the end
SCENE = ROOT / "examples" / "variants" / "expanding_gas.toml"
REFERENCE = ROOT / "examples" / "hexanematic.toml"
SMALL = ["initial.columns=8", "initial.rows=8", "run.stability_check=warn"]
SEMI = ["rules.euler_maruyama.enabled=false", "rules.semi_implicit_euler.enabled=true"]
QUIET = ["rules.ou_noise.enabled=false", "rules.propulsion.kappa=0"] + [
    f"rules.{r}.enabled=false" for r in
    ("division", "division_timer", "area_gate", "velocity_gate", "shape_gate")]
U0, U1, R_A = 200.0, 1.0, 1.5  # the previous reference's pair potential


def sets(items):
    return [a for s in items for a in ("--set", s)]


# -- integrators ----------------------------------------------------------------------------------
def heun_limit(alpha, dt):
    """|1 + z + z²/2| = 1 with z = dt(−α/2 ± i y/dt): a quadratic in y², the larger root."""
    eps = alpha * dt / 2
    p = 1 - eps + eps**2 / 2
    b = eps - eps**2 / 2
    y2 = 2 * (b + math.sqrt(b * b - (p * p - 1)))
    return y2 / dt**2 + alpha**2 / 4


@pytest.mark.parametrize("alpha, dt", [(1.0, 0.01), (1.0, 0.02), (0.3, 0.05), (5.0, 0.001)])
def test_limits_are_the_closed_forms(alpha, dt):
    assert oscillator_limit(EulerMaruyama.oscillator_step, alpha, dt) == \
        pytest.approx(alpha / dt, rel=1e-9)
    assert oscillator_limit(SemiImplicitEuler.oscillator_step, alpha, dt) == \
        pytest.approx((4 - 2 * alpha * dt) / dt**2, rel=1e-9)
    assert oscillator_limit(StochasticHeun.oscillator_step, alpha, dt) == \
        pytest.approx(heun_limit(alpha, dt), rel=1e-9)


def test_without_damping_euler_is_never_stable_and_the_symplectic_step_is_neutral():
    dt = 0.01
    assert oscillator_limit(EulerMaruyama.oscillator_step, 0.0, dt) == 0.0
    assert oscillator_limit(SemiImplicitEuler.oscillator_step, 0.0, dt) == \
        pytest.approx(4 / dt**2, rel=1e-9)
    assert spectral_radius(SemiImplicitEuler.oscillator_step, 0.0, 100.0, dt) == \
        pytest.approx(1.0, abs=1e-12)


def test_euler_growth_rate_is_the_modulus_of_its_complex_roots():
    """Above ω = α/2 the roots of λ² − (2 − αΔt)λ + 1 − αΔt + ω²Δt² are complex, ρ² their
    product."""
    alpha, w2, dt = 1.0, 167.0, 0.01
    rho = spectral_radius(EulerMaruyama.oscillator_step, alpha, w2, dt)
    assert rho == pytest.approx(math.sqrt(1 - alpha * dt + w2 * dt * dt), rel=1e-12)
    assert math.log(rho) / dt == pytest.approx(0.333, abs=1e-3)  # e every 3 hr


def test_the_steps_are_what_the_integrators_do():
    """One step of each rule on x'' = −αx' − ω²x (as drift dv = −αv − ω²x) is its matrix."""
    alpha, w2, dt = 0.7, 50.0, 0.03

    class Tissue:
        def __init__(self):
            self.position = np.array([[0.4, 0.0]])
            self.velocity = np.array([[-1.3, 0.0]])
            self.motility = np.zeros((1, 2))

    for rule in (EulerMaruyama(), SemiImplicitEuler()):
        t = Tissue()
        x, v = t.position[0, 0], t.velocity[0, 0]
        dv = -alpha * t.velocity - w2 * t.position
        rule.cellsheet_integrate(tissue=t, dv=dv, dm=np.zeros((1, 2)), dt=dt,
                                 **({"sim": SimpleNamespace(wants_error=False)}
                                    if isinstance(rule, SemiImplicitEuler) else {}))
        expect = rule.oscillator_step(alpha, w2, dt) @ [x, v]
        assert [t.position[0, 0], t.velocity[0, 0]] == pytest.approx(expect, rel=1e-12)


# -- the lattice by hand --------------------------------------------------------------------------
def reference_force(r, area):
    return pair_force(np.asarray(r, float), np.sqrt(np.asarray(area, float) / np.pi), U0, U1, R_A)


def test_pair_potential_provides_its_lattice_force():
    rule = PairPotential()
    r, area = np.linspace(1.0, 9.0, 17), 7.1
    assert np.array_equal(rule.lattice_pair_force(r, area), reference_force(r, area))


def test_equilibrium_area_of_the_reference():
    """r/a = √(2π/√3) at every density: the root of 2U₀(x/a)e^{−x²} = 2U₁(xa − a − r_a)."""
    x = math.sqrt(2 * math.pi / math.sqrt(3))
    a = brentq(lambda a: U0 * x / a * math.exp(-x * x) - U1 * (x * a - a - R_A), 1.0, 20.0)
    assert equilibrium_area(reference_force, 7.1) == pytest.approx(math.pi * a * a, rel=1e-8)
    assert 57 < math.pi * a * a < 58
    assert float(spacing(7.1)) / math.sqrt(7.1 / math.pi) == pytest.approx(x)


def test_hand_omega2_is_the_m_point_value_6kr_plus_2kt():
    """At 7.1 µm² no attraction acts (d < a + r_a): k_r and k_t from the repulsion alone."""
    area = 7.1
    a, d = math.sqrt(area / math.pi), float(spacing(area))
    g = 2 * U0 / a**2 * math.exp(-(d / a) ** 2)
    k_r, k_t = g * (2 * (d / a) ** 2 - 1), -g
    assert lattice_constants(reference_force, area) == pytest.approx((k_r, k_t), rel=1e-6)
    assert hand_omega2(reference_force, area) == pytest.approx(6 * k_r + 2 * k_t, rel=1e-9)
    assert 6 * k_r + 2 * k_t == pytest.approx(167.2, abs=0.1)


class FrozenPair(cellsheet.Rule):
    """The reference pair force with the area dependence frozen: a = √(7.1/π) for every cell.
    It has no lattice_pair_force, so the check must fall back on finite differences."""

    name = "frozen_pair"
    needs = frozenset({"neighbours"})

    @cellsheet.hookimpl
    def cellsheet_velocity_drift(self, tissue, geometry):
        nb = geometry.neighbours
        r = np.hypot(*nb.separation.T)
        f = pair_force(r, np.full_like(r, math.sqrt(7.1 / math.pi)), U0, U1, R_A) / r
        out = np.zeros((len(tissue), 2))
        np.add.at(out, nb.i, f[:, None] * nb.separation)
        return out


@pytest.fixture(scope="module")
def reference_report():
    return check_scene(cellsheet.load_scene(SCENE, SMALL))


def test_numeric_omega2_of_a_frozen_force_is_the_hand_value():
    """A rule without the method: "not analysed" for A*, numeric ω² within 1 % of 6k_r + 2k_t
    (the finite interior of the analysis sheet sits a little below the bulk)."""
    registry = {**available_rules(), "frozen_pair": FrozenPair}
    scene = cellsheet.load_scene(SCENE, SMALL + ["rules.pair_potential.enabled=false",
                                                 "rules.frozen_pair={}"], registry=registry)
    report = check_scene(scene, registry=registry)
    assert report.not_analysed == ("frozen_pair",) and report.pair_rules == ()
    assert report.equilibrium_area is None
    (initial,) = [m for m in report.modes if m.key == "initial"]
    assert initial.hand is None
    k_r, k_t = lattice_constants(reference_force, 7.1)
    assert initial.numeric == pytest.approx(6 * k_r + 2 * k_t, rel=0.01)
    assert "not analysed for A*: frozen_pair" in str(report)


def test_area_dependence_drops_out_on_the_perfect_lattice(reference_report):
    """Σ_j r̂_ij = 0 on a perfect lattice, so ∂a_i/∂x does not enter the Jacobian: the
    numeric ω² of the real pair potential equals the hand value of the frozen one."""
    (initial,) = [m for m in reference_report.modes if m.key == "initial"]
    assert initial.numeric == pytest.approx(initial.hand, rel=0.01)
    (eq,) = [m for m in reference_report.modes if m.key == "equilibrium"]
    assert eq.numeric == pytest.approx(eq.hand, rel=0.01)
    assert eq.hand == pytest.approx(33.8, abs=0.1)


def test_reference_regime(reference_report):
    r = reference_report
    assert r.regime == "compressed" and 57 < r.equilibrium_area < 58
    assert r.alpha1 == pytest.approx(1.0, rel=1e-6)
    assert r.limit("euler_maruyama") == pytest.approx(100.0, rel=1e-9)
    wall = [m for m in r.modes if m.key == "wall"]
    assert [m.hand for m in wall] == [200.0]
    assert {f.mode.key for f in r.unstable()} == {"initial", "wall"}
    assert r.margins()["initial"] == pytest.approx(1.66, abs=0.01)
    stretched = check_scene(cellsheet.load_scene(SCENE, SMALL + ["initial.mean_area=80"]))
    assert stretched.regime == "stretched"
    assert stretched.equilibrium_area == pytest.approx(r.equilibrium_area, rel=1e-6)


def test_cheap_run_check_gives_the_same_verdicts(reference_report):
    cheap = check_scene(cellsheet.load_scene(SCENE, SMALL), numeric="near")
    assert all(m.numeric is None for m in cheap.modes)  # no mode is near the limit of 100
    key = [(f.integrator, f.mode.key) for f in reference_report.findings]
    assert [(f.integrator, f.mode.key) for f in cheap.findings] == key
    # near a limit the numeric value is computed: dt such that α₁/dt = ω²_hand
    near = check_scene(cellsheet.load_scene(SCENE, SMALL + ["run.dt=0.006"]), numeric="near")
    assert [m.numeric is not None for m in near.modes if m.key == "initial"] == [True]


class PlainEuler(cellsheet.Rule):
    """An integrator without oscillator_step."""

    name = "plain_euler"

    @cellsheet.hookimpl
    def cellsheet_integrate(self, tissue, dv, dm, dt):
        tissue.position += tissue.velocity * dt
        tissue.velocity += dv * dt
        tissue.motility += dm * dt
        return True


def test_an_integrator_without_the_method_is_not_analysed():
    registry = {**available_rules(), "plain_euler": PlainEuler}
    scene = cellsheet.load_scene(SCENE, SMALL + ["rules.euler_maruyama.enabled=false",
                                                 "rules.plain_euler={}"], registry=registry)
    report = check_scene(scene, registry=registry, numeric="near")
    assert report.integrator == "plain_euler" and report.limit() is None
    assert report.unstable() == [] and report.margins() == {}
    assert "plain_euler: not analysed (no oscillator_step)" in str(report)
    assert {lim.integrator for lim in report.limits} >= {"plain_euler", "euler_maruyama",
                                                        "semi_implicit_euler", "stochastic_heun"}


# -- the growth rate a run shows ------------------------------------------------------------------
def relative_motion(sim, base, pairs, omega2):
    """RMS over neighbour pairs of the motion of the seeded run relative to the unseeded one,
    in the energy norm |Δv|² + ω²|Δx|² (the velocity alone oscillates within the growth)."""
    i, j = pairs
    dv = sim.tissue.velocity - base.tissue.velocity
    dx = sim.tissue.position - base.tissue.position
    rv, rx = dv[i] - dv[j], dx[i] - dx[j]
    return math.sqrt((rv**2).sum(1).mean() + omega2 * (rx**2).sum(1).mean())


def measured_rate(overrides, omega2, dt, hours=2.5, fit=(0.5, 2.5)):
    """A noise-free strip 40 columns long at the reference density, run twice: once as it is
    (it expands: it is compressed) and once with the M-point mode (alternate columns moving
    along x) added to the velocities at 10⁻³ µm/hr. Their difference is the linear motion of
    the mode; its amplitude on the neighbour pairs of the middle ten columns, far from the wall
    and the front, is fitted as log(amplitude) against time."""
    scene = cellsheet.load_scene(SCENE, overrides)
    base, sim = cellsheet.Simulation(scene), cellsheet.Simulation(scene)
    x = sim.tissue.position
    d = float(spacing(scene.initial.mean_area))
    column = np.rint((x[:, 0] - x[:, 0].min()) / (d * math.sqrt(3) / 2)).astype(int)
    sim.tissue.velocity[:, 0] += 1e-3 * (-1.0) ** column
    middle = np.abs(column - 19.5) < 5
    nb = base.geometry.neighbours
    keep = middle[nb.i] & middle[nb.j]
    pairs = (nb.i[keep], nb.j[keep])
    times, amps = [], []
    for _ in range(int(round(hours / dt)) + 1):
        times.append(base.time)
        amps.append(relative_motion(sim, base, pairs, omega2))
        base.step()
        sim.step()
    times, amps = np.array(times), np.array(amps)
    window = (times >= fit[0]) & (times <= fit[1])
    return float(np.polyfit(times[window], np.log(amps[window]), 1)[0])


def test_growth_rate_of_euler_is_the_predicted_one_and_semi_implicit_decays():
    """Euler-Maruyama at dt = 0.02 hr (the check: unstable, ω² ≈ 166 hr⁻², growth ≈ 1.14 /hr)
    grows at the predicted rate within 5 %: the seed is the x-polarised M mode of the strip,
    which the finite interior holds 0.3 % below the top mode the check reports (0.4 % in the
    rate), and a wave from the expanding edges reaches the middle columns weakly in 2.5 hr.
    Semi-implicit Euler at the same dt decays at its predicted ln ρ / dt (≈ −α₁/2)."""
    dt = 0.02
    overrides = ["initial.columns=40", "initial.rows=8", "initial.jitter=0", f"run.dt={dt}",
                 "output.path=''", *QUIET]
    report = check_scene(cellsheet.load_scene(SCENE, overrides))
    (mode,) = [f.mode for f in report.unstable() if f.mode.key == "initial"]
    (predicted,) = [f.growth for f in report.unstable() if f.mode.key == "initial"]
    assert predicted == pytest.approx(1.14, abs=0.01)
    rate = measured_rate(overrides, mode.omega2, dt)
    assert rate == pytest.approx(predicted, rel=0.05), (rate, predicted)

    semi = check_scene(cellsheet.load_scene(SCENE, overrides + SEMI))
    assert semi.unstable() == []
    decay = math.log(spectral_radius(SemiImplicitEuler.oscillator_step, semi.alpha1,
                                     mode.omega2, dt)) / dt
    rate = measured_rate(overrides + SEMI, mode.omega2, dt)
    assert rate < 0 and rate == pytest.approx(decay, rel=0.1), (rate, decay)


# -- the command line -----------------------------------------------------------------------------
LINE = re.compile(r"^UNSTABLE: euler_maruyama at dt = 0\.01 hr: the lattice mode ω² = \d+ hr⁻² "
                  r"at the initial density grows by e every \d+\.\d hr \(limit ω² < 100 hr⁻²\)$")


def test_check_prints_one_plain_line_per_unstable_mode(capsys):
    assert main(["check", str(SCENE), *sets(SMALL)]) == 0
    out = capsys.readouterr().out
    unstable = [line for line in out.splitlines() if line.startswith("UNSTABLE:")]
    assert len(unstable) == 2 and LINE.match(unstable[0]), unstable
    assert unstable[1].startswith("UNSTABLE: euler_maruyama at dt = 0.01 hr: the wall mode "
                                  "ω² = 200 hr⁻²")
    assert "equilibrium area A* = 57.4 µm²" in out and "compressed" in out
    assert "margins of euler_maruyama" in out


def test_check_of_the_semi_implicit_scene(capsys):
    assert main(["check", str(SCENE), *sets(SMALL + SEMI)]) == 0
    out = capsys.readouterr().out
    assert "semi_implicit_euler at dt = 0.01 hr: every mode stable" in out
    assert not any(line.startswith("UNSTABLE: semi_implicit_euler") for line in out.splitlines())


def test_check_bad_key_is_one_line(capsys):
    assert main(["check", str(SCENE), "--set", "run.stability_chek=off"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("cellsheet: error: ") and \
        "run.stability_chek" in err


def run_args(tmp_path, *extra):
    return ["run", str(SCENE), *sets(SMALL), "--steps", "2", "-o", str(tmp_path / "r.h5"),
            "--no-figure", "--overwrite", *extra]


def test_run_warns_once(tmp_path, capsys):
    assert main(run_args(tmp_path)) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("cellsheet: warning: UNSTABLE: euler_maruyama")
    assert "run.stability_check=off" in err[0]


@pytest.mark.parametrize("extra", [["--set", "run.stability_check=off"], ["-q"],
                                   sets(SEMI)])
def test_run_warning_is_silenced(tmp_path, capsys, extra):
    assert main(run_args(tmp_path, *extra)) == 0
    assert capsys.readouterr().err == ""


def test_run_stops_before_writing_with_error(tmp_path, capsys):
    assert main(run_args(tmp_path, "--set", "run.stability_check=error", "-q")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "key 'run.stability_check': UNSTABLE: euler_maruyama" in err
    assert not (tmp_path / "r.h5").exists()


def test_run_check_from_python():
    scene = cellsheet.load_scene(SCENE, SMALL)
    assert run_check(scene).startswith("UNSTABLE: euler_maruyama")
    assert run_check(attrs.evolve(scene, run=attrs.evolve(scene.run, stability_check="off"))) \
        is None
    assert run_check(cellsheet.load_scene(SCENE, SMALL + SEMI)) is None


def test_the_check_leaves_the_run_alone():
    """The run that follows a check is bit-identical to one without it."""
    scene = cellsheet.load_scene(SCENE, SMALL + ["rules.area_gate.R_d=3.0",
                                                 "rules.division_timer.initial_max=0.2"])
    plain = cellsheet.Simulation(scene).run(30)
    check_scene(scene)
    checked = cellsheet.Simulation(scene).run(30)
    assert len(checked.tissue) == len(plain.tissue) > 64  # it divided
    for name in ("position", "velocity", "motility", "area", "ids"):
        assert np.array_equal(getattr(checked.tissue, name), getattr(plain.tissue, name)), name


def test_the_calibrated_reference_has_no_unstable_mode(capsys):
    report = check_scene(cellsheet.load_scene(REFERENCE))
    assert report.integrator == "semi_implicit_euler"
    assert report.unstable() == []
    assert report.equilibrium_area == pytest.approx(8.6, rel=1e-6)  # its A_eq
    margins = report.margins()
    assert 0.005 < max(margins.values()) < 0.05, margins  # ω²_max ≈ 561 against 39 694 hr⁻²
    assert main(["check", str(REFERENCE)]) == 0
    out = capsys.readouterr().out
    assert "semi_implicit_euler at dt = 0.01 hr: every mode stable" in out
    # the same set under the other reading of forward Euler is not
    assert "UNSTABLE: euler_maruyama at dt = 0.01 hr: the lattice mode" in out
