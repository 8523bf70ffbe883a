"""cellsheet: stochastic particle-Voronoi simulations of growing confluent cell sheets.

Compose a model in Python::

    import cellsheet
    scene = cellsheet.load_scene("examples/hexanematic.toml", overrides=["run.steps=200"])
    sim = cellsheet.Simulation(scene, rules=[MyRule()])
    sim.run()
    sim.tissue.cells[0].area
"""

from ._version import __version__
from .boundary import Boundary
from .errors import (CellsheetError, EnsembleError, InitialConditionError,
                     NumericalInstabilityError, OutputError, PluginError, SceneError)
from .geometry import Geometry
from .hooks import Rule, hookimpl
from .io import FrameWriter, open_run
from .scene import load_scene, param, scene_from_dict
from .scheduler import Simulation
from .tissue import Cell, Tissue

__all__ = ["__version__", "Simulation", "Tissue", "Cell", "Boundary", "Geometry", "Rule",
           "hookimpl", "param", "load_scene", "scene_from_dict", "FrameWriter", "open_run",
           "CellsheetError", "SceneError", "PluginError", "InitialConditionError",
           "NumericalInstabilityError", "OutputError", "EnsembleError"]
