"""One exception family for everything cellsheet reports to a user.

The CLI prints ``str(error)`` on one line and exits non-zero; the Python API raises.
Every message names *where* (key, line, step, cell) so a user can act on it.
"""

from __future__ import annotations


class CellsheetError(Exception):
    """Base of every error cellsheet raises on purpose."""

    exit_code = 1

    def with_hint(self, hint: str) -> "CellsheetError":
        """The same error with a hint appended to its one-line message."""
        self.args = (f"{self.args[0]}; {hint}",) + self.args[1:]
        return self


class SceneError(CellsheetError):
    """A scene file or scene value is wrong: names the key and, when known, the line."""

    exit_code = 2

    def __init__(self, message: str, *, key: str | None = None, line: int | None = None,
                 source: str | None = None):
        self.key, self.line, self.source = key, line, source
        where = []
        if source:
            where.append(str(source) + (f":{line}" if line else ""))
        elif line:
            where.append(f"line {line}")
        if key:
            where.append(f"key '{key}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class PluginError(CellsheetError):
    """A rule is unknown, conflicting, or broke the hook contract."""

    exit_code = 2


class RuleError(PluginError):
    """A rule's hook raised, or returned what its hook cannot take, during a run: names the
    rule, where it comes from, the hook, the step and what was wrong or expected."""

    def __init__(self, message: str, *, rule: str | None = None, hook: str | None = None,
                 step: int | None = None):
        self.rule, self.hook, self.step = rule, hook, step
        super().__init__(message)


class InitialConditionError(SceneError):
    """The initial positions (generated or read from a file) are unusable."""


class NumericalInstabilityError(CellsheetError):
    """The state became non-finite or moved implausibly far: names step, cell and cause."""

    exit_code = 3

    def __init__(self, message: str, *, step: int | None = None, cell: int | None = None):
        self.step, self.cell = step, cell
        where = []
        if step is not None:
            where.append(f"step {step}")
        if cell is not None:
            where.append(f"cell {cell}")
        super().__init__(("numerical instability at " + ", ".join(where) + ": " + message)
                         if where else "numerical instability: " + message)


class OutputError(CellsheetError):
    """The output file cannot be written (exists, unwritable, or not a cellsheet file)."""

    exit_code = 4


class Interrupted(CellsheetError):
    """The run was stopped by a signal (Ctrl-C, SIGTERM) after a complete step."""

    exit_code = 130

    def __init__(self, signal_name: str, step: int):
        self.signal_name, self.step = signal_name, step
        super().__init__(f"interrupted by {signal_name} after step {step}")


class EnsembleError(CellsheetError):
    """Some runs of an ensemble failed, or the ensemble cannot run (scheduler, directory)."""

    exit_code = 5


class CalibrationError(SceneError):
    """A targets file, a ``--param`` or a calibration directory is wrong: names the file, line
    and key where known."""

    exit_code = 6


class WindowError(CellsheetError, ValueError):
    """A quantity asked for over a time window the run does not cover: the run is shorter
    than the window, or the window holds too few frames. ``what`` names the quantity and
    ``reason`` the window and the run, e.g. "run of 0.6 hr is shorter than the fit window
    t ≥ 10 hr". The results table shows such a row as "not measured (reason)"."""

    def __init__(self, what: str, reason: str):
        self.what, self.reason = what, reason
        super().__init__(f"{what}: {reason}")
