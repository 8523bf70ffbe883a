"""The scenes packaged with cellsheet: ``cellsheet:NAME`` in ``extends`` and ``load_scene``,
from any directory; the files under examples/ are the same scenes; ``cellsheet scenes``."""

from __future__ import annotations

import fnmatch
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import cellsheet
from cellsheet.cli import main
from cellsheet.errors import SceneError
from cellsheet.scene import packaged_names, scene_to_dict
from cellsheet.scene import packaged as packaged_mod

ROOT = Path(__file__).resolve().parents[1]
NAMES = {"hexanematic": "examples/hexanematic.toml",
         "ablations/beta0": "examples/ablations/beta0.toml",
         "ablations/kappa0": "examples/ablations/kappa0.toml",
         "ablations/no_division": "examples/ablations/no_division.toml",
         "ablations/no_velocity_gate": "examples/ablations/no_velocity_gate.toml",
         "variants/expanding_gas": "examples/variants/expanding_gas.toml"}
SMALL = ["initial.columns=8", "initial.rows=8", "output.path=''"]


def test_every_reference_and_ablation_scene_is_package_data():
    assert set(packaged_names()) == set(NAMES)
    for name in NAMES:  # found through importlib.resources, as an installed package is
        assert (resources.files("cellsheet") / "scenes" / f"{name}.toml").is_file(), name


def test_pyproject_ships_every_packaged_scene():
    """A non-editable install copies only what package-data names: every file under
    cellsheet/scenes must match one of its patterns."""
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = pyproject["tool"]["setuptools"]["package-data"]["cellsheet"]
    files = [p.relative_to(ROOT / "cellsheet").as_posix()
             for p in (ROOT / "cellsheet" / "scenes").rglob("*") if p.is_file()]
    assert files
    for f in files:
        assert any(fnmatch.fnmatchcase(f, pat) and f.count("/") == pat.count("/")
                   for pat in patterns), f


@pytest.mark.parametrize("name", sorted(NAMES))
def test_the_example_file_is_the_packaged_scene(name):
    """examples/*.toml only extend the packaged scenes: one source of truth, the same
    resolved scene by either spelling."""
    example = ROOT / NAMES[name]
    text = example.read_text(encoding="utf-8")
    assert f'extends = "cellsheet:{name}"' in text
    assert "[" not in text.split("extends", 1)[1]  # sets nothing of its own
    assert scene_to_dict(cellsheet.load_scene(example)) == \
        scene_to_dict(cellsheet.load_scene(f"cellsheet:{name}"))


def test_packaged_ablations_extend_the_packaged_reference_by_name():
    """So that a copy printed by `cellsheet scenes show` works from any directory."""
    for name in NAMES:
        if name.startswith("ablations/"):
            text = packaged_mod.packaged_path(name).read_text(encoding="utf-8")
            assert 'extends = "cellsheet:hexanematic"' in text, name


def test_a_scene_outside_the_repository_extends_the_reference_and_runs(tmp_path, monkeypatch):
    scene_file = tmp_path / "elsewhere" / "mine.toml"
    scene_file.parent.mkdir()
    scene_file.write_text('extends = "cellsheet:hexanematic"\n\n[rules.propulsion]\nkappa = 0.5\n',
                          encoding="utf-8")
    monkeypatch.chdir(scene_file.parent)
    scene = cellsheet.load_scene("mine.toml", SMALL)
    assert scene.params("propulsion").kappa == 0.5
    assert scene.params("pair_potential").U0 == \
        cellsheet.load_scene("cellsheet:hexanematic").params("pair_potential").U0
    sim = cellsheet.Simulation(scene).run(3)
    assert sim.step_index == 3 and len(sim.tissue) == 64
    assert np.isfinite(sim.tissue.position).all()


