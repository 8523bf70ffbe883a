"""Scene loading: the reference scene, ``extends``, ``--set`` overrides, and every error a user
can make in a scene file, each a SceneError naming the key and the line."""

from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cellsheet
from cellsheet import InitialConditionError, SceneError
from cellsheet.scene import parse_override, scene_to_dict

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "examples" / "hexanematic.toml"
BUILTIN_RULES = ["semi_implicit_euler", "velocity_damping", "propulsion", "pair_potential", "wall",
                 "motility_decay", "ou_noise", "alignment", "front_bias", "division",
                 "division_timer", "area_gate", "velocity_gate", "shape_gate"]
SMALL = ["initial.columns=6", "initial.rows=6"]


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
    return path


def child(tmp_path: Path, body: str, name: str = "scene.toml") -> Path:
    """A scene extending the reference; ``body`` starts on line 2."""
    return write(tmp_path / name, f'extends = "{REFERENCE.as_posix()}"\n' +
                 textwrap.dedent(body).lstrip("\n"))


def load_error(path, overrides=()) -> SceneError:
    with pytest.raises(SceneError) as info:
        cellsheet.load_scene(path, overrides)
    return info.value


def sim_error(path, overrides=()) -> SceneError:
    scene = cellsheet.load_scene(path, overrides)
    with pytest.raises(SceneError) as info:
        cellsheet.Simulation(scene)
    return info.value


# -- the reference scene ----------------------------------------------------------------------
def test_reference_scene_loads_with_paper_values():
    scene = cellsheet.load_scene(REFERENCE)
    assert scene.run.dt == 0.01 and scene.run.steps == 10000 and scene.run.seed == 1
    assert (scene.initial.kind, scene.initial.columns, scene.initial.rows) == ("hexagonal", 38, 40)
    assert scene.initial.mean_area == 6.9  # calibrated: the measured <A>(t = 0) is ≈ 7.3
    assert scene.domain.x_min == 0.0
    assert scene.output.every == 100 and scene.output.path == "out/hexanematic.h5"
    assert list(scene.rules) == BUILTIN_RULES  # file order is kept
    assert all(r.enabled for r in scene.rules.values())
    assert scene.params("alignment").beta == 0.16
    assert scene.params("area_gate").R_d == 5.2
    assert scene.params("velocity_gate").v_max == 2.0
    assert scene.params("shape_gate").R0 == 2.0
    assert scene.params("wall").x0 == 2.0
    assert scene.params("division") is None  # a rule without parameters
    # resolved tables carry the defaults the file leaves out
    wall = scene.rules["wall"].table
    assert set(wall) == {"enabled", "k", "x0", "damp_motility"}
    assert wall["enabled"] is True and wall["damp_motility"] is True
    assert scene.source == str(REFERENCE)


def test_reference_scene_builds_a_simulation():
    sim = cellsheet.Simulation(cellsheet.load_scene(REFERENCE, SMALL))
    assert len(sim.tissue) == 36
    assert set(sim.rules) == set(BUILTIN_RULES)


# -- extends ------------------------------------------------------------------------------------
def test_extends_merges_tables_key_by_key(tmp_path):
    path = child(tmp_path, """
        [run]
        steps = 5

        [rules.propulsion]
        kappa = 0.5

        [rules.division]
        enabled = false
        """)
    ref = cellsheet.load_scene(REFERENCE)
    scene = cellsheet.load_scene(path)
    assert scene.run.steps == 5
    assert scene.run.dt == ref.run.dt and scene.run.seed == ref.run.seed  # siblings inherited
    assert scene.params("propulsion").kappa == 0.5
    assert not scene.rules["division"].enabled
    assert list(scene.rules) == list(ref.rules)  # no rule lost or added
    for name in BUILTIN_RULES:
        if name not in ("propulsion", "division"):
            assert scene.rules[name] == ref.rules[name], name
    assert scene.initial == ref.initial and scene.boundary == ref.boundary


