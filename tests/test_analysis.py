"""Observables on configurations whose answers are known by hand (cellsheet.analysis)."""

from __future__ import annotations

import numpy as np
import pytest

from cellsheet import Boundary, Geometry, Simulation
from cellsheet.analysis import (PERIPHERAL_AREA, Snapshot, bin_index, border_speed,
                                defect_charge, ensemble_stats, frames_at, hexatic_order,
                                histogram_stats, is_peripheral, normalised_x, on_common_times,
                                polarity, polygon_areas, polygon_centroids, profiles,
                                time_series, vector_field)
from cellsheet.analysis.snapshot import load_snapshot, run_boundary
from cellsheet.errors import WindowError
from cellsheet.initial import hexagonal_sheet
from cellsheet.io import FrameWriter, open_run

from conftest import make_scene


def regular_polygon(k, radius=1.0, centre=(0.0, 0.0), phase=0.0):
    a = phase + 2 * np.pi * np.arange(k) / k
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def rectangle(length, width, angle_deg, centre=(0.0, 0.0)):
    half = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (length / 2, width / 2)
    a = np.deg2rad(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return half @ rot.T + centre


# -- |γ6| ------------------------------------------------------------------------------------
@pytest.mark.parametrize("phase", [0.0, 0.3, 1.1])
@pytest.mark.parametrize("centre", [(0.0, 0.0), (250.0, -3.0)])
def test_regular_hexagon_has_unit_hexatic_order(phase, centre):
    g = hexatic_order([regular_polygon(6, 2.5, centre, phase)])
    assert abs(g[0]) == pytest.approx(1.0, abs=1e-12)
    assert np.angle(g[0]) == pytest.approx(np.angle(np.exp(6j * phase)), abs=1e-9)


def test_square_has_zero_hexatic_order_and_ragged_forms_agree():
    polys = [regular_polygon(4, 1.0, (3.0, 1.0), 0.2), regular_polygon(6, 1.0),
             regular_polygon(7, 1.0, (5.0, 5.0))]
    g = hexatic_order(polys)
    assert abs(g[0]) == pytest.approx(0.0, abs=1e-12)
    assert abs(g[1]) == pytest.approx(1.0)
    assert 0.0 < abs(g[2]) < 1.0  # a heptagon is not sixfold


def test_centroid_and_area_of_polygons():
    poly = rectangle(4.0, 1.0, 30.0, centre=(10.0, -2.0))
    assert polygon_areas([poly])[0] == pytest.approx(4.0)
    np.testing.assert_allclose(polygon_centroids([poly])[0], (10.0, -2.0), atol=1e-12)


def test_hexatic_order_is_measured_from_the_centroid_not_the_particle():
    # an irregular hexagon: |γ6| with the default centroid differs from an off-centre origin
    poly = regular_polygon(6, 1.0) * (1.0, 1.3)
    g_c = abs(hexatic_order([poly])[0])
    g_off = abs(hexatic_order([poly], centroids=[[0.4, 0.0]])[0])
    assert g_c != pytest.approx(g_off)


# -- polarity --------------------------------------------------------------------------------
@pytest.mark.parametrize("phase", [0.0, 0.4])
def test_square_has_zero_polarity(phase):
    p = polarity([regular_polygon(4, 2.0, (7.0, 3.0), phase)])
    assert p.magnitude[0] == pytest.approx(0.0, abs=1e-12)
    assert p.lambda1[0] == pytest.approx(p.lambda2[0])


@pytest.mark.parametrize("angle", [0.0, 30.0, 60.0, 89.0, -45.0, -89.0])
def test_rectangle_polarity_along_its_long_axis(angle):
    L, W = 4.0, 1.0
    p = polarity([rectangle(L, W, angle, centre=(20.0, 5.0))])
    # four vertices at (±L/2, ±W/2): var along the axis = 4 (L/2)² / 3 (numpy.cov, ddof = 1)
    assert p.lambda1[0] == pytest.approx(L ** 2 / 3)
    assert p.lambda2[0] == pytest.approx(W ** 2 / 3)
    assert p.magnitude[0] == pytest.approx((L ** 2 - W ** 2) / 3)
    assert p.angle[0] == pytest.approx(angle, abs=1e-9)
    np.testing.assert_allclose(p.director[0], [np.cos(np.deg2rad(angle)),
                                               np.sin(np.deg2rad(angle))], atol=1e-12)
    cov = np.cov(rectangle(L, W, angle).T)  # the definition, straight from numpy
    assert p.magnitude[0] == pytest.approx(np.ptp(np.linalg.eigvalsh(cov)))


def test_polarity_angle_is_nematic():
    # the same rectangle pointing at 100° and at −80° is one director, angle −80°
    a = polarity([rectangle(3.0, 1.0, 100.0)]).angle[0]
    assert a == pytest.approx(-80.0)
    assert -90.0 <= a <= 90.0


# -- defects, peripheral -----------------------------------------------------------------------
def test_defect_charge_and_peripheral_split():
    np.testing.assert_array_equal(defect_charge([6, 5, 7, 4, 8]), [0, 1, -1, 2, -2])
    np.testing.assert_array_equal(is_peripheral([27.7, 27.8, 40.0, 5.0]),
                                  [False, True, True, False])
    assert PERIPHERAL_AREA == 27.8


def perfect_patch(columns=12, rows=10):
    pts, height = hexagonal_sheet(columns, rows, 7.1, 2.0, 0.0, np.random.default_rng(0))
    boundary = Boundary(height=height, x_min=0.0)
    return pts, Geometry(pts, boundary)


def test_perfect_hexagonal_patch_has_no_interior_defects_and_unit_hexatic_order():
    pts, geo = perfect_patch()
    snap = Snapshot(position=pts, velocity=np.zeros_like(pts), motility=np.zeros_like(pts),
                    geometry=geo)
    x = pts[:, 0]
    interior = (x > x.min() + 3.0) & (x < x.max() - 3.0)  # away from the wall and the front
    assert interior.sum() > 50
    assert (snap.charge[interior] == 0).all()
    np.testing.assert_allclose(snap.hexatic[interior], 1.0, atol=1e-9)
    np.testing.assert_allclose(snap.polarity.magnitude[interior], 0.0, atol=1e-9)
    np.testing.assert_allclose(snap.area[interior], 7.1, rtol=1e-9)
    assert (snap.charge[~interior] != 0).any()  # boundary rows are not sixfold
    prof = profiles(snap)
    assert prof.count.sum() == len(pts)
    # the interior bins (between the wall and front columns) hold no defects at all
    assert (prof.n_plus[2:-2] == 0).all() and (prof.n_minus[2:-2] == 0).all()
    np.testing.assert_allclose(prof.hexatic[2:-2], 1.0, atol=1e-9)


# -- binning ---------------------------------------------------------------------------------
def test_binning_puts_known_x_into_known_bins():
    x = np.array([10.0, 11.0, 15.0, 19.99, 20.0, 12.0, 18.0])  # range 10 .. 20
    xn = normalised_x(x)
    np.testing.assert_allclose(xn, [0.0, 0.1, 0.5, 0.999, 1.0, 0.2, 0.8])
    # 0.1 and 0.2 (and 0.8) are exact bin edges: up to round-off of the normalisation
    np.testing.assert_array_equal(bin_index([0.0, 0.05, 0.1, 0.55, 0.999, 1.0, 0.95]),
                                  [0, 0, 1, 5, 9, 9, 9])
    b = bin_index(xn)
    assert b[0] == 0 and b[2] == 5 and b[3] == 9 and b[4] == 9  # the front cell: last bin
    np.testing.assert_array_equal(bin_index(normalised_x([3.0, 3.0])), [0, 0])


def test_profiles_of_a_known_configuration():
    class Stub:  # the attributes profiles() reads
        position = np.column_stack([[0.0, 0.5, 9.5, 10.0, 5.2], np.zeros(5)])
        area = np.array([1.0, 3.0, 10.0, 20.0, 7.0])
        hexatic = np.array([1.0, 0.5, 0.2, 0.4, 0.9])
        charge = np.array([0, 1, -1, 2, 0])
        speed = np.array([1.0, 2.0, 3.0, 5.0, 4.0])
        motility = np.column_stack([[3.0, 0.0, 0.0, 0.0, 1.0], [4.0, 1.0, 0.0, 2.0, 0.0]])
        ghost_contact = np.array([True, False, False, True, False])  # the outermost cells

    p = profiles(Stub())
    np.testing.assert_array_equal(p.count, [2, 0, 0, 0, 0, 1, 0, 0, 0, 2])
    assert p.area[0] == 2.0 and p.area[5] == 7.0 and p.area[9] == 15.0
    assert np.isnan(p.area[1]) and np.isnan(p.p_plus[1])
    assert p.hexatic[0] == pytest.approx(0.75)
    np.testing.assert_array_equal(p.n_plus[[0, 9]], [1, 1])
    np.testing.assert_array_equal(p.n_minus[[0, 9]], [0, 1])
    assert p.p_plus[0] == 0.5 and p.p_minus[9] == 0.5 and p.p_plus[5] == 0.0
    assert p.speed[9] == 4.0
    # without the ghost-bordered cells: bin 0 keeps cell 1 (s = 1), bin 9 keeps cell 2 (s = -1)
    np.testing.assert_array_equal(p.inner_count[[0, 9]], [1, 1])
    assert p.inner_p_plus[0] == 1.0 and p.inner_p_minus[9] == 1.0 and p.inner_p_plus[9] == 0.0
    assert p.motility[0] == pytest.approx(3.0) and p.motility[9] == pytest.approx(1.0)
    np.testing.assert_allclose(p.x, np.arange(10) / 10 + 0.05)


# -- time series, border speed, fields -------------------------------------------------------
def test_border_speed_of_a_linear_border():
    t = np.linspace(0.0, 100.0, 101)
    xb = np.where(t < 10.0, 5.0 * t, 50.0 + 2.5 * (t - 10.0))  # fast start, then 2.5 µm/hr
    fit = border_speed(t, xb)
    assert fit.slope == pytest.approx(2.5)
    assert fit.intercept == pytest.approx(25.0)
    assert fit.n == 91
    assert border_speed(t, xb, t_min=0.0, t_max=10.0).slope == pytest.approx(5.0)
    # a run that ends before the fit window starts: one clear error, not a NaN slope
    with pytest.raises(WindowError, match=r"^border speed: run of 4 hr is shorter than the "
                                          r"fit window t ≥ 10 hr$"):
        border_speed(t[:5], xb[:5])
    with pytest.raises(WindowError, match="fit window t ≥ 100 hr holds 1 frame of this run, "
                                          "a line needs 2"):
        border_speed(t, xb, t_min=100.0)


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "small.h5"
    scene = make_scene(["euler_maruyama", "velocity_damping", "propulsion", "pair_potential",
                        "wall", "motility_decay", "ou_noise", "alignment", "front_bias"],
                       steps=30)
    writer = FrameWriter(path, 10)
    sim = Simulation(scene, observers=[writer])
    with sim:
        sim.run()
    return path, sim


def test_time_series_of_a_file(small_run):
    path, sim = small_run
    ts = time_series(path)
    np.testing.assert_array_equal(ts.step, [0, 10, 20, 30])
    np.testing.assert_allclose(ts.time, [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(ts.n_cells, [64] * 4)
    assert ts.border[-1] == sim.tissue.position[:, 0].max()
    v = sim.tissue.velocity
    assert ts.mean_speed[-1] == pytest.approx(np.hypot(v[:, 0], v[:, 1]).mean())
    assert ts.mean_speed[0] == 0.0


def test_frame_snapshot_matches_the_live_simulation(small_run):
    path, sim = small_run
    live = Snapshot.from_simulation(sim)
    with open_run(path) as run:
        snap = load_snapshot(run, -1)
        boundary = run_boundary(run)
        assert (boundary.height, boundary.alpha_radius) == (sim.boundary.height,
                                                            sim.boundary.alpha_radius)
        assert [t for t, _ in frames_at(run.times, [0.1, 0.3, 0.5])] == [0.1, 0.3]
        assert frames_at(run.times, [0.14])[0][1] == 1  # nearest stored frame
    # the rebuilt geometry reproduces the stored areas and neighbour counts
    np.testing.assert_array_equal(snap.geometry.areas, snap.area)
    np.testing.assert_array_equal(snap.geometry.coordination, snap.coordination)
    np.testing.assert_array_equal(snap.area, live.area)
    # the live run keeps its mesh from step to step, the snapshot triangulates afresh: where
    # points are cocircular the two may pick the other diagonal, which leaves a duplicate
    # polygon vertex that differs in the last bits (areas are unaffected)
    np.testing.assert_allclose(snap.hexatic, live.hexatic, rtol=0, atol=1e-12)
    np.testing.assert_allclose(snap.polarity.magnitude, live.polarity.magnitude, rtol=0,
                               atol=1e-12)
    np.testing.assert_array_equal(profiles(snap).area, profiles(live).area)
    np.testing.assert_allclose(snap.centroids, sim.geometry.centroids, atol=1e-9)
    f = vector_field(snap, "motility")
    np.testing.assert_array_equal(f.vector, sim.tissue.motility)
    np.testing.assert_allclose(f.magnitude, np.hypot(*sim.tissue.motility.T))


# -- ensemble statistics ---------------------------------------------------------------------
def test_ensemble_mean_and_spread_of_known_arrays():
    runs = [[1.0, 2.0, np.nan], [3.0, 2.0, 5.0], [5.0, 2.0, np.nan]]
    s = ensemble_stats(runs)
    np.testing.assert_allclose(s.mean, [3.0, 2.0, 5.0])
    np.testing.assert_allclose(s.std[:2], [2.0, 0.0])  # sample std of 1, 3, 5 is 2
    np.testing.assert_allclose(s.sem[:2], [2.0 / np.sqrt(3), 0.0])
    np.testing.assert_array_equal(s.n, [3, 3, 1])
    assert np.isnan(s.std[2]) and np.isnan(s.sem[2])  # one run: no spread
    one = ensemble_stats([[4.0, 1.0]])
    np.testing.assert_array_equal(one.mean, [4.0, 1.0])


def test_common_times_and_histograms():
    times, a = on_common_times([([0.0, 1.0, 2.0], [1, 2, 3]), ([0.0, 1.0], [5, 6])])
    np.testing.assert_array_equal(times, [0.0, 1.0, 2.0])
    assert np.isnan(a[1, 2]) and a[1, 1] == 6
    edges, h = histogram_stats([[0.5, 0.5, 1.5, 1.5], [0.5, 1.5, 1.5, 1.5]], [0, 1, 2])
    np.testing.assert_allclose(h.mean, [0.375, 0.625])
    np.testing.assert_allclose(h.std, [np.std([0.5, 0.25], ddof=1)] * 2)


def test_ghost_contact_marks_the_outermost_columns():
    """On a perfect hexagonal sheet only the first and last columns touch ghosts (rear and
    front); the interior columns do not."""
    from pathlib import Path

    import cellsheet

    scene = cellsheet.load_scene(Path(__file__).parent.parent / "examples" / "hexanematic.toml",
                                 ["initial.columns=10", "initial.rows=10", "initial.jitter=0",
                                  'output.path=""'])
    sim = cellsheet.Simulation(scene)
    x = sim.tissue.position[:, 0]
    touches = sim.geometry.ghost_contact
    outer = np.isclose(x, x.min()) | np.isclose(x, x.max())
    np.testing.assert_array_equal(touches, outer)
    assert touches.sum() == 20
