"""Optional dependencies: ``need("meshio", "VTK export")`` imports the module or raises one
line naming the extra that installs it."""

from __future__ import annotations

import importlib

from .errors import CellsheetError

EXTRA = {"meshio": "export", "pandas": "export", "pyarrow": "export"}


class MissingDependency(CellsheetError):
    """An optional package a feature needs is not installed."""


def need(module: str, what: str):
    """``module`` imported, or ``MissingDependency`` naming the extra to install."""
    try:
        return importlib.import_module(module)
    except ImportError:
        extra = EXTRA.get(module, "export")
        raise MissingDependency(f"{what} needs {module}, which is not installed: "
                                f"pip install 'cellsheet[{extra}]'") from None