def test_extends_chain_is_relative_to_each_file(tmp_path):
    write(tmp_path / "a" / "base.toml", f'extends = "{REFERENCE.as_posix()}"\n[run]\nseed = 7\n')
    write(tmp_path / "a" / "b" / "mid.toml", 'extends = "../base.toml"\n[run]\nsteps = 3\n')
    top = write(tmp_path / "top.toml", 'extends = "a/b/mid.toml"\n[run]\ndt = 0.02\n')
    scene = cellsheet.load_scene(top)
    assert (scene.run.seed, scene.run.steps, scene.run.dt) == (7, 3, 0.02)


# -- --set overrides -----------------------------------------------------------------------------
def test_overrides_are_parsed_as_toml_values():
    scene = cellsheet.load_scene(REFERENCE, [
        "run.seed=5", "run.dt=1e-3", "rules.propulsion.kappa=0", "output.figure=false",
        "output.path=runs/a b.h5", 'initial.kind="hexagonal"', "rules.alignment.beta = 0.5",
        "rules.wall.enabled=false"])
    assert scene.run.seed == 5 and type(scene.run.seed) is int
    assert scene.run.dt == 1e-3
    kappa = scene.params("propulsion").kappa
    assert kappa == 0.0 and type(kappa) is float  # an integer TOML value for a float field
    assert scene.output.figure is False
    assert scene.output.path == "runs/a b.h5"  # not TOML: taken as a plain string
    assert scene.initial.kind == "hexagonal"
    assert scene.params("alignment").beta == 0.5
    assert not scene.rules["wall"].enabled


def test_overrides_win_over_the_file_and_its_parents(tmp_path):
    path = child(tmp_path, "[run]\nsteps = 5\n")
    scene = cellsheet.load_scene(path, ["run.steps=9"])
    assert scene.run.steps == 9


def test_parse_override_types():
    assert parse_override("a.b.c=[1, 2]") == (["a", "b", "c"], [1, 2])
    assert parse_override("x=true") == (["x"], True)
    assert parse_override("x=out/run.h5") == (["x"], "out/run.h5")
    assert parse_override("x=a=b") == (["x"], "a=b")
    with pytest.raises(SceneError, match="dotted.key=value"):
        parse_override("run.steps")
    with pytest.raises(SceneError, match="not a dotted key"):
        parse_override("run..steps=1")


@settings(max_examples=40, deadline=None)
@given(st.integers(min_value=-10**12, max_value=10**12),
       st.floats(allow_nan=False, allow_infinity=False), st.booleans())
def test_parse_override_roundtrips_numbers_and_booleans(i, x, b):
    assert parse_override(f"k={i}")[1] == i
    assert parse_override(f"k={x!r}")[1] == x
    assert parse_override(f"k={str(b).lower()}")[1] is b


# -- errors in a scene file: SceneError with key and line -------------------------------------
def check(err: SceneError, key: str, line: int | None, *fragments: str, source=None):
    msg = str(err)
    assert err.key == key, msg
    assert f"'{key}'" in msg, msg
    if line is not None:
        assert err.line == line, msg
        assert re.search(rf"(:|line ){line}\b", msg), msg
    for frag in fragments:
        assert frag in msg, msg
    if source is not None:
        m = re.match(r"^(.*?)(?::\d+)?, key ", msg)
        assert m and Path(m.group(1)).resolve() == Path(source).resolve(), msg


def test_unknown_top_level_section(tmp_path):
    path = child(tmp_path, "# typo\n[runn]\nseed = 2\n")
    check(load_error(path), "runn", 3, "unknown section", "did you mean 'run'", source=path)


def test_unknown_key_in_a_section_with_near_miss(tmp_path):
    path = child(tmp_path, "[run]\nsteps = 3\nsed = 2\n")
    check(load_error(path), "run.sed", 4, "unknown key", "did you mean 'seed'", source=path)


def test_unknown_key_without_near_miss(tmp_path):
    path = child(tmp_path, "[boundary]\nzzzz = 1\n")
    err = load_error(path)
    check(err, "boundary.zzzz", 3, "unknown key")
    assert "did you mean" not in str(err)


