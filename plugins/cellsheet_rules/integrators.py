"""Integrators: exactly one provides ``cellsheet_integrate``.

- ``semi_implicit_euler``: the paper's "Forward-Euler" read as velocity first, then position
  with the new velocity (symplectic Euler; first order). One tessellation per step, as the
  paper's workflow. Its stability limit for a lattice mode of frequency ω with damping α₁ is
  ω²Δt² < 4 − 2α₁Δt (ω² ≲ 4/Δt² = 40 000 hr⁻² at Δt = 0.01 hr), against ω² < α₁/Δt for
  ``euler_maruyama`` (100 hr⁻² at α₁ = 1 /hr): the reference's reading (docs/model.md).
- ``euler_maruyama``: forward Euler(-Maruyama), position moved with the old velocity (first
  order; unstable for the stiff modes of a dense lattice at the paper's Δt).
- ``stochastic_heun``: Heun's predictor-corrector (explicit trapezoidal rule). The drifts are
  read again at the predicted state, with the Voronoi geometry of the predicted positions.

The only noise of the model is the OU process η (rule ``ou_noise``), which the motility drift
reads and which advances in ``cellsheet_advance`` *after* the integrator. Seen from (x, v, m)
the equations are an ODE driven by the coloured noise η(t), so holding η at its
start-of-step value over the step is a consistent choice for both integrators. What that
gives (docs/accuracy.md measures it):

- noise off (σ₀ = 0, or ``ou_noise`` disabled): Euler is first order, Heun second order, as
  long as the drifts are smooth along the trajectory; a Voronoi topology change, a change of
  the ghost set or a division is a jump in the drifts that costs O(Δt) in either scheme;
- noise on: η varies by O(√Δt) inside a step, and freezing it costs a zero-mean error
  ∫(η(s) − η(tₙ)) ds = O(Δt^{3/2}) per step; the η update itself is Euler-Maruyama (weak order
  1: its stationary variance is off by O(Δt)). Both schemes are therefore first order, weak
  and strong; Heun only shrinks the deterministic part of the error constant.
"""

from __future__ import annotations

import numpy as np

from cellsheet import parallel
from cellsheet.hooks import Rule, hookimpl

from .fused import semi_implicit_update, semi_implicit_update_parallel


def _plain(*arrays) -> bool:
    """Whether every array given (None skipped) is a C-contiguous (N, 2) float64 array of
    one N, as the compiled update takes them."""
    n = len(arrays[0])
    return all(a is None or (type(a) is np.ndarray and a.dtype == np.float64 and
                             a.shape == (n, 2) and a.flags.c_contiguous) for a in arrays)


class EulerMaruyama(Rule):
    """Forward Euler(-Maruyama), as in the paper: every drift is read at the start of the step.

    x += v dt;  v += dv dt;  m += dm dt   (the OU noise advances in its own rule).

    Damped oscillator x'' = −α₁x' − ω²x: stable for ω² < α₁/dt."""

    name = "euler_maruyama"
    # the integrator updates all three; it reads motility only inside its own equation
    reads = frozenset({"position", "velocity"})
    orders = {"deterministic": 1.0, "stochastic": 1.0}  # read by cellsheet accuracy

    @staticmethod
    def oscillator_step(alpha, omega2, dt):
        """For ``cellsheet check``: the map (x, v) → (x', v') of one step of x'' = −αx' − ω²x."""
        return np.array([[1.0, dt], [-omega2 * dt, 1.0 - alpha * dt]])

    @hookimpl
    def cellsheet_integrate(self, tissue, dv, dm, dt):
        tissue.position += tissue.velocity * dt
        tissue.velocity += dv * dt
        tissue.motility += dm * dt
        return True


