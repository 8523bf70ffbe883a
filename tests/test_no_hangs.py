"""No hangs, no unbounded cost: inputs that used to run for minutes (or ask for hundreds of
GiB) end within seconds in one ``cellsheet: error:`` line. Each case runs in a subprocess
with a timeout, so a regression fails here instead of hanging the suite.

- files: ``cellsheet figures`` and ``--resume`` of a truncated output file (HDF5's SWMR
  reader retries every failed checksum, for minutes);
- geometry: a cell 10⁷ µm from the others, a strip 10¹² µm high, a ghost spacing or an
  alpha radius far below the cells' size, a daughter placed far away: rejected with the
  reason and the bound (the counts of anchors and ghosts they imply);
- time: ``run.adaptive`` with dt = 1000 hr gives up after a bounded number of substeps,
  naming the step and the dt it reached.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from small_scene import SCENE

pytestmark = pytest.mark.subprocess  # every test runs the command line in a child process

TIMEOUT = 45  # s; each case takes a few (most of it the start-up of Python and numba)


def scene(tmp_path: Path) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(SCENE)
    return path


def one_line(argv, cwd, code: int, *, python=None) -> str:
    """Run ``cellsheet ARGV`` (or the script ``python``); it must end within TIMEOUT in one
    error line with exit ``code``."""
    env = {k: v for k, v in os.environ.items() if k != "CELLSHEET_DEBUG"}
    cmd = [sys.executable, "-c", python] if python else \
        [sys.executable, "-m", "cellsheet.cli", *map(str, argv)]
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                         timeout=TIMEOUT, preexec_fn=capped)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == code, out.stderr
    assert len(lines) == 1 and lines[0].startswith("cellsheet: error: "), out.stderr
    return lines[0]


def capped():
    """In the child: at most 4 GiB of address space, so that a regression that asks for
    hundreds of GiB fails there at once instead of taking the machine's memory."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))


@pytest.fixture(scope="module")
def truncated(tmp_path_factory) -> Path:
    """A finished run's output file cut to its first 4000 bytes."""
    from cellsheet.cli import main

    d = tmp_path_factory.mktemp("trunc")
    assert main(["run", str(scene(d)), "-o", str(d / "run.h5"), "-q"]) == 0
    os.truncate(d / "run.h5", 4000)
    return d / "run.h5"


# -- truncated files -------------------------------------------------------------------------
def test_figures_of_a_truncated_file_end_in_one_line(truncated, tmp_path):
    line = one_line(["figures", truncated, "-o", tmp_path / "figs"], tmp_path, 4)
    assert line.startswith(f"cellsheet: error: cannot read {truncated}: it is truncated (it "
                           "holds 4000 of its ")


def test_resume_of_a_truncated_file_ends_in_one_line(truncated, tmp_path):
    line = one_line(["run", "--resume", truncated], tmp_path, 4)
    assert line.startswith(f"cellsheet: error: cannot resume from {truncated}: it is "
                           "truncated (it holds 4000 of its ")
    assert line.endswith(" bytes, and metadata it needs are gone)")


# -- geometry far off the cells' size --------------------------------------------------------
def _positions_scene(tmp_path: Path, points: np.ndarray, height: float) -> Path:
    np.save(tmp_path / "p.npy", points)
    s = scene(tmp_path)
    (tmp_path / "f.toml").write_text(f'extends = "{s.name}"\n[initial]\nkind = "file"\n'
                                     f'file = "p.npy"\n[domain]\nheight = {height}\n')
    return tmp_path / "f.toml"


def _sheet():
    from cellsheet.initial import hexagonal_sheet

    return hexagonal_sheet(8, 8, 7.1, 2.0, 0.05, np.random.default_rng(0))


def test_a_cell_ten_million_microns_away_is_refused(tmp_path):
    pts, height = _sheet()
    pts[5, 0] = 1e7
    line = one_line(["run", _positions_scene(tmp_path, pts, height)], tmp_path, 2)
    assert line == (
        f"cellsheet: error: {tmp_path / 'f.toml'}, key 'initial.file': initial position 5 at "
        "x = 1e+07 µm makes the cells' box 1e+07 µm wide: 1.67e+06 anchor points around it "
        "(one every boundary.alpha_radius = 12 µm); at most 20000, so at most about 1.2e+05 "
        "µm from the first cell to the last in x")


