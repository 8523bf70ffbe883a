"""The rules' compiled passes give numpy's numbers to the last bit (the pair force has its
own test in test_forces.py)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from cellsheet_rules import kernels
from cellsheet_rules.motility import OUNoise

from conftest import PROPERTY

seeds = st.integers(0, 2**32 - 1)


@PROPERTY
@given(seed=seeds, n=st.integers(0, 50))
def test_ou_drift_equals_numpy(seed, n):
    rng = np.random.default_rng(seed)
    areas = rng.uniform(-2.0, 40.0, n)  # includes sigma clipped to 0 and negative areas
    areas[rng.random(n) < 0.1] = 0.0
    eta = rng.normal(size=(n, 2))
    rule = OUNoise(OUNoise.Params(sigma0=2.7, rho0=0.13))
    with np.errstate(divide="ignore", invalid="ignore"):
        want = rule.sigma(areas)[:, None] * eta
    np.testing.assert_array_equal(kernels.ou_drift(areas, eta, 2.7, 0.13), want)


@PROPERTY
@given(seed=seeds, n=st.integers(0, 50), dt=st.floats(1e-4, 0.1), tau=st.floats(0.1, 10.0))
def test_ou_advance_equals_numpy(seed, n, dt, tau):
    rng = np.random.default_rng(seed)
    eta = rng.normal(size=(n, 2))
    xi = rng.normal(size=(n, 2))
    want = eta + (-eta * dt + np.sqrt(dt) * xi) / tau
    kernels.ou_advance(eta, xi, dt, float(np.sqrt(dt)), tau)
    np.testing.assert_array_equal(eta, want)


@PROPERTY
@given(seed=seeds, n=st.integers(0, 50), x0=st.floats(0.0, 5.0), k=st.floats(0.0, 500.0))
def test_wall_push_equals_numpy(seed, n, x0, k):
    x = np.random.default_rng(seed).uniform(-3.0, 10.0, n)
    want = np.zeros((n, 2))
    near = x <= x0
    want[near, 0] = 2.0 * k * (x0 - x[near])
    got = kernels.wall_push(x, x0, 2.0 * k)
    np.testing.assert_array_equal(got, want)
    assert near.any() or n == 0 or x.min() > x0  # the mask is exercised