class SemiImplicitEuler(Rule):
    """Semi-implicit (symplectic) Euler: the velocity first, then the position with the new
    velocity; every drift is read at the start of the step (one tessellation per step).

    v += dv dt;  x += v dt  (new v);  m += dm dt   (the OU noise advances in its own rule).

    Damped oscillator x'' = −α₁x' − ω²x: stable for ω²dt² < 4 − 2α₁dt, where forward Euler
    (``euler_maruyama``) needs ω² < α₁/dt (``cellsheet check`` prints both)."""

    name = "semi_implicit_euler"
    reads = frozenset({"position", "velocity"})
    orders = {"deterministic": 1.0, "stochastic": 1.0}
    motility_optional = True  # dm=None: the run does not integrate motility; leave it as is
    # run.tolerance: an estimate of the local error with no extra drift evaluation. The
    # position's is exact to leading order, h²/2 · dv (x moves with the new velocity); the
    # velocity's, h²/2 · d(dv)/dt, takes d(dv)/dt from the drift of the previous accepted
    # step (column "drift_prev", kept on adaptive runs only; a cell without one, at the first
    # step or just born, counts no velocity error)
    error_estimate = True

    @hookimpl
    def cellsheet_setup(self, sim, tissue):
        if sim.wants_error:
            tissue.add_column("drift_prev", (2,), np.float64, np.nan)

    @staticmethod
    def oscillator_step(alpha, omega2, dt):
        """For ``cellsheet check``: the map (x, v) → (x', v') of one step of x'' = −αx' − ω²x."""
        damp = 1.0 - alpha * dt
        return np.array([[1.0 - omega2 * dt * dt, dt * damp], [-omega2 * dt, damp]])

    @hookimpl
    def cellsheet_integrate(self, sim, tissue, dv, dm, dt):
        if sim.wants_error:
            prev = tissue["drift_prev"]
            known = np.isfinite(prev[:, 0])[:, None]
            ev = np.where(known, dv - prev, 0.0) * (0.5 * dt * dt / sim.last_dt)
            sim.report_error(0.5 * dt * dt * dv, ev)
            tissue["drift_prev"] = dv  # undone with the rest of the state if rejected
        x, v, m = tissue.position, tissue.velocity, tissue.motility
        if _plain(x, v, m, dv, dm):  # one compiled pass, the same numbers
            args = (x, v, m, dv, v if dm is None else dm, float(dt), dm is not None)
            if parallel.use(len(x)):
                semi_implicit_update_parallel(*args, parallel.CHUNK)
            else:
                semi_implicit_update(*args)
            tissue.position = x  # assigned, as ``+=`` on the attribute does (a Tissue
            if dm is not None:  # marks its geometry stale)
                tissue.motility = m
            return True
        v += dv * dt
        tissue.position += v * dt
        if dm is not None:
            tissue.motility += dm * dt
        return True


class StochasticHeun(Rule):
    """Heun predictor-corrector: drifts at the start and at the Euler-predicted state, averaged.

    predictor  x* = x + v dt,  v* = v + dv dt,  m* = m + dm dt
    corrector  x += (v + v*) dt/2,  v += (dv + dv*) dt/2,  m += (dm + dm*) dt/2

    dv*, dm* come from ``sim.drifts_at(...)`` on the predicted state (new tessellation);
    the OU noise η is held at its start-of-step value. Costs two drift evaluations (two
    tessellations) per step. Second order without noise, first order with it (see the module
    docstring)."""

    name = "stochastic_heun"
    reads = frozenset({"position", "velocity"})
    orders = {"deterministic": 2.0, "stochastic": 1.0}
    motility_optional = True  # dm=None: the run does not integrate motility; leave it as is
    # run.tolerance: the Euler predictor against the corrector, the local error of the
    # embedded first-order solution (x: dv dt²/2, v: (dv* − dv) dt/2)
    error_estimate = True

    @staticmethod
    def oscillator_step(alpha, omega2, dt):
        """For ``cellsheet check``: the map (x, v) → (x', v') of one step of x'' = −αx' − ω²x,
        I + dt A + dt² A²/2 with A = [[0, 1], [−ω², −α]]."""
        a = np.array([[0.0, 1.0], [-omega2, -alpha]])
        return np.eye(2) + dt * a + 0.5 * dt * dt * (a @ a)

    @hookimpl
    def cellsheet_integrate(self, sim, tissue, dv, dm, dt):
        x0, v0, m0 = tissue.position.copy(), tissue.velocity.copy(), tissue.motility.copy()
        # predictor (the constraints and the noise update stay with the scheduler: they act
        # once per step, on the corrected state)
        v_pred = v0 + dv * dt
        dv_pred, dm_pred = sim.drifts_at(x0 + v0 * dt, v_pred,
                                         None if dm is None else m0 + dm * dt)
        # corrector, from the start-of-step state
        half = 0.5 * dt
        tissue.position = x0 + (v0 + v_pred) * half
        tissue.velocity = v0 + (dv + dv_pred) * half
        if dm is not None:
            tissue.motility = m0 + (dm + dm_pred) * half
        if sim.wants_error:
            sim.report_error((v_pred - v0) * half, (dv_pred - dv) * half)
        return True
