"""Integrators: exactly one provides ``cellsheet_integrate``."""

from __future__ import annotations

from cellsheet.hooks import Rule, hookimpl


class EulerMaruyama(Rule):
    """Forward Euler(-Maruyama), as in the paper: every drift is read at the start of the step.

    x += v dt;  v += dv dt;  m += dm dt   (the OU noise advances in its own rule)."""

    name = "euler_maruyama"

    @hookimpl
    def cellsheet_integrate(self, tissue, dv, dm, dt):
        tissue.position += tissue.velocity * dt
        tissue.velocity += dv * dt
        tissue.motility += dm * dt
        return True
