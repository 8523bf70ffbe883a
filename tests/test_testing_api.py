"""cellsheet.testing, the helpers for users' own tests: the strategies produce what they
claim, every invariant check passes on a sound input and fails (AssertionError, clear
message) on a deliberately broken one, ``check_rule`` passes a well-behaved rule and names
the hook a broken one breaks, and the example of docs/plugins.md runs as written."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings

import cellsheet
from cellsheet import Boundary, Geometry, NumericalInstabilityError, Rule, Tissue, hookimpl
from cellsheet.boundary import Ghosts
from cellsheet.geometry.geometry import Neighbours
from cellsheet.testing import (DivisionMomentumCheck, check_closed, check_finite, check_ids,
                               check_in_strip, check_momentum_kept, check_neighbours,
                               check_polygons_tile, check_rule, check_simulation,
                               check_tiling, reference_scene, simulation)
from cellsheet.testing import strategies as S

from conftest import PROPERTY, lattice, min_image

ROOT = Path(__file__).resolve().parents[1]
D = np.sqrt(2.0 * 7.1 / np.sqrt(3.0))


def nearest(pts, H):
    d = min_image(pts[:, None, :] - pts[None, :, :], H)
    r = np.hypot(d[..., 0], d[..., 1])
    np.fill_diagonal(r, np.inf)
    return r.min(axis=1)


# -- strategies -------------------------------------------------------------------------------
@PROPERTY
@given(S.positions(S.KINDS))
def test_every_kind_is_a_tissue_inside_the_strip(cfg):
    pts, H = cfg
    assert isinstance(pts, np.ndarray) and pts.dtype == np.float64 and pts.shape[1] == 2
    assert 1 <= len(pts) <= 41 and isinstance(H, float) and H > 0
    assert np.all((pts[:, 1] >= 0.0) & (pts[:, 1] < H))
    assert np.all(pts[:, 0] >= 0.5 - 1e-9)  # in front of the wall at x_min = 0


@PROPERTY
@given(S.positions())
def test_valid_kinds_have_a_sound_geometry(cfg):
    pts, H = cfg
    geo = Geometry(pts, Boundary(height=H))
    check_tiling(geo)
    check_closed(geo)
    check_neighbours(geo.neighbours, positions=pts, height=H)


@PROPERTY
@given(S.positions("random"))
def test_random_sheets_are_at_sheet_density(cfg):
    pts, H = cfg
    assert 2 <= len(pts) <= 40 and 8.0 <= H <= 25.0
    assert nearest(pts, H).min() > 0.4
    if len(pts) >= 10:
        # the points fill a box of density 0.08-0.3 per µm², and their own box is smaller:
        # the lower bound always holds; the measured density exceeds the drawn one by the
        # ratio of the boxes, which stays below 2 except with probability ~n 2^-(n-1)
        # (a long hypothesis run found 10 points at 0.52)
        area = np.ptp(pts[:, 0]) * H
        assert 0.05 < len(pts) / area
        if len(pts) >= 20:
            assert len(pts) / area < 0.6


@PROPERTY
@given(S.positions("hex"))
def test_exact_hexagonal_lattice(cfg):
    pts, H = cfg
    np.testing.assert_allclose(nearest(pts, H), D, rtol=1e-9)
    assert np.any(pts[:, 1] == 0.0)  # a row on the seam


@PROPERTY
@given(S.positions("hex_jittered"))
def test_jittered_hexagonal_patch(cfg):
    pts, H = cfg
    r = nearest(pts, H)
    # Gaussian jitter has no bound, so single pairs can come close: check the typical
    # spacing. A jitter of at most 25 % keeps the median near the lattice spacing, but only
    # on a patch of some size: over 4 000 draws per size at jitter 0.25 the smallest median
    # was 0.17 D on 2 x 3 cells and 0.27 D on 12 or more (a long hypothesis run found a
    # 6-cell patch at 0.39 D)
    assert np.ptp(r) > 1e-6 and np.median(r) < 1.5 * D and np.all(r > 0)
    if len(pts) >= 12:
        assert np.median(r) > 0.25 * D


@PROPERTY
@given(S.positions("square"))
def test_square_lattice_is_square(cfg):
    pts, H = cfg
    xs, ys = np.unique(pts[:, 0]), np.unique(pts[:, 1])
    assert len(xs) * len(ys) == len(pts)
    s = np.diff(xs)
    np.testing.assert_allclose(s, s[0], rtol=1e-9)
    np.testing.assert_allclose(nearest(pts, H), s[0], rtol=1e-9)


@PROPERTY
@given(S.positions("collinear"))
def test_collinear_rows_are_on_one_line(cfg):
    pts, H = cfg
    assert len(pts) >= 2
    assert np.ptp(pts[:, 0]) == 0.0 or np.ptp(pts[:, 1]) == 0.0


@PROPERTY
@given(S.positions("duplicate"))
def test_duplicate_repeats_a_cell_exactly_and_the_geometry_refuses_it(cfg):
    pts, H = cfg
    assert np.any(np.all(pts[:-1] == pts[-1], axis=1))
    with pytest.raises(NumericalInstabilityError, match="coincides with cell"):
        Geometry(pts, Boundary(height=H)).areas


@PROPERTY
@given(S.positions("near_coincident"))
def test_near_coincident_cells_are_1e_12_apart(cfg):
    pts, H = cfg
    d = np.hypot(*(pts[:-1] - pts[-1]).T)
    assert 0.0 < d.min() < 2e-12


@PROPERTY
@given(S.positions("seam"))
def test_seam_has_a_cell_on_it_and_one_just_below_the_top(cfg):
    pts, H = cfg
    assert np.any(pts[:, 1] == 0.0)
    assert np.any(pts[:, 1] == np.nextafter(H, 0.0))
    # the two seam cells keep clear of every other cell (the rest is the base sheet's own
    # spacing: a jittered patch may hold closer pairs)
    for k in (0, 1):
        d = np.hypot(pts[:, 0] - pts[k, 0], (pts[:, 1] - pts[k, 1] + H / 2) % H - H / 2)
        d[k] = np.inf
        assert d.min() > 0.3


@PROPERTY
@given(S.positions("sparse"))
def test_sparse_sets_have_one_to_three_cells(cfg):
    pts, H = cfg
    assert 1 <= len(pts) <= 3


def test_unknown_kind():
    with pytest.raises(ValueError, match="unknown kind"):
        S.positions("hexagonl")


@settings(PROPERTY, max_examples=10)
@given(S.scenes(steps=3))
def test_scenes_are_valid_small_scenes(data):
    scene = cellsheet.scene_from_dict(data)
    assert scene.initial.columns <= 6 and scene.initial.rows <= 6
    assert scene.rules["euler_maruyama"].enabled
    on = {name for name, r in scene.rules.items() if r.enabled}
    if "division" in on:
        assert "division_timer" in on
    for (rule, key), (lo, hi) in S.VARIED.items():
        assert lo <= getattr(scene.params(rule), key) <= hi
    for (rule, key), choices in S.CHOSEN.items():
        assert getattr(scene.params(rule), key) in choices
    sim = cellsheet.Simulation(scene).run()
    assert sim.step_index == 3
    check_simulation(sim)


def test_scenes_switch_rules_off_and_vary_parameters():
    seen_off, seen_values = set(), set()

    @settings(PROPERTY, max_examples=30)
    @given(S.scenes())
    def collect(data):
        seen_off.update(k for k, v in data["rules"].items() if not v["enabled"])
        seen_values.add(data["rules"]["pair_potential"].get("U0"))

    collect()
    assert {"propulsion", "alignment", "division"} <= seen_off
    assert len(seen_values - {None}) >= 2 and None in seen_values


def test_simulation_starts_from_the_given_positions():
    pts = np.array([[3.0, 1.0], [5.0, 4.0], [4.0, 8.0]])
    sim = simulation(reference_scene(), (pts, 10.0))
    np.testing.assert_array_equal(sim.tissue.position, pts)
    assert sim.boundary.height == 10.0
    s = cellsheet.load_scene(ROOT / "examples" / "hexanematic.toml", ["output.path=''"])
    sim = simulation(s, (pts, 10.0))  # a Scene works too
    np.testing.assert_array_equal(sim.tissue.position, pts)


@pytest.mark.subprocess
def test_invariants_work_without_hypothesis():
    """hypothesis is only in the [test] extra: the invariant checks import without it, the
    strategies say what to install."""
    code = textwrap.dedent("""
        import sys
        sys.modules["hypothesis"] = None  # as if it were not installed
        import numpy as np
        import cellsheet.testing as T
        from cellsheet import Boundary, Geometry
        pts = np.array([[2.0, 1.0], [4.0, 3.0], [3.0, 6.0]])
        T.check_tiling(Geometry(pts, Boundary(height=9.0)))
        try:
            T.positions
        except ImportError as exc:
            print(exc)
        """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "cellsheet.testing.positions needs hypothesis: pip install 'cellsheet[test]'" in \
        r.stdout


# -- invariants: sound inputs pass, broken ones fail ------------------------------------------
UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def test_polygons_that_tile_pass():
    check_polygons_tile([UNIT, UNIT + (1.0, 0.0), UNIT + (0.0, 1.0)], [1.0, 1.0, 1.0],
                        height=2.0)


def test_overlapping_polygons_fail():
    with pytest.raises(AssertionError, match=r"cells 0 and 1 overlap by 0\.5 µm²"):
        check_polygons_tile([UNIT, UNIT + (0.5, 0.0)], [1.0, 1.0])


def test_polygons_overlapping_across_the_seam_fail():
    below = UNIT + (0.0, -0.5)  # sticks out below y = 0 ...
    top = UNIT + (0.0, 2.7)  # ... where this one's folded copy is
    check_polygons_tile([below, top], [1.0, 1.0])  # fine in the plane
    with pytest.raises(AssertionError, match="overlap across the seam"):
        check_polygons_tile([below, top], [1.0, 1.0], height=3.5)


def test_wrong_area_clockwise_and_self_intersecting_polygons_fail():
    with pytest.raises(AssertionError, match="differs from its reported area"):
        check_polygons_tile([UNIT], [1.1])
    with pytest.raises(AssertionError, match="not counter-clockwise"):
        check_polygons_tile([UNIT[::-1]])
    bowtie = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 1.0], [1.0, 2.0]])
    with pytest.raises(AssertionError, match="not simple"):
        check_polygons_tile([bowtie])
    with pytest.raises(AssertionError, match="at least 3"):
        check_polygons_tile([UNIT[:2]])


@pytest.fixture(scope="module")
def geo():
    pts, H = lattice(5, 6, jitter=0.1, seed=3)
    return Geometry(pts, Boundary(height=H))


def fake(geo, **replace):
    """A stand-in with the attributes the checks read, some replaced."""
    attrs_ = {k: getattr(geo, k) for k in ("positions", "areas", "polygons", "ids", "boundary",
                                           "ghosts", "neighbours")}
    attrs_.update(replace)
    return SimpleNamespace(**attrs_)


def test_geometry_checks_pass_on_a_real_geometry(geo):
    check_tiling(geo)
    check_closed(geo)
    check_neighbours(geo.neighbours, positions=geo.positions, height=geo.boundary.height)


def test_tiling_fails_on_a_wrong_area(geo):
    areas = geo.areas.copy()
    areas[3] *= 1.01
    with pytest.raises(AssertionError, match="cell 3: polygon area .* differs"):
        check_tiling(fake(geo, areas=areas))
    areas[3] = np.nan
    with pytest.raises(AssertionError, match="cell 3 has area nan"):
        check_tiling(fake(geo, areas=areas))


def test_closed_fails_on_an_open_cell_and_a_wrong_area(geo):
    few = Geometry(np.array([[5.0, 50.0], [7.0, 50.0], [6.0, 52.0]]), Boundary(height=100.0))
    check_closed(few)
    no_ghosts = Ghosts(np.empty((0, 2)), np.empty(0, bool), few.ghosts.segments)
    with pytest.raises(AssertionError, match="cell 0: its Voronoi region is open"):
        check_closed(fake(few, ghosts=no_ghosts))
    areas = geo.areas.copy()
    areas[7] += 1e-4
    with pytest.raises(AssertionError, match="cell 7: area .* by definition"):
        check_closed(fake(geo, areas=areas))


def edit(nb, keep=None, **arrays):
    fields = {f: getattr(nb, f) for f in ("i", "j", "separation", "edge_length")}
    if keep is not None:
        fields = {f: v[keep] for f, v in fields.items()}
    fields.update(arrays)
    return Neighbours(**fields)


def test_neighbour_checks_fail_on_broken_lists(geo):
    nb = geo.neighbours
    keep = np.ones(len(nb.i), bool)
    keep[5] = False
    with pytest.raises(AssertionError, match="has no reverse"):
        check_neighbours(edit(nb, keep))
    twice = np.r_[np.arange(len(nb.i)), 5]
    with pytest.raises(AssertionError, match="listed twice"):
        check_neighbours(edit(nb, twice))
    length = nb.edge_length.copy()
    length[5] *= 1.5
    with pytest.raises(AssertionError, match="edge length"):
        check_neighbours(edit(nb, edge_length=length))
    sep = nb.separation.copy()
    sep[5] += 0.3
    with pytest.raises(AssertionError, match="is not r_i - r_j"):
        check_neighbours(edit(nb, separation=sep), positions=geo.positions,
                         height=geo.boundary.height)
    with pytest.raises(AssertionError, match="its own neighbour"):
        check_neighbours(Neighbours(i=np.array([2]), j=np.array([2]),
                                    separation=np.zeros((1, 2)), edge_length=np.ones(1)))


def small_tissue(n=5):
    t = Tissue(np.column_stack([np.arange(n) + 1.0, np.arange(n) * 0.5]))
    return t


def test_state_checks_pass_and_fail():
    t = small_tissue()
    check_finite(t)
    check_ids(t)
    check_in_strip(t, 10.0)
    t.velocity[2, 1] = np.nan
    with pytest.raises(AssertionError, match=r"'velocity' is not finite .* cell 2 \(row 2\)"):
        check_finite(t)
    t = small_tissue()
    t.ids[3] = 1
    with pytest.raises(AssertionError, match=r"cell id 1 is used by 2 rows \[1, 3\]"):
        check_ids(t)
    t = small_tissue()
    t["parent"][2] = 4
    with pytest.raises(AssertionError, match="cell 2 has parent 4"):
        check_ids(t)
    t = small_tissue()
    t.position[4, 1] = 10.0
    with pytest.raises(AssertionError, match=r"cell 4 has y = 10\.0, outside the strip"):
        check_in_strip(t, 10.0)
    t.position[4, 1] = -1e-300
    with pytest.raises(AssertionError, match="outside the strip"):
        check_in_strip(t, 10.0)


def test_momentum_check_passes_halving_and_fails_copying():
    before = np.array([[2.0, -1.0], [0.5, 0.5]])
    v = np.array([[1.0, -0.5], [0.25, 0.25], [1.0, -0.5], [0.25, 0.25]])
    check_momentum_kept(before, v, [0, 1], [2, 3])
    copied = np.vstack([before, before])  # both keep the mother's velocity: doubled
    with pytest.raises(AssertionError, match="does not keep momentum: mother row 0"):
        check_momentum_kept(before, copied, [0, 1], [2, 3])


EASY = ["rules.division_timer.initial_max=0.0", "rules.area_gate.R_d=1.0",
        "rules.shape_gate.R0=0.5", "initial.columns=5", "initial.rows=5", "output.path=''"]


class Kick(Rule):
    """Gives every daughter an extra push at birth: breaks momentum."""

    name = "kick"

    @hookimpl(trylast=True)  # after the division rule has shared the velocity
    def cellsheet_divided(self, tissue, daughters):
        tissue.velocity[daughters, 0] += 1.0


def test_division_momentum_check_in_a_simulation():
    scene = cellsheet.load_scene(ROOT / "examples" / "hexanematic.toml", EASY)
    watch = DivisionMomentumCheck()
    cellsheet.Simulation(scene, observers=[watch]).run(2)
    assert watch.divisions > 10
    sim = cellsheet.Simulation(scene, rules=[Kick()], observers=[DivisionMomentumCheck()])
    with pytest.raises(AssertionError, match="does not keep momentum"):
        sim.run(2)


def test_check_simulation_passes_and_fails():
    sim = simulation(reference_scene(4, 4))
    sim.run(3)
    check_simulation(sim)
    sim.tissue.position[0, 1] = sim.boundary.height
    with pytest.raises(AssertionError, match="outside the strip"):
        check_simulation(sim)


# -- check_rule -------------------------------------------------------------------------------
class Push(Rule):
    """A well-behaved drift, a gate and an observer in one rule."""

    name = "push"
    columns = {"pushes": ((), np.float64, 0.0)}

    @hookimpl
    def cellsheet_velocity_drift(self, tissue):
        out = np.zeros((len(tissue), 2))
        out[:, 0] = 1.0
        return out

    @hookimpl
    def cellsheet_division_gate(self, tissue):
        return np.hypot(*tissue.velocity.T) < 50.0

    @hookimpl
    def cellsheet_advance(self, tissue, dt):
        tissue["pushes"] += dt

    @hookimpl
    def cellsheet_observe(self, tissue):
        self.last = float(tissue.velocity[:, 0].mean())


def test_check_rule_passes_a_well_behaved_rule():
    check_rule(Push(), steps=3, examples=6)


def test_check_rule_passes_the_builtin_rules():
    from cellsheet_rules.forces import PairPotential
    from cellsheet_rules.motility import OUNoise

    check_rule(PairPotential(), steps=2, examples=3)  # replaces the scene's own
    check_rule(OUNoise(), steps=2, examples=3)


def broken(hook, body):
    """A rule whose ``hook`` (with arguments tissue[, dt]) runs ``body(tissue)``."""
    class Broken(Rule):
        name = f"broken_{hook}"

    if hook in ("cellsheet_advance",):
        def impl(self, tissue, dt):
            return body(tissue)
    else:
        def impl(self, tissue):
            return body(tissue)
    impl.__name__ = hook
    setattr(Broken, hook, hookimpl(impl))
    return Broken()


def nan_drift(t):
    out = np.zeros((len(t), 2))
    out[-1] = np.nan
    return out


def moves(t):
    t.position[:, 0] += 1.0
    return None


BROKEN = {
    "drift_shape": ("cellsheet_velocity_drift", lambda t: np.zeros((len(t), 3)),
                    r"rule 'broken_cellsheet_velocity_drift', cellsheet_velocity_drift "
                    r"returned shape \(\d+, 3\); expected \(\d+, 2\)"),
    "drift_nan": ("cellsheet_motility_drift", nan_drift,
                  r"cellsheet_motility_drift returned non-finite values"),
    "drift_moves": ("cellsheet_velocity_drift", moves,
                    r"cellsheet_velocity_drift changed the tissue \(column 'position'\)"),
    "gate_shape": ("cellsheet_division_gate", lambda t: np.ones(len(t) - 1, bool),
                   r"cellsheet_division_gate returned shape \(\d+,\); expected \(\d+,\)"),
    "gate_dtype": ("cellsheet_division_gate", lambda t: np.ones(len(t)),
                   r"cellsheet_division_gate returned dtype float64; expected a boolean"),
    "advance_nan": ("cellsheet_advance", lambda t: t.motility.__setitem__((0, 0), np.inf),
                    r"after rule 'broken_cellsheet_advance', cellsheet_advance: tissue column "
                    r"'motility' is not finite"),
    "observe_writes": ("cellsheet_observe", lambda t: t.velocity.__imul__(0.5),
                       r"cellsheet_observe changed the tissue \(column 'velocity'\)"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_check_rule_names_the_broken_hook(case):
    hook, body, message = BROKEN[case]
    with pytest.raises(AssertionError, match=message) as err:
        check_rule(broken(hook, body), steps=2, examples=2)
    assert re.search(r"(during|after) (step \d+|set-up)", str(err.value))


def test_check_rule_checks_momentum_unless_told_not_to():
    with pytest.raises(AssertionError, match="does not keep momentum"):
        check_rule(Kick(), steps=2, examples=2)
    check_rule(Kick(), steps=2, examples=2, momentum=False)


def test_check_rule_uses_the_given_strategies():
    seen = []

    class Count(Rule):
        name = "count"

        @hookimpl
        def cellsheet_setup(self, tissue):
            seen.append(len(tissue))

    check_rule(Count(), steps=1, examples=4, tissues=S.positions("sparse"),
               scenes=S.scenes(max_columns=3, max_rows=3))
    assert seen and max(seen) <= 9


# -- the example of docs/plugins.md, "Testing a rule" -----------------------------------------
# --- begin docs/plugins.md example ---
# test_crowding.py
import attrs
import numpy as np
from hypothesis import given, settings

import cellsheet
from cellsheet.testing import check_rule, check_tiling, positions


class Crowding(cellsheet.Rule):
    """Squeezed cells (area below A_ref) are pushed along +x, the more the smaller."""

    name = "crowding"
    needs = frozenset({"areas"})

    @attrs.frozen
    class Params:
        A_ref: float = cellsheet.param(7.1, unit="µm²", min=0.0, strict_min=True)
        push: float = cellsheet.param(2.0, unit="µm/hr²", min=0.0)

    @cellsheet.hookimpl
    def cellsheet_motility_drift(self, tissue, geometry):
        squeeze = np.clip(1.0 - geometry.areas / self.params.A_ref, 0.0, None)
        out = np.zeros((len(tissue), 2))
        out[:, 0] = self.params.push * squeeze
        return out


def test_crowding_keeps_the_hook_contract_and_the_invariants():
    check_rule(Crowding(), steps=3, examples=5)


@settings(max_examples=25, deadline=None)
@given(positions())
def test_crowding_pushes_only_squeezed_cells_and_only_forward(tissue):
    pts, height = tissue
    geometry = cellsheet.Geometry(pts, cellsheet.Boundary(height=height))
    check_tiling(geometry)
    drift = Crowding().cellsheet_motility_drift(cellsheet.Tissue(pts), geometry)
    assert drift.shape == (len(pts), 2) and np.isfinite(drift).all()
    assert np.all(drift[:, 0] >= 0.0) and np.all(drift[:, 1] == 0.0)
    assert np.all(drift[geometry.areas >= 7.1, 0] == 0.0)
# --- end docs/plugins.md example ---


def test_the_docs_example_is_this_code():
    here = Path(__file__).read_text(encoding="utf-8")
    code = here.split("# --- begin docs/plugins.md example ---\n")[1].split(
        "# --- end docs/plugins.md example ---")[0]
    docs = (ROOT / "docs" / "plugins.md").read_text(encoding="utf-8")
    section = docs.split("## Testing a rule")[1]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert block == code
