"""Every extension point of a step, grouped by phase, one prefix (``cellsheet_``).

The scheduler fixes the order *between* phases:

    geometry -> velocity/motility drifts -> integrate -> advance -> constrain -> wrap
             -> division (gates, placement, divided) -> removal -> mark -> observe

*Inside* a phase results combine so that the order of implementations cannot change them:
drift contributions are summed, division gates are AND-ed, removal masks are OR-ed;
``cellsheet_integrate`` and
``cellsheet_division_place`` are ``firstresult`` hooks with exactly one provider (checked when
the simulation is configured). Implementations take whole arrays and return whole arrays;
no hook is called per cell. Implementations must not give their arguments defaults (pluggy
ignores them); they may accept any subset of the arguments below. Rules that draw random
numbers in the same phase draw in a fixed order (the scene's rules are registered by name), so
a scene's results do not depend on the order it lists its rules in.
"""

from __future__ import annotations

import pluggy

PROJECT = "cellsheet"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


# -- set-up ---------------------------------------------------------------------------------
@hookspec
def cellsheet_setup(sim, tissue):
    """Once, after the initial tissue exists: add columns, draw initial state."""


# -- drifts (summed) ---------------------------------------------------------------------------
@hookspec
def cellsheet_velocity_drift(sim, tissue, geometry):
    """A contribution (N, 2) to dv/dt, evaluated on the state at the start of the step."""


@hookspec
def cellsheet_motility_drift(sim, tissue, geometry):
    """A contribution (N, 2) to dm/dt, evaluated on the state at the start of the step.
    Not called in a run that does not integrate motility (``Simulation.integrates_motility``)."""


# -- integration ------------------------------------------------------------------------------
@hookspec(firstresult=True)
def cellsheet_integrate(sim, tissue, dv, dm, dt):
    """Advance position, velocity and motility by one step from the summed drifts.
    Exactly one provider; return any non-None value (pluggy stops at the first).

    ``dm`` is None when the run does not integrate motility (no rule reads it outside the
    motility equation) and the integrator declares ``motility_optional = True``: leave
    motility unchanged. An integrator without that declaration gets zeros instead."""


@hookspec
def cellsheet_advance(sim, tissue, dt):
    """Advance internal processes (e.g. Ornstein-Uhlenbeck noise) after the integrator; they
    were read by the drifts of this step, so the update stays explicit. The step runs from
    ``sim.step_start`` to ``sim.step_start + dt``; random increments over it come from
    ``sim.noise`` (``cellsheet.noise``), so that a rejected adaptive step keeps them."""


@hookspec
def cellsheet_constrain(sim, tissue, dt):
    """In-place constraints on the new state (e.g. motility damping at the wall). ``dt`` is
    the step just taken: run.dt on fixed steps; a constraint applied once per step should
    act as the same rate on other steps (``wall``: its factor to the power dt / run.dt)."""


# -- division ---------------------------------------------------------------------------------
@hookspec
def cellsheet_division_gate(sim, tissue, geometry, candidates):
    """A boolean mask (N,) of cells this rule allows to divide now; gates are AND-ed.
    ``geometry`` is that of the state after this step's update. ``candidates`` are the rows
    the gates called before this one still allow (every row for the first): a gate may
    evaluate only those, its entries elsewhere are ignored."""


@hookspec(firstresult=True)
def cellsheet_division_place(sim, tissue, geometry, mothers):
    """Daughter positions (k, 2) for mother rows ``mothers``. Exactly one provider."""


@hookspec
def cellsheet_divided(sim, tissue, mothers, daughters):
    """After cells divided (columns already copied to daughters): adjust either side."""


# -- events: removal, marking ------------------------------------------------------------------
@hookspec
def cellsheet_removal(sim, tissue, geometry):
    """A boolean mask (N,) of cells this rule removes now, or None; masks are OR-ed over
    rules and the cells are removed together (``Tissue.remove``: the others keep their ids
    and order, ids are never reused), then reported as a ``"removal"`` event. ``geometry``
    is that of the state after this step's update and division. Read only: return the mask,
    do not change the tissue."""


@hookspec
def cellsheet_mark(sim, tissue, geometry):
    """After division and removal, on the geometry of that state: change cells' own columns
    in place (mark cells, switch their state). Positions and membership must not change.
    Report what changed with ``sim.emit(kind, ids)``."""


@hookspec
def cellsheet_event(sim, kind, ids, others):
    """An event happened to the cells ``ids`` (int64 ids, not rows) at ``sim.step_index``:
    ``kind`` is ``"division"`` (``ids`` the daughters, ``others`` their mothers),
    ``"removal"`` (``others`` -1), or what a rule passed to ``sim.emit`` (e.g. ``"leader"``).
    For observers (the output file logs every event); do not change the tissue."""


# -- observation ------------------------------------------------------------------------------
@hookspec
def cellsheet_observe(sim, tissue, geometry):
    """Observers due at this step read the state; ``geometry`` matches the state."""


@hookspec
def cellsheet_finish(sim):
    """The run ended (normally or by an error): flush and close."""