def test_a_strip_a_million_kilometres_high_is_refused(tmp_path):
    pts, _ = _sheet()
    line = one_line(["run", _positions_scene(tmp_path, pts, 1e12)], tmp_path, 2)
    assert line == (
        f"cellsheet: error: {tmp_path / 'f.toml'}, key 'domain.height': 1e+12 µm: a strip that "
        "high needs 1.67e+11 anchor points around the sheet (one every boundary.alpha_radius = "
        "12 µm); at most 20000, so a strip at most about 1.2e+05 µm high")


@pytest.mark.parametrize("setting, expected", [
    ("boundary.ghost_spacing=1e-4",
     "key 'boundary.ghost_spacing': 0.0001 µm is far below the cells' spacing of 2.86 µm: "
     "2.86e+04 ghosts along each boundary cell; at least 0.00286 µm (1/1000 of the spacing)"),
    ("boundary.alpha_radius=1e-9",
     "key 'boundary.alpha_radius': 1e-09 µm is far below the cells' spacing of 2.86 µm: no "
     "triangle of neighbouring cells is that small, so every cell would be alone, and the "
     "anchors around the sheet, one every alpha_radius, would number 2.65e+11; at least "
     "0.0286 µm (1/100 of the spacing)"),
    ("boundary.r_offset=1e6",
     "key 'boundary.ghost_spacing': 2 µm with boundary.r_offset = 1e+06 µm puts 3.14e+06 "
     "ghosts on the ring around each lone cell or corner; at most 10000, so at least 628 µm"),
])
def test_a_ghost_spacing_or_alpha_radius_far_below_the_cells_is_refused_at_load(
        tmp_path, setting, expected):
    line = one_line(["run", scene(tmp_path), "--set", setting], tmp_path, 2)
    assert line.endswith(expected), line


PLACE_FAR = """
import sys
import numpy as np
import cellsheet
from cellsheet import Rule, hookimpl
from cellsheet.cli import main

class FarAway(Rule):
    name = "far_away"

    @hookimpl
    def cellsheet_division_place(self, tissue, mothers):
        out = tissue.position[mothers].copy()
        out[:, 0] += 1e7
        return out

scene = cellsheet.load_scene(sys.argv[1], ["rules.division.enabled=false",
                                           "rules.division_timer.initial_max=0.01",
                                           "rules.area_gate.enabled=false",
                                           "rules.velocity_gate.enabled=false",
                                           "rules.shape_gate.enabled=false"])
try:
    cellsheet.Simulation(scene, rules=[FarAway()]).run(3)
except cellsheet.CellsheetError as exc:
    print(f"cellsheet: error: {exc}", file=sys.stderr)
    sys.exit(exc.exit_code)
"""


def test_a_daughter_placed_ten_million_microns_away_is_refused(tmp_path):
    s = scene(tmp_path)
    line = one_line([], tmp_path, 2, python=PLACE_FAR.replace("sys.argv[1]", repr(str(s))))
    assert line.startswith("cellsheet: error: rule 'far_away' (class __main__.FarAway) "
                           "returned a daughter 1e+07 µm from its mother, cell ")
    assert line.endswith(" from cellsheet_division_place at step 1; expected daughters "
                         "within 5 x the mother's radius √(A/π) = 1.72 µm of it")


# -- run.adaptive gives up ---------------------------------------------------------------------
def test_adaptive_with_dt_1000_gives_up_after_max_halvings(tmp_path):
    line = one_line(["run", scene(tmp_path), "--set", "run.adaptive=true", "--set",
                     "run.dt=1000"], tmp_path, 3)
    assert line.startswith("cellsheet: error: numerical instability at step ")
    assert line.endswith("; run.adaptive halved this step 6 times (run.max_halvings) down to "
                         "dt = 15.6 hr and it still failed: reduce run.dt")


def test_adaptive_with_dt_1000_and_30_halvings_gives_up_within_its_budget(tmp_path):
    line = one_line(["run", scene(tmp_path), "--set", "run.adaptive=true", "--set",
                     "run.dt=1000", "--set", "run.max_halvings=30"], tmp_path, 3)
    assert line.startswith("cellsheet: error: numerical instability at step ")
    assert "; run.adaptive gave up: this step took 10" in line  # 1023 to 1025 substeps
    assert "substeps (its budget is 1024), halved " in line
    assert line.endswith(" hr: reduce run.dt")