def test_unknown_rule_with_near_miss(tmp_path):
    path = child(tmp_path, "[rules.propulsoin]\nkappa = 1.0\n")
    check(load_error(path), "rules.propulsoin", 2, "unknown rule", "did you mean 'propulsion'",
          "installed rules:", source=path)


def test_unknown_rule_parameter(tmp_path):
    path = child(tmp_path, "[rules.propulsion]\nkapa = 1.0\n")
    check(load_error(path), "rules.propulsion.kapa", 3, "unknown key", "did you mean 'kappa'")


def test_parameter_of_a_rule_that_takes_none(tmp_path):
    path = child(tmp_path, "[rules.division]\nrate = 1.0\n")
    check(load_error(path), "rules.division.rate", 3, "takes no parameters")


def test_unknown_rule_parameter_in_dotted_key_form(tmp_path):
    path = child(tmp_path, "[rules]\npropulsion.kapa = 2.0\n")
    check(load_error(path), "rules.propulsion.kapa", 3, "unknown key")


@pytest.mark.parametrize("table, key, value, line, expect", [
    ("run", "dt", '"0.01"', 3, "expected a number, got a string"),
    ("rules.alignment", "beta", "true", 3, "expected a number, got a boolean"),
    ("initial", "columns", "true", 3, "expected a whole number, got a boolean"),
    ("initial", "rows", "4.5", 3, "expected a whole number"),
    ("output", "figure", "1", 3, "expected true or false"),
    ("output", "path", "3", 3, "expected a string"),
    ("rules.wall", "enabled", '"no"', 3, "expected true or false"),
    ("run", "dt", "nan", 3, "finite"),
])
def test_wrong_type(tmp_path, table, key, value, line, expect):
    path = child(tmp_path, f"[{table}]\n{key} = {value}\n")
    check(load_error(path), f"{table}.{key}", line, expect, source=path)


@pytest.mark.parametrize("table, key, value, expect", [
    ("run", "dt", "0", "must be > 0"),
    ("run", "dt", "-0.01", "must be > 0"),
    ("run", "steps", "-1", "must be >= 0"),
    ("initial", "columns", "0", "must be >= 1"),
    ("initial", "rows", "-3", "must be >= 1"),
    ("initial", "mean_area", "-7.1", "must be > 0"),
    ("domain", "height", "-1.0", "must be >= 0"),
    ("boundary", "alpha_radius", "-6.0", "must be > 0"),
    ("boundary", "ghost_spacing", "0", "must be > 0"),
    ("output", "every", "0", "must be >= 1"),
    ("rules.area_gate", "R_d", "-5.2", "must be >= 0"),
    ("rules.ou_noise", "tau", "0", "must be > 0"),
    ("initial", "kind", '"hexagonl"', "did you mean 'hexagonal'"),
])
def test_out_of_range(tmp_path, table, key, value, expect):
    path = child(tmp_path, f"[{table}]\n\n{key} = {value}\n")
    check(load_error(path), f"{table}.{key}", 4, expect, source=path)


def test_error_in_a_parent_names_the_parent_file_and_line(tmp_path):
    base = write(tmp_path / "base.toml", f"""
        extends = "{REFERENCE.as_posix()}"
        # a comment

        [run]
        dt = 0
        """)
    top = write(tmp_path / "sub" / "top.toml", 'extends = "../base.toml"\n[run]\nsteps = 4\n')
    check(load_error(top), "run.dt", 5, "must be > 0", source=base)


def test_malformed_toml_names_the_line(tmp_path):
    path = write(tmp_path / "bad.toml", "[run]\nseed = 1\nsteps = = 2\n")
    err = load_error(path)
    assert err.line == 3
    assert f"{path}:3" in str(err) and "not valid TOML" in str(err)


def test_missing_scene_file(tmp_path):
    err = load_error(tmp_path / "nope.toml")
    assert "scene file not found" in str(err) and "nope.toml" in str(err)


def test_missing_parent_scene_file(tmp_path):
    path = write(tmp_path / "s.toml", 'extends = "nope.toml"\n')
    assert "not found" in str(load_error(path))


