"""Helpers for testing rules and simulations: hypothesis strategies, invariant checks and
``check_rule``.

    from cellsheet.testing import check_rule, check_simulation, positions, scenes

* ``cellsheet.testing.invariants``: plain functions that raise ``AssertionError`` with a clear
  message (``check_tiling``, ``check_closed``, ``check_neighbours``, ``check_finite``,
  ``check_ids``, ``check_in_strip``, ``check_momentum_kept``, ``check_simulation``,
  ``check_run_file``) and the observer rules ``DivisionMomentumCheck`` and
  ``MembershipCheck``. numpy, scipy and shapely only.
* ``cellsheet.testing.strategies``: hypothesis strategies ``positions(kinds=...)`` (random,
  hexagonal, square, collinear, duplicate, near-coincident, seam and sparse tissues) and
  ``scenes()`` (small valid scene dicts).
* ``cellsheet.testing.rules``: ``check_rule(rule)``, ``simulation(scene, positions)`` and
  ``reference_scene()``.

The strategies and ``check_rule`` need hypothesis, which is not a dependency of cellsheet
itself: install it with ``pip install 'cellsheet[test]'``. It is imported only when one of
them is first used, so the invariant checks work without it.
"""

from __future__ import annotations

from .invariants import (DivisionMomentumCheck, MembershipCheck, check_closed, check_finite,
                         check_ids, check_in_strip, check_momentum_kept, check_neighbours,
                         check_polygons_tile, check_run_file, check_simulation, check_tiling)
from .rules import check_rule, reference_scene, run_rule_case, simulation

_STRATEGIES = ("positions", "scenes", "KINDS", "VALID_KINDS", "random_sheets",
               "hexagonal_patches", "square_lattices", "collinear_rows", "with_duplicate",
               "with_near_coincident", "on_the_seam", "sparse_sets")

__all__ = ["check_finite", "check_ids", "check_in_strip", "check_polygons_tile",
           "check_tiling", "check_closed", "check_neighbours", "check_momentum_kept",
           "DivisionMomentumCheck", "MembershipCheck", "check_run_file", "check_simulation", "check_rule", "run_rule_case",
           "simulation", "reference_scene", *_STRATEGIES]


def __getattr__(name: str):
    """The strategies are imported on first use (they need hypothesis)."""
    if name in _STRATEGIES or name == "strategies":
        import importlib

        try:
            strategies = importlib.import_module(__name__ + ".strategies")
        except ImportError as exc:
            raise ImportError(f"cellsheet.testing.{name} needs hypothesis: "
                              f"pip install 'cellsheet[test]'") from exc
        return strategies if name == "strategies" else getattr(strategies, name)
    raise AttributeError(f"module 'cellsheet.testing' has no attribute '{name}'")
