"""The motility noise σ_i η_i: τ dη/dt = -η + ξ, σ_i = σ₀ max(2 - ρ_i/ρ₀, 0), ρ_i = 1/A_i.

The OUNoise rule is driven through its own hooks (setup, advance) on a tissue of many
independent cells, so every statistic below is over n = 2 * N_CELLS independent processes.
Tolerances are Z standard errors of the estimator at that sample size; the exact law of the
Euler-Maruyama recursion η' = (1 - h) η + (√dt/τ) ξ, h = dt/τ, is used for the
comparison with the sample, and its distance from the continuous law is bounded separately.
"""

from __future__ import annotations

import numpy as np
import pytest

from cellsheet import Boundary, Geometry
from cellsheet_rules.motility import Alignment, MotilityDecay, OUNoise

from conftest import fake_sim, lattice, make_sim, tissue_at

N_CELLS = 5000
N = 2 * N_CELLS  # independent scalar OU processes (x and y components)
Z = 5.0  # standard errors allowed (two-sided p ~ 6e-7 per check)


def ou_rule(tau, **kw):
    return OUNoise(OUNoise.Params(sigma0=1.0, rho0=0.2, tau=tau, **kw))


def run_eta(tau, dt, steps, record, seed, stationary_start=True):
    """eta (N_CELLS, 2) at each step in ``record`` (0 = after setup)."""
    rule = ou_rule(tau, stationary_start=stationary_start)
    sim = fake_sim(np.random.default_rng(seed))
    t = tissue_at(np.zeros((N_CELLS, 2)))
    t.add_column("eta", (2,), np.float64, 0.0)
    rule.cellsheet_setup(sim, t)
    out = {}
    for k in range(steps + 1):
        if k in record:
            out[k] = t["eta"].copy()
        if k < steps:
            rule.cellsheet_advance(sim, t, dt)
    return out


def discrete_var(tau, dt):
    h = dt / tau
    return (dt / tau**2) / (1.0 - (1.0 - h) ** 2)  # = 1 / (2τ - dt)


@pytest.mark.parametrize("tau", [0.25, 1.5])
def test_stationary_mean_variance_and_autocorrelation(tau):
    dt = 0.005
    h = dt / tau
    lags = [int(round(f * tau / dt)) for f in (0.5, 1.0, 2.0)]
    t0 = int(round(3 * tau / dt))  # well after any transient
    rec = run_eta(tau, dt, t0 + max(lags), {0, t0, *[t0 + L for L in lags]}, seed=12)
    x0 = rec[t0].ravel()
    v_cont = 1.0 / (2.0 * tau)
    v_disc = discrete_var(tau, dt)

    # stationary start: η(0) already has the stationary law of the continuous process
    e0 = rec[0].ravel()
    assert abs(e0.var() - v_cont) < Z * v_cont * np.sqrt(2.0 / N)

    # mean 0
    assert abs(x0.mean()) < Z * np.sqrt(v_disc / N)
    # variance 1/(2τ): sample variance of a Gaussian has SE = V sqrt(2/n)
    se_var = v_disc * np.sqrt(2.0 / N)
    assert abs(x0.var() - v_disc) < Z * se_var
    assert abs(v_disc - v_cont) <= 0.6 * h * v_cont  # the scheme's O(dt/τ) bias is small...
    assert abs(x0.var() - v_cont) < Z * se_var + 0.6 * h * v_cont  # ...so 1/(2τ) holds too

    # components and cells are independent
    ex, ey = rec[t0][:, 0], rec[t0][:, 1]
    assert abs(np.corrcoef(ex, ey)[0, 1]) < Z / np.sqrt(N_CELLS)
    assert abs(np.corrcoef(ex[:-1], ex[1:])[0, 1]) < Z / np.sqrt(N_CELLS)

    # lag autocorrelation exp(-lag/τ): SE of a sample correlation ≈ (1 - ρ²)/√n
    for L in lags:
        xl = rec[t0 + L].ravel()
        rho_hat = np.corrcoef(x0, xl)[0, 1]
        rho_disc = (1.0 - h) ** L
        rho_cont = np.exp(-L * dt / tau)
        se = (1.0 - rho_disc**2) / np.sqrt(N)
        assert abs(rho_hat - rho_disc) < Z * se, (L, rho_hat, rho_disc)
        bias = abs(rho_disc - rho_cont)
        assert bias < 0.01
        assert abs(rho_hat - rho_cont) < Z * se + bias


def test_variance_grows_from_zero_start():
    """η(0) = 0: Var η(t) = V (1 - e^{-2t/τ}) - checks the noise amplitude √dt/τ separately
    from the stationary start."""
    tau, dt = 0.4, 0.004
    k = int(round(tau / dt))
    rec = run_eta(tau, dt, k, {0, k}, seed=3, stationary_start=False)
    assert np.all(rec[0] == 0.0)
    h = dt / tau
    v_disc = discrete_var(tau, dt) * (1.0 - (1.0 - h) ** (2 * k))
    v_cont = (1.0 - np.exp(-2.0)) / (2.0 * tau)
    x = rec[k].ravel()
    assert abs(x.var() - v_disc) < Z * v_disc * np.sqrt(2.0 / N)
    assert abs(v_disc - v_cont) < 0.02 * v_cont


