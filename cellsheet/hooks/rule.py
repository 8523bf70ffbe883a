"""Base class of rules. Any object with the same attributes works; this one is a convenience."""

from __future__ import annotations

from typing import ClassVar


class Rule:
    """A rule is a plugin object: hook implementations plus what it needs.

    ============  ==============================================================================
    ``name``      the name scenes use (``[rules.NAME]``).
    ``Params``    an attrs class of its parameters (see ``cellsheet.scene.param``), or None.
    ``needs``     geometry products it reads (see ``cellsheet.geometry.PRODUCTS``).
    ``reads``     tissue state it reads (``"motility"``, ``"velocity"``, ...), or None (the
                  default): not declared, it may read anything. A run skips the motility
                  equation only when every rule that provides a velocity drift, a division
                  gate or placement, an observer or the integrator declares ``reads``
                  without ``"motility"`` (see docs/plugins.md), so a rule that declares
                  nothing always sees current motility.
    ``columns``   tissue columns it adds: name -> (shape, dtype, default).
    ``every``     for observers: the cadence in steps (None or 0 = every step; the first and
                  the last state are always observed).
    ============  ==============================================================================
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type | None] = None
    needs: ClassVar[frozenset] = frozenset()
    reads: ClassVar[frozenset | None] = None
    columns: ClassVar[dict] = {}
    every: int | None = None

    def __init__(self, params=None):
        if params is None and self.Params is not None:
            params = self.Params()
        self.params = params

    def __repr__(self) -> str:
        return f"<rule {self.name}>"