def test_extends_must_be_a_string(tmp_path):
    path = write(tmp_path / "s.toml", "# header\nextends = 3\n")
    check(load_error(path), "extends", 2, "expected a path string", source=path)


def test_bad_extends_in_a_parent_names_the_parents_line(tmp_path):
    write(tmp_path / "base.toml", "# a\n# b\n# c\nextends = 3\n")
    top = write(tmp_path / "top.toml", '# top\n\nextends = "base.toml"\n')
    check(load_error(top), "extends", 4, "expected a path string",
          source=tmp_path / "base.toml")


def test_extends_cycle_is_an_error(tmp_path):
    write(tmp_path / "a.toml", 'extends = "b.toml"\n[run]\nseed = 1\n')
    write(tmp_path / "b.toml", '# b\nextends = "a.toml"\n')
    err = load_error(tmp_path / "a.toml")
    assert err.key == "extends" and "cycle" in str(err)
    self_ref = write(tmp_path / "self.toml", 'extends = "self.toml"\n')
    assert "cycle" in str(load_error(self_ref))


def test_extends_cycle_names_the_file_and_line_that_close_it(tmp_path):
    write(tmp_path / "a.toml", 'extends = "b.toml"\n[run]\nseed = 1\n')
    b = write(tmp_path / "b.toml", '# b\nextends = "a.toml"\n')
    check(load_error(tmp_path / "a.toml"), "extends", 2, "cycle", source=b)


# -- errors in --set overrides -------------------------------------------------------------
def test_override_with_unknown_key_names_set():
    err = load_error(REFERENCE, ["run.sed=3"])
    assert err.key == "run.sed" and "--set" in str(err) and "did you mean 'seed'" in str(err)


def test_override_with_unknown_section_or_rule():
    assert "unknown section" in str(load_error(REFERENCE, ["nosuch.x=1"]))
    err = load_error(REFERENCE, ["rules.propulsoin.kappa=1"])
    assert err.key == "rules.propulsoin" and "did you mean 'propulsion'" in str(err)


@pytest.mark.parametrize("override, key, expect", [
    ("run.dt=abc", "run.dt", "expected a number, got a string"),
    ("run.dt=true", "run.dt", "expected a number, got a boolean"),
    ("run.dt=0", "run.dt", "must be > 0"),
    ("run.steps=1.5", "run.steps", "expected a whole number"),
    ("run.dt.x=1", "run.dt.x", "not a table"),
])
def test_override_with_bad_value(override, key, expect):
    err = load_error(REFERENCE, [override])
    assert err.key == key and expect in str(err)


def test_override_error_names_set_not_the_files_line():
    err = load_error(REFERENCE, ["run.dt=0"])
    assert "--set" in str(err), str(err)
    assert err.line is None


# -- errors in the initial positions (detected when the Simulation is built) ---------------
def file_scene(tmp_path, name="pos.csv", content=None, height=20.0, x_min=0.0):
    if content is not None:
        (tmp_path / name).write_text(content)
    return child(tmp_path, f"""
        [initial]
        kind = "file"
        file = "{name}"

        [domain]
        height = {height}
        x_min = {x_min}
        """)


def test_positions_from_csv_load(tmp_path):
    path = file_scene(tmp_path, content="x,y\n3,4\n5,6\n\n# note\n4,10\n8,12\n")
    sim = cellsheet.Simulation(cellsheet.load_scene(path))
    assert np.array_equal(sim.tissue.position, [[3, 4], [5, 6], [4, 10], [8, 12]])
    assert sim.boundary.height == 20.0


def test_positions_from_npy_load(tmp_path):
    np.save(tmp_path / "pos.npy", np.array([[3.0, 4.0], [5.0, 6.0], [4.0, 10.0]]))
    sim = cellsheet.Simulation(cellsheet.load_scene(file_scene(tmp_path, "pos.npy")))
    assert len(sim.tissue) == 3


def test_missing_positions_file(tmp_path):
    err = sim_error(file_scene(tmp_path, "nope.csv"))
    assert isinstance(err, InitialConditionError)
    check(err, "initial.file", None, "not found", "nope.csv")