def test_sigma_of_density():
    sigma0, rho0 = 1.7, 0.2
    rule = OUNoise(OUNoise.Params(sigma0=sigma0, rho0=rho0, tau=0.5))
    A = np.array([1 / rho0, 2 / rho0, 1 / (1.5 * rho0), 1 / (2 * rho0), 1 / (3 * rho0), 1e12])
    want = sigma0 * np.array([1.0, 1.5, 0.5, 0.0, 0.0, 2.0])
    np.testing.assert_allclose(rule.sigma(A), want, rtol=1e-9, atol=1e-12)
    # generic values against the formula, never negative
    A = np.linspace(0.5, 40.0, 200)
    np.testing.assert_allclose(rule.sigma(A), sigma0 * np.maximum(2 - (1 / A) / rho0, 0),
                               rtol=1e-12)
    assert np.all(rule.sigma(A) >= 0)


def test_noise_drift_is_sigma_times_eta_of_the_start_of_the_step():
    """dm = σ(A_i) η_i dt with η read before the OU update of the same step."""
    sim = make_sim(["euler_maruyama", "ou_noise"],
                   params={"ou_noise": {"sigma0": 1.3, "rho0": 0.12, "tau": 0.3}},
                   columns=5, rows=6, jitter=0.1)
    sim.reads = {"motility"}  # no rule reads motility here: the test does
    t = sim.tissue
    eta0 = t["eta"].copy()
    assert np.ptp(eta0) > 0, "stationary start draws η(0)"
    A = sim.geometry.areas.copy()
    rule = sim.rules["ou_noise"]
    sim.step()
    np.testing.assert_allclose(t.motility, sim.dt * rule.sigma(A)[:, None] * eta0, rtol=1e-12)
    assert not np.allclose(t["eta"], eta0), "η advances every step"
    # the velocity is untouched by the noise this step (it only enters through m)
    np.testing.assert_array_equal(t.velocity, 0.0)


def test_noise_uses_the_simulation_stream():
    a = make_sim(["euler_maruyama", "ou_noise"], columns=4, rows=4, seed=8)
    b = make_sim(["euler_maruyama", "ou_noise"], columns=4, rows=4, seed=8)
    c = make_sim(["euler_maruyama", "ou_noise"], columns=4, rows=4, seed=9)
    for s in (a, b, c):
        s.run(5)
    np.testing.assert_array_equal(a.tissue["eta"], b.tissue["eta"])
    assert not np.allclose(a.tissue["eta"], c.tissue["eta"])


# -- the deterministic motility terms -------------------------------------------------------
def test_motility_decay_and_alignment():
    pts, H = lattice(5, 6, jitter=0.1, seed=2)
    geo = Geometry(pts, Boundary(height=H))
    m = np.random.default_rng(1).normal(size=pts.shape)
    t = tissue_at(pts, motility=m)
    np.testing.assert_allclose(MotilityDecay(MotilityDecay.Params(alpha2=0.4))
                               .cellsheet_motility_drift(t), -0.4 * m)
    beta = 0.3
    got = Alignment(Alignment.Params(beta=beta)).cellsheet_motility_drift(t, geo)
    nb = geo.neighbours
    want = np.zeros_like(m)
    for i, j in zip(nb.i, nb.j):
        want[i] += beta * (m[j] - m[i])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # neighbour relations are symmetric, so alignment only redistributes motility
    np.testing.assert_allclose(got.sum(axis=0), 0.0, atol=1e-10)


@pytest.mark.parametrize("bits", ["PCG64", "PCG64DXSM", "Philox", "MT19937", "SFC64"])
@pytest.mark.parametrize("n", [0, 1, 7, 999, 1000, 3040])
def test_the_compiled_normals_are_numpys(bits, n):
    """``standard_normals``: the numbers of ``rng.standard_normal((n, 2))`` and the generator
    left in the same state, whatever the bit generator."""
    from cellsheet.noise import standard_normals

    from cellsheet.noise import _normals

    a = np.random.Generator(getattr(np.random, bits)(12345))
    b = np.random.Generator(getattr(np.random, bits)(12345))
    np.testing.assert_array_equal(standard_normals(a, n), b.standard_normal((n, 2)))
    np.testing.assert_array_equal(_normals(a, n), b.standard_normal((n, 2)))  # any n
    np.testing.assert_array_equal(a.random(5), b.random(5))  # the state after is the same
    legacy = np.random.RandomState(3)  # not a Generator: numpy draws
    assert standard_normals(legacy, n).shape == (n, 2)


