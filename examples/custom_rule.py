"""A custom rule: a chemotactic bias on the motility, dm/dt += chi * e (e a fixed unit vector).

The rule is an ordinary cellsheet plugin: a ``cellsheet.Rule`` subclass with typed ``Params``
(an attrs class of ``cellsheet.param`` fields), the geometry products it reads (none), and one
hook implementation. It is handed to ``Simulation(scene, rules=[...])`` beside the scene's
rules; to use it from scene files instead, publish the class under the ``cellsheet.rules``
entry-point group of your package.

The script loads the reference scene at a reduced size, runs it with and without the bias
(same seed, so the difference is the bias), and prints the mean x-velocity of both runs.

    python examples/custom_rule.py            # from any directory
"""

from __future__ import annotations

import math
from pathlib import Path

import attrs
import numpy as np

import cellsheet

SCENE = Path(__file__).resolve().parent / "hexanematic.toml"
OVERRIDES = ["initial.columns=10", "initial.rows=10", "run.steps=50"]


class Chemotaxis(cellsheet.Rule):
    """chi e: a uniform chemotactic bias of the motility along a fixed direction."""

    name = "chemotaxis"
    needs = frozenset()  # reads no Voronoi product

    @attrs.frozen
    class Params:
        chi: float = cellsheet.param(5.0, unit="µm/hr²", min=0.0,
                                     doc="strength chi of the chemotactic bias")
        angle: float = cellsheet.param(0.0, unit="degrees",
                                       doc="direction of the gradient, from +x towards +y")

    @property
    def direction(self) -> np.ndarray:
        a = math.radians(self.params.angle)
        return np.array([math.cos(a), math.sin(a)])

    @cellsheet.hookimpl
    def cellsheet_motility_drift(self, tissue):
        # one (N, 2) array for the whole tissue: hooks never loop over cells
        return np.broadcast_to(self.params.chi * self.direction, (len(tissue), 2))


def mean_vx(rules=()) -> tuple[float, int]:
    scene = cellsheet.load_scene(SCENE, overrides=OVERRIDES)
    with cellsheet.Simulation(scene, rules=rules) as sim:
        sim.run()
        return float(np.mean(sim.tissue.velocity[:, 0])), len(sim.tissue)


def main() -> None:
    base, n0 = mean_vx()
    biased, n1 = mean_vx([Chemotaxis(Chemotaxis.Params(chi=5.0, angle=0.0))])
    print(f"without chemotaxis: mean x-velocity = {base:.4f} µm/hr ({n0} cells)")
    print(f"with chemotaxis:    mean x-velocity = {biased:.4f} µm/hr ({n1} cells)")
    print(f"difference: {biased - base:+.4f} µm/hr")


if __name__ == "__main__":
    main()
