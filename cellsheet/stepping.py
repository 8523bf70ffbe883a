"""Adaptive time steps: ``run.tolerance`` (docs/accuracy.md, "Asking for a tolerance").

When ``run.tolerance`` is set, every step is an *attempt*: the integrator returns the state
and an embedded estimate of its local error (``sim.report_error``; ``stochastic_heun``: its
Euler predictor against its corrector). The scheduler scales the estimate by the tolerance,
accepts the attempt when the scaled norm is at most 1 and rejects it otherwise, and the
controller picks the next step from it.

- **Norm.** Each cell's position error is scaled by ``run.tolerance`` (µm) plus
  ``run.tolerance_relative`` times the cell's displacement over the step; its velocity error
  by ``run.tolerance_velocity`` (µm/hr) plus ``run.tolerance_relative`` times the larger of
  its speeds before and after. The norm is the root mean square of the scaled errors over
  cells and components (Hairer, Nørsett & Wanner, *Solving ODEs I*, II.4): the error of the
  typical cell, not of the worst one, so one cell in a topology change does not set every
  cell's step (the displacement guard still watches the worst cell).
- **Controller.** A PI controller (Gustafsson 1991; Hairer & Wanner, *Solving ODEs II*,
  IV.2): h_new = h · clip(safety · err⁻ᵅ · err_prevᵝ, min_factor, max_factor), with
  k = 2 (the estimate is the Euler predictor's local error, O(h²)), β = 0.08, α = 1/k − 0.75β.
  Why PI and not the plain I controller (β = 0): near an explicit scheme's stability limit the
  I controller alternates accepted and rejected steps; the err_prev term damps that
  oscillation, which is the regime of a stiff, compressed sheet. After a rejection the next
  accepted step may not grow (max_factor = 1 for it).
- **Bounds.** ``run.dt_min`` (below it the tolerance is declared unreachable, one line),
  ``run.dt_max``, the displacement guard (a step it refuses is retried at half, and the
  steps stay below 0.9 of it, a bound relaxed by 1 % per accepted step), and
  ``sim.stability_limit``: the stability limit of the scene's stiffest
  mode from the scene check (``cellsheet.stability.stability_cap``: the fastest lattice mode
  at the initial density and at A*, the wall), times ``STABILITY_SAFETY``. A run prepared by
  ``cellsheet.runner`` (``cellsheet run``, ``prepare_run``, ``resume_run``) has it; a
  ``Simulation`` built by hand has it when the caller sets it (else only the error estimate
  and ``run.dt_max`` bound the step: an unstable mode still shows as a growing error).
"""

from __future__ import annotations

import math

import attrs
import numpy as np

SAFETY = 0.9  # the controller's safety factor
MIN_FACTOR = 0.2  # a step shrinks at most 5× at once
MAX_FACTOR = 2.0  # and grows at most 2×
BETA = 0.08  # PI: weight of the previous error
ORDER_K = 2  # the estimate is O(h^k)
ALPHA = 1.0 / ORDER_K - 0.75 * BETA
GUARD_SHRINK = 0.5  # an attempt the displacement guard refuses is retried at half the step
GUARD_MARGIN = 0.9  # and later steps stay below 0.9 of the refused one,
GUARD_RELAX = 1.01  # a bound that relaxes by 1 % per accepted step


@attrs.frozen
class Tolerance:
    """The error a run accepts per step (see the module docstring)."""

    position: float  # µm
    velocity: float  # µm/hr
    relative: float = 0.0

    @classmethod
    def of(cls, run) -> "Tolerance | None":
        if not run.tolerance:
            return None
        # not given: the velocity error that moves a cell by run.tolerance over one run.dt
        vel = run.tolerance_velocity or run.tolerance / run.dt
        return cls(float(run.tolerance), float(vel), float(run.tolerance_relative))

    def norm(self, ex: np.ndarray, ev: np.ndarray, dx: np.ndarray, v0: np.ndarray,
             v1: np.ndarray) -> float:
        """The RMS of the scaled errors; ≤ 1 is accepted."""
        n = len(ex)
        if n == 0:
            return 0.0
        sx = self.position + self.relative * np.hypot(dx[:, 0], dx[:, 1])
        sv = self.velocity + self.relative * np.maximum(np.hypot(v0[:, 0], v0[:, 1]),
                                                        np.hypot(v1[:, 0], v1[:, 1]))
        total = float(np.sum((ex / sx[:, None]) ** 2) + np.sum((ev / sv[:, None]) ** 2))
        return math.sqrt(total / (4.0 * n))


@attrs.define
class PIController:
    """The step-size controller (replaceable: ``sim.controller``; see the module docstring).

    ``propose()`` gives the next attempt's step; ``accepted(h, err)`` and ``rejected(h, err)``
    are told what came of it. Its state is in a checkpoint (``state``/``load``)."""

    dt_min: float
    dt_max: float
    h: float  # the next proposal
    err_prev: float = 1.0
    after_reject: bool = False
    guard_limit: float = math.inf  # below the last step the displacement guard refused

    def propose(self) -> float:
        return min(max(self.h, self.dt_min), self.dt_max, max(self.guard_limit, self.dt_min))

    def guarded(self, h: float) -> None:
        """The displacement guard refused a step of ``h``: retry at half of it, and stay
        below it from now on (the bound is relaxed by GUARD_RELAX per accepted step, so the
        controller probes it again now and then rather than every other step)."""
        self.h = h * GUARD_SHRINK
        self.guard_limit = GUARD_MARGIN * h
        self.after_reject = True

    def accepted(self, h: float, err: float) -> None:
        err = max(err, 1e-10)
        factor = SAFETY * err ** -ALPHA * self.err_prev ** BETA
        top = 1.0 if self.after_reject else MAX_FACTOR
        self.h = h * min(top, max(MIN_FACTOR, factor))
        self.err_prev = max(err, 1e-4)
        self.after_reject = False
        self.guard_limit *= GUARD_RELAX

    def rejected(self, h: float, err: float) -> None:
        factor = SAFETY * max(err, 1.0) ** (-1.0 / ORDER_K) if math.isfinite(err) else MIN_FACTOR
        self.h = h * max(MIN_FACTOR, min(factor, 1.0))
        self.after_reject = True

    def state(self) -> dict:
        return {"h": self.h, "err_prev": self.err_prev, "after_reject": self.after_reject,
                "guard_limit": None if math.isinf(self.guard_limit) else self.guard_limit}

    def load(self, state: dict) -> None:
        self.h = float(state["h"])
        self.err_prev = float(state["err_prev"])
        self.after_reject = bool(state["after_reject"])
        limit = state.get("guard_limit")
        self.guard_limit = math.inf if limit is None else float(limit)