# -- the next draw begun on a spare thread (NoisePaths.ahead) --------------------------------
@pytest.fixture
def two_threads():
    """``NoisePaths.ahead`` on: two threads, from any sheet size; restored after."""
    from cellsheet import parallel

    saved = parallel.threads(), parallel.MIN_CELLS
    parallel.set_threads(2)
    parallel.MIN_CELLS = 0
    yield parallel
    parallel.set_threads(saved[0])
    parallel.MIN_CELLS = saved[1]


def _paths(bits="PCG64", seed=7):
    from cellsheet.noise import NoisePaths

    rng = np.random.Generator(getattr(np.random, bits)(seed))
    return NoisePaths(rng, remember=False), np.random.Generator(getattr(np.random, bits)(seed))


@pytest.mark.parametrize("bits", ["PCG64", "Philox", "MT19937", "SFC64"])
def test_a_draw_made_ahead_is_the_draw_it_replaces(two_threads, bits):
    """Begun on a spare thread from a copy of the generator, the next draw gives the numbers
    of ``rng.standard_normal((n, 2))`` and leaves the generator where that draw would have,
    step after step."""
    paths, same = _paths(bits)
    n, h = 1500, 0.01
    ids = np.arange(n)
    np.testing.assert_array_equal(paths.wiener("w", ids, 0.0, h),  # the first step: inline
                                  same.standard_normal((n, 2)) * np.sqrt(h))
    for k in range(1, 4):
        paths.ahead(n)
        assert paths._ahead is not None  # a thread was started
        np.testing.assert_array_equal(paths.wiener("w", ids, k * h, h),
                                      same.standard_normal((n, 2)) * np.sqrt(h))
        assert paths.drawn_ahead == k
    np.testing.assert_array_equal(paths.rng.random(5), same.random(5))  # the state after


def test_a_draw_ahead_is_not_taken_when_the_stream_moved_or_the_size_differs(two_threads):
    """A draw from the generator in between (division, a rule), another row count or another
    state put in (a checkpoint) make the next draw inline: the numbers of the stream as it is
    then; the same state put back again makes the draw ahead valid again."""
    paths, same = _paths()
    ids = np.arange(1200)
    paths.wiener("w", ids, 0.0, 1.0)
    same.standard_normal((1200, 2))
    paths.ahead(1200)
    np.testing.assert_array_equal(paths.rng.random(3), same.random(3))  # the stream moves
    np.testing.assert_array_equal(paths.wiener("w", ids, 1.0, 1.0),
                                  same.standard_normal((1200, 2)))
    paths.ahead(1200)
    np.testing.assert_array_equal(paths.wiener("w", ids[:1100], 2.0, 1.0),  # fewer rows
                                  same.standard_normal((1100, 2)))
    state = paths.rng.bit_generator.state
    paths.ahead(1100)
    paths.rng.bit_generator.state = np.random.PCG64(99).state  # another state put in
    other = np.random.Generator(np.random.PCG64(99))
    np.testing.assert_array_equal(paths.wiener("w", ids[:1100], 3.0, 1.0),
                                  other.standard_normal((1100, 2)))
    assert paths.drawn_ahead == 0
    paths.rng.bit_generator.state = state  # the state the next ahead starts from
    paths.ahead(1100)
    paths.rng.bit_generator.state = np.random.PCG64(5).state
    paths.rng.bit_generator.state = state  # put back: the same stream again
    np.testing.assert_array_equal(paths.wiener("w", ids[:1100], 4.0, 1.0),
                                  same.standard_normal((1100, 2)))
    assert paths.drawn_ahead == 1
    np.testing.assert_array_equal(paths.rng.random(5), same.random(5))


def test_no_draw_ahead_without_a_draw_before_on_one_thread_or_without_a_thread(two_threads,
                                                                             monkeypatch):
    """A step whose previous step drew nothing (a scene without noise), a run on one thread
    and a machine with no thread to give (the interpreter shutting down) start nothing; the
    draws are those of the stream all the same."""
    paths, same = _paths()
    ids = np.arange(1000)
    paths.ahead(1000)
    assert paths._ahead is None  # nothing drawn yet: no thread
    paths.wiener("w", ids, 0.0, 1.0)
    same.standard_normal((1000, 2))
    paths.ahead(1000)
    assert paths._ahead is not None
    paths.ahead(1000)  # no draw since the last one: that one is dropped, nothing started
    assert paths._ahead is None
    np.testing.assert_array_equal(paths.wiener("w", ids, 1.0, 1.0),
                                  same.standard_normal((1000, 2)))
    two_threads.set_threads(1)
    paths.ahead(1000)
    assert paths._ahead is None
    two_threads.set_threads(2)
    paths.wiener("w", ids, 2.0, 1.0)
    same.standard_normal((1000, 2))
    monkeypatch.setattr(two_threads, "ahead", lambda fn, *args: None)
    paths.ahead(1000)
    assert paths._ahead is None
    np.testing.assert_array_equal(paths.wiener("w", ids, 3.0, 1.0),
                                  same.standard_normal((1000, 2)))