def test_kind_file_without_a_file(tmp_path):
    path = child(tmp_path, '[initial]\nkind = "file"\n[domain]\nheight = 10.0\n')
    check(sim_error(path), "initial.file", None, "needs initial.file")


def test_positions_from_a_file_need_a_height(tmp_path):
    path = file_scene(tmp_path, content="3,4\n5,6\n", height=0.0)
    check(sim_error(path), "domain.height", None, "domain.height > 0")


@pytest.mark.parametrize("content, line, expect", [
    ("x,y\n3,4\n5,abc\n", 3, "not two numbers"),
    ("3,4\n5,6,7\n", 2, "expected 2 columns"),
    ("3,4\n\n7\n", 3, "expected 2 columns"),
    ("3,4\nx,y\n", 2, "not two numbers"),  # a header is only allowed first
])
def test_malformed_csv_names_the_line(tmp_path, content, line, expect):
    err = sim_error(file_scene(tmp_path, content=content))
    assert isinstance(err, InitialConditionError)
    check(err, "initial.file", None, expect, f"pos.csv:{line}:")


def test_empty_csv(tmp_path):
    err = sim_error(file_scene(tmp_path, content="x,y\n"))
    check(err, "initial.file", None, "expected N rows of two numbers")


def test_csv_header_after_a_comment(tmp_path):
    path = file_scene(tmp_path, content="# exported positions\nx,y\n3,4\n5,6\n")
    assert len(cellsheet.Simulation(cellsheet.load_scene(path)).tissue) == 2


def test_npy_with_wrong_shape(tmp_path):
    np.save(tmp_path / "pos.npy", np.arange(6.0))
    check(sim_error(file_scene(tmp_path, "pos.npy")), "initial.file", None, "got shape (6,)")


@pytest.mark.parametrize("content, index", [("3,4\nnan,6\n", 1), ("3,4\n5,6\n7,inf\n", 2)])
def test_non_finite_position(tmp_path, content, index):
    err = sim_error(file_scene(tmp_path, content=content))
    check(err, "initial", None, f"initial position {index} is not finite")


def test_non_finite_position_from_npy(tmp_path):
    np.save(tmp_path / "pos.npy", np.array([[3.0, 4.0], [np.nan, 5.0]]))
    check(sim_error(file_scene(tmp_path, "pos.npy")), "initial", None, "not finite")


def test_position_behind_the_wall(tmp_path):
    err = sim_error(file_scene(tmp_path, content="3,4\n-1,6\n5,5\n"))
    check(err, "initial", None, "initial position 1", "x = -1", "behind the wall")
    err = sim_error(file_scene(tmp_path, content="3,4\n4,6\n", x_min=3.5))
    check(err, "initial", None, "initial position 0", "x_min = 3.5")


def test_position_outside_the_strip(tmp_path):
    err = sim_error(file_scene(tmp_path, content="3,4\n2,26\n"))
    check(err, "initial", None, "initial position 1", "y = 26", "outside [0, 20)")


def test_relative_positions_file_in_a_parent_scene(tmp_path):
    (tmp_path / "pos.csv").write_text("3,4\n5,6\n")
    file_scene(tmp_path, "pos.csv")  # tmp_path/scene.toml names pos.csv beside itself
    top = write(tmp_path / "sub" / "top.toml", 'extends = "../scene.toml"\n')
    assert len(cellsheet.Simulation(cellsheet.load_scene(top)).tissue) == 2


# -- scenes round-trip ---------------------------------------------------------------------
def test_scene_to_dict_is_complete_and_reloads():
    from cellsheet import scene_from_dict

    scene = cellsheet.load_scene(REFERENCE, ["run.steps=3"])
    data = scene_to_dict(scene)
    assert set(data) == {"run", "initial", "domain", "boundary", "output", "rules"}
    again = scene_from_dict(data, source=scene.source, base_dir=scene.base_dir)
    assert again == scene
    assert math.isclose(again.params("ou_noise").rho0, 0.2)