def test_the_cli_runs_a_scene_outside_the_repository(tmp_path, monkeypatch, capsys):
    (tmp_path / "mine.toml").write_text('extends = "cellsheet:ablations/kappa0"\n',
                                        encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    argv = ["run", "mine.toml", "--steps", "2", "-o", "out.h5", "--no-figure", "-q"]
    for s in SMALL[:2]:
        argv += ["--set", s]
    assert main(argv) == 0
    with cellsheet.open_run(tmp_path / "out.h5") as run:
        assert tomllib.loads(run.scene)["rules"]["propulsion"]["kappa"] == 0.0
        assert list(run.steps) == [0, 2]


def test_an_unknown_packaged_name_is_one_line_listing_the_names(tmp_path):
    scene_file = tmp_path / "s.toml"
    scene_file.write_text('# mine\nextends = "cellsheet:hexanematik"\n', encoding="utf-8")
    with pytest.raises(SceneError) as info:
        cellsheet.load_scene(scene_file)
    msg = str(info.value)
    assert "\n" not in msg
    assert f"{scene_file}:2" in msg and "key 'extends'" in msg
    assert "did you mean 'cellsheet:hexanematic'" in msg
    for name in NAMES:
        assert f"cellsheet:{name}" in msg


def test_a_relative_file_in_a_packaged_scene_is_relative_to_the_packaged_file(
        tmp_path, monkeypatch):
    """initial.file written in a packaged scene refers to the file beside it, wherever the
    extending scene lives."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    ref = packaged_mod.packaged_path("hexanematic").read_text(encoding="utf-8")
    made = cellsheet.Simulation(cellsheet.load_scene("cellsheet:hexanematic", SMALL))
    pts, height = made.tissue.position, float(made.boundary.height)
    np.save(pkg / "cells.npy", pts)
    (pkg / "hexanematic.toml").write_text(ref, encoding="utf-8")
    (pkg / "from_file.toml").write_text(
        'extends = "cellsheet:hexanematic"\n[initial]\nkind = "file"\nfile = "cells.npy"\n'
        f'[domain]\nheight = {height!r}\n', encoding="utf-8")
    monkeypatch.setattr(packaged_mod, "scenes_dir", lambda: pkg)
    user = tmp_path / "user"
    user.mkdir()
    (user / "s.toml").write_text('extends = "cellsheet:from_file"\n', encoding="utf-8")
    monkeypatch.chdir(user)
    scene = cellsheet.load_scene("s.toml", ["output.path=''"])
    assert Path(scene.initial.file) == (pkg / "cells.npy").resolve()
    assert np.array_equal(cellsheet.Simulation(scene).tissue.position, pts)


def test_scenes_lists_every_name_with_its_first_comment_line(capsys):
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    for name in NAMES:
        first = packaged_mod.packaged_path(name).read_text(encoding="utf-8").splitlines()[0]
        line = next(l for l in out.splitlines() if l.split()[:1] == [f"cellsheet:{name}"])
        assert line.split(None, 1)[1] == first.lstrip("# ")


def test_scenes_show_prints_a_scene_to_copy(capsys, tmp_path, monkeypatch):
    assert main(["scenes", "show", "ablations/kappa0"]) == 0
    text = capsys.readouterr().out
    copy = tmp_path / "copy.toml"
    copy.write_text(text, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    assert scene_to_dict(cellsheet.load_scene(copy)) == \
        scene_to_dict(cellsheet.load_scene("cellsheet:ablations/kappa0"))
    assert main(["scenes", "show", "cellsheet:hexanematic"]) == 0
    assert capsys.readouterr().out == \
        packaged_mod.packaged_path("hexanematic").read_text(encoding="utf-8")


def test_scenes_show_an_unknown_name_is_one_line(capsys):
    assert main(["scenes", "show", "kappa0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("cellsheet: error: no packaged scene")
    assert "cellsheet:ablations/kappa0" in err


def test_an_ensemble_plan_takes_a_packaged_name(tmp_path):
    from cellsheet.ensemble import plan_ensemble

    plan = plan_ensemble("cellsheet:ablations/kappa0", tmp_path / "ens", runs=2,
                         overrides=SMALL[:2])
    assert Path(plan.scene) == packaged_mod.packaged_path("ablations/kappa0").resolve()
    assert len(plan.tasks) == 2
