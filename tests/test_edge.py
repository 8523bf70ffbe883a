"""Distance to the nearest free edge and the profiles by it (cellsheet.analysis.edge), on
configurations whose answers are known: a disc, a strip with a straight front, a finger across
the seam, the periodic box (no free edge), and invariants of the distance itself."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cellsheet import Boundary, Geometry
from cellsheet.analysis import Snapshot
from cellsheet.analysis.edge import (BIN_WIDTH, NoFreeEdgeError, edge_distance, edge_profiles,
                                     free_edge_distance, nearest_free_edge, run_edge_profiles)
from cellsheet.boundary import PeriodicBox
from cellsheet.initial import hexagonal_sheet, hexagonal_width


def brute_force(points, segments, height, width=None):
    """min over the images of every segment (shifted by -3 to 3 periods: a segment that
    sticks out of the strip by up to two periods still has its nearest copy among them),
    pair by pair."""
    p = np.asarray(points, dtype=float)
    best = np.full(len(p), np.inf)
    shifts = range(-3, 4)
    for kx in (shifts if width else (0,)):
        for ky in shifts:
            a = segments[:, 0] + (kx * (width or 0.0), ky * height)
            ab = segments[:, 1] - segments[:, 0]
            ll = (ab * ab).sum(-1)
            t = np.where(ll > 0, ((p[:, None] - a) * ab).sum(-1) / np.where(ll > 0, ll, 1), 0)
            c = a + np.clip(t, 0, 1)[..., None] * ab
            best = np.minimum(best, np.hypot(*(p[:, None] - c).transpose(2, 0, 1)).min(1))
    return best


def snapshot(points, boundary):
    n = len(points)
    return Snapshot(position=points, velocity=np.zeros((n, 2)), motility=np.zeros((n, 2)),
                    geometry=Geometry(points, boundary))


# -- a disc: the circular free edge ---------------------------------------------------------
def disc(radius=30.0, spacing=2.5, centre=(0.0, 500.0)):
    """Concentric rings every ``spacing`` out to ``radius``, each with its points about
    ``spacing`` apart (rotated from ring to ring); returns points, radius of each, outer count."""
    pts, rs = [np.array([centre])], [np.zeros(1)]
    k_max = int(round(radius / spacing))
    for k in range(1, k_max + 1):
        r = k * spacing
        m = max(6, int(round(2 * np.pi * r / spacing)))
        a = 0.37 * k + 2 * np.pi * np.arange(m) / m
        pts.append(np.column_stack([centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)]))
        rs.append(np.full(m, r))
    return np.concatenate(pts), np.concatenate(rs), m


def test_the_distance_in_a_disc_is_the_radius_minus_r_within_the_polygon():
    R = 30.0
    pts, r, m = disc(R)
    b = Boundary(height=1000.0, x_min=-1000.0)  # far wall, a period far larger than the disc
    seg = b.free_edges(pts)
    # the free edge is the outer ring's polygon, each edge once, the tissue on its left
    assert len(seg) == m
    np.testing.assert_allclose(np.hypot(*(seg - (0.0, 500.0)).transpose(2, 0, 1)), R,
                               rtol=1e-12)
    d = seg[:, 1] - seg[:, 0]
    inward = (0.0, 500.0) - seg.mean(axis=1)
    assert (d[:, 0] * inward[:, 1] - d[:, 1] * inward[:, 0] > 0).all()  # centre on the left
    dist = edge_distance(pts, seg, b)
    sag = R * (1.0 - np.cos(np.pi / m))  # the polygon's edges lie within R cos(π/m) .. R
    assert (dist >= R * np.cos(np.pi / m) - r - 1e-9).all()
    assert (dist <= R - r + 1e-9).all()
    assert np.abs(dist - (R - r)).max() <= sag + 1e-9
    assert (dist[r == R] == 0.0).all()
    # a lone cell far from the disc is a free edge of length zero: its own distance is 0
    lone = np.concatenate([pts, [[0.0, 600.0]]])
    seg2 = b.free_edges(lone)
    assert len(seg2) == m + 1 and (seg2[-1, 0] == seg2[-1, 1]).all()
    np.testing.assert_array_equal(edge_distance(lone, seg2, b)[:-1], dist)
    assert edge_distance(lone, seg2, b)[-1] == 0.0


def test_profiles_bin_the_cells_of_a_disc_by_their_distance():
    pts, r, m = disc(20.0)
    b = Boundary(height=1000.0, x_min=-1000.0)
    snap = snapshot(pts, b)
    prof = edge_profiles(snap, bin_width=4.0)
    dist = free_edge_distance(snap).distance
    k = np.floor(dist / 4.0).astype(int)
    np.testing.assert_array_equal(prof.count, np.bincount(k))
    assert prof.count.sum() == len(pts) and len(prof.edges) == k.max() + 2
    np.testing.assert_allclose(prof.edges[:3], [0.0, 4.0, 8.0])
    np.testing.assert_allclose(prof.area, [snap.area[k == i].mean() for i in range(k.max() + 1)])
    np.testing.assert_allclose(prof.p_defect,
                               [(snap.charge[k == i] != 0).mean() for i in range(k.max() + 1)])
    # the outer ring is on the edge: it borders ghosts, so it is in no inner fraction
    assert prof.inner_count[0] < prof.count[0]
    assert edge_profiles(snap).edges[1] == BIN_WIDTH
    capped = edge_profiles(snap, bin_width=4.0, max_distance=8.0)
    np.testing.assert_array_equal(capped.count, prof.count[:2])


# -- the strip --------------------------------------------------------------------------------
def strip(columns=12, rows=10, jitter=0.0, seed=0):
    pts, H = hexagonal_sheet(columns, rows, 7.1, 1.0, 0.0, None)
    if jitter:  # the columns between the first and the last only: the front stays straight
        rng = np.random.default_rng(seed)
        inner = (pts[:, 0] > pts[:, 0].min() + 0.1) & (pts[:, 0] < pts[:, 0].max() - 0.1)
        pts[inner] += rng.normal(0.0, jitter, (inner.sum(), 2))
        pts[:, 1] = np.mod(pts[:, 1], H)
    return pts, H


@pytest.mark.parametrize("jitter", [0.0, 0.3])
def test_in_the_strip_the_distance_is_the_distance_to_the_straight_front(jitter):
    pts, H = strip(jitter=jitter)
    b = Boundary(height=H, x_min=0.0)
    x_front = pts[:, 0].max()
    seg = b.free_edges(pts)
    # the front column alone (not the rear side at the wall), each edge once around the period
    assert (seg[..., 0] == x_front).all()
    assert len(seg) == 10
    assert np.hypot(*(seg[:, 1] - seg[:, 0]).T).sum() == pytest.approx(H, rel=1e-12)
    assert (seg[:, 0, 1] >= 0).all() and (seg[:, 0, 1] < H).all()
    np.testing.assert_allclose(edge_distance(pts, seg, b), x_front - pts[:, 0], atol=1e-12)


def test_a_finger_across_the_seam_is_found_from_both_sides():
    pts, H = strip()
    x_front = pts[:, 0].max()
    d = np.sqrt(2.0 * 7.1 / np.sqrt(3.0))
    # three cells ahead of the front at y = -d, 0, d: a finger straddling the seam
    finger = np.column_stack([np.full(3, x_front + d * np.sqrt(3) / 2),
                              np.mod([-0.5 * d, 0.5 * d, 1.5 * d], H)])
    cells = np.concatenate([pts, finger])
    b = Boundary(height=H, x_min=0.0)
    near = free_edge_distance(snapshot(cells, b))
    seg = b.free_edges(cells)
    np.testing.assert_allclose(near.distance, brute_force(cells, seg, H), atol=1e-12)
    # the same sheet moved by half a period: the finger far from the seam, the same distances
    moved = cells + (0.0, H / 2)
    b.wrap(moved)
    np.testing.assert_allclose(free_edge_distance(snapshot(moved, b)).distance, near.distance,
                               atol=1e-9)
    # its mirror image y -> H - y: the same distances
    mirrored = cells * (1.0, -1.0) + (0.0, H)
    b.wrap(mirrored)
    np.testing.assert_allclose(free_edge_distance(snapshot(mirrored, b)).distance,
                               near.distance, atol=1e-9)
    # one edge of the finger crosses the seam; the cells whose nearest edge point is on an
    # image across the seam are nearer to it than to any edge on their own side
    assert ((seg[:, 0, 1] < H) & (seg[:, 1, 1] > H)).sum() == 1
    plain = np.full(len(cells), np.inf)
    for one in seg:
        plain = np.minimum(plain, brute_force(cells, one[None], 1e9))
    across = plain > near.distance + 1e-9
    assert across.sum() >= 5
    for i in np.flatnonzero(across):  # on the copy of its segment moved down by a period
        one = seg[near.segment[i]][None]
        assert brute_force(near.point[i:i + 1], one - (0.0, H), 1e9)[0] < 1e-9
        assert brute_force(near.point[i:i + 1], one, 1e9)[0] > 1.0


def test_a_segment_just_across_the_seam_is_nearer_than_its_own_copy():
    b = Boundary(height=50.0)
    seg = np.array([[[10.0, 0.2], [10.0, 0.8]]])
    assert edge_distance([[10.0, 49.7]], seg, b)[0] == pytest.approx(0.5)
    near = nearest_free_edge([[10.0, 49.7]], seg, b)
    np.testing.assert_allclose(near.point[0], [10.0, 50.2])  # the image nearest the cell
    # a point given outside the strip: the nearest point is beside it, as given
    np.testing.assert_allclose(nearest_free_edge([[10.0, -0.3]], seg, b).point[0], [10.0, 0.2])
    seg_across = np.array([[[5.0, 49.0], [5.0, 51.0]]])  # second end past the seam
    np.testing.assert_allclose(edge_distance([[6.0, 0.5], [6.0, 48.0], [6.0, 25.0]],
                                             seg_across, b),
                               [1.0, np.hypot(1.0, 1.0), np.hypot(1.0, 24.0)])


def test_alignment_of_the_director_with_the_direction_to_the_edge():
    from cellsheet.analysis.edge import alignment

    b = Boundary(height=100.0)
    seg = np.array([[[10.0, 0.0], [10.0, 100.0]]])  # a straight front at x = 10
    pts = np.array([[4.0, 20.0], [4.0, 40.0], [4.0, 60.0], [10.0, 80.0]])
    near = nearest_free_edge(pts, seg, b)
    a = np.deg2rad([0.0, 90.0, 45.0, 0.0])
    director = np.column_stack([np.cos(a), np.sin(a)])
    got = alignment(director, pts, near)
    np.testing.assert_allclose(got[:3], [1.0, -1.0, 0.0], atol=1e-12)
    assert np.isnan(got[3])  # on the edge: no direction


# -- no free edge -------------------------------------------------------------------------
def test_the_periodic_box_has_no_free_edge_and_says_so():
    pts, H = hexagonal_sheet(8, 8, 7.1, 0.0, 0.05, np.random.default_rng(1))
    box = PeriodicBox(height=H, width=hexagonal_width(8, 7.1))
    assert box.free_edges(pts).shape == (0, 2, 2)
    snap = snapshot(pts, box)
    with pytest.raises(NoFreeEdgeError, match="no free edge at step 0 .*periodic_box"):
        edge_profiles(snap)
    with pytest.raises(NoFreeEdgeError, match="no free edge"):
        edge_distance(pts, np.empty((0, 2, 2)), box)


def test_a_boundary_without_periodic_images_is_not_periodic():
    class Plane:  # a free boundary all around: no wrap, no images
        kind = "plane"

    seg = np.array([[[0.0, 0.0], [10.0, 0.0]], [[10.0, 0.0], [10.0, 10.0]]])
    pts = np.array([[5.0, 3.0], [-4.0, -3.0], [13.0, 14.0], [5.0, 1e6]])
    np.testing.assert_allclose(edge_distance(pts, seg, Plane()), [3.0, 5.0, 5.0, 1e6 - 10.0])


def test_distances_in_the_periodic_box_take_both_periods():
    rng = np.random.default_rng(3)
    box = PeriodicBox(height=40.0, width=30.0, x_min=5.0)
    seg = rng.uniform(0, 1, (6, 2, 2)) * (30, 40) + (5, 0)
    seg[:, 1] = seg[:, 0] + rng.normal(0, 3, (6, 2))
    pts = rng.uniform(0, 1, (200, 2)) * (30, 40) + (5, 0)
    np.testing.assert_allclose(edge_distance(pts, seg, box),
                               brute_force(pts - (5, 0), seg - (5, 0), 40.0, 30.0), atol=1e-12)


# -- invariants -----------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), height=st.floats(20.0, 200.0),
       shift=st.floats(-500.0, 500.0), k=st.integers(1, 150))  # up to ~15 blocks of copies
def test_distance_invariants(seed, height, shift, k):
    rng = np.random.default_rng(seed)
    b = Boundary(height=height)
    a = rng.uniform(0, 1, (k, 2)) * (60.0, height)
    seg = np.stack([a, a + rng.normal(0.0, 6.0, (k, 2))], axis=1)
    pts = rng.uniform(0, 1, (60, 2)) * (60.0, height)
    d = edge_distance(pts, seg, b)
    assert (d >= 0).all()
    np.testing.assert_allclose(d, brute_force(pts, seg, height), atol=1e-9)
    # a point on a segment is at distance 0
    t = rng.uniform(0, 1, k)[:, None]
    on = seg[:, 0] + t * (seg[:, 1] - seg[:, 0])
    assert np.abs(edge_distance(on, seg, b)).max() <= 1e-9
    # translation along the periodic axis (of the segments too, points wrapped)
    moved = pts + (0.0, shift)
    b.wrap(moved)
    np.testing.assert_allclose(edge_distance(moved, seg + (0.0, shift), b), d, atol=1e-9)
    # mirror images: y -> -y and x -> -x
    np.testing.assert_allclose(edge_distance(pts * (1, -1), seg * (1, -1), b), d, atol=1e-9)
    np.testing.assert_allclose(edge_distance(pts * (-1, 1), seg * (-1, 1), b), d, atol=1e-9)


# -- a run ----------------------------------------------------------------------------------
def test_run_profiles_pool_the_cells_of_every_frame(small_run_file):
    from cellsheet.io import open_run
    from cellsheet.analysis.snapshot import load_snapshot

    pooled = run_edge_profiles(small_run_file, bin_width=3.0)
    with open_run(small_run_file) as run:
        snaps = [load_snapshot(run, k) for k in range(len(run))]
    per = [edge_profiles(s, bin_width=3.0) for s in snaps]
    n = max(len(p.count) for p in per)
    count = sum(np.pad(p.count, (0, n - len(p.count))) for p in per)
    np.testing.assert_array_equal(pooled.count, count)
    speed = sum(np.pad(np.nan_to_num(p.speed * p.count), (0, n - len(p.count))) for p in per)
    np.testing.assert_allclose(pooled.speed[count > 0], (speed / count)[count > 0])
    assert pooled.frames == len(snaps) and pooled.times == (snaps[0].time, snaps[-1].time)
    late = run_edge_profiles(small_run_file, bin_width=3.0, t_min=snaps[-1].time)
    np.testing.assert_array_equal(late.count, per[-1].count)
    two = run_edge_profiles(small_run_file, bin_width=3.0, max_frames=2)
    assert two.frames == 2 and two.times == (snaps[0].time, snaps[-1].time)


@pytest.fixture(scope="module")
def small_run_file(tmp_path_factory):
    from cellsheet import Simulation
    from cellsheet.io import FrameWriter

    from conftest import make_scene

    path = tmp_path_factory.mktemp("edge") / "run.h5"
    scene = make_scene(["euler_maruyama", "velocity_damping", "propulsion", "pair_potential",
                        "wall", "motility_decay", "ou_noise", "front_bias"], steps=20)
    with Simulation(scene, observers=[FrameWriter(path, 10)]) as sim:
        sim.run()
    return path


def test_a_box_run_has_no_edge_profiles_and_says_so(tmp_path):
    from cellsheet import Simulation
    from cellsheet.io import FrameWriter

    from conftest import make_scene

    path = tmp_path / "box.h5"
    scene = make_scene({"euler_maruyama": {}, "velocity_damping": {}, "propulsion": {},
                        "pair_potential": {}, "motility_decay": {}, "ou_noise": {}},
                       columns=6, rows=6, steps=10, boundary={"kind": "periodic_box"})
    with Simulation(scene, observers=[FrameWriter(path, 10)]) as sim:
        sim.run()
    with pytest.raises(NoFreeEdgeError, match=r"box\.h5: no free edge in any of the 2 frames"
                                              r".*periodic_box boundary"):
        run_edge_profiles(path)


def test_frames_without_a_free_edge_are_left_out_of_the_pool(small_run_file, monkeypatch):
    """A wound that has closed: its later frames have no free edge. They are left out of the
    run's pool and of the figure's spans, and the frames that have one are pooled as alone."""
    import cellsheet.analysis.edge as edge
    from cellsheet.figures import edge_profile_data

    first = run_edge_profiles(small_run_file, bin_width=3.0, frames=[0])
    real = edge.free_edge_distance

    def closed_after_step_0(snap):
        if snap.step > 0:
            raise NoFreeEdgeError(f"no free edge at step {snap.step}")
        return real(snap)

    monkeypatch.setattr(edge, "free_edge_distance", closed_after_step_0)
    pooled = run_edge_profiles(small_run_file, bin_width=3.0)
    assert pooled.frames == 1 and pooled.times == first.times
    np.testing.assert_array_equal(pooled.count, first.count)
    spans = edge_profile_data([small_run_file], windows=3, bin_width=3.0)
    assert [t for t, _ in spans] == [first.times]  # the later spans are left out
    with pytest.raises(NoFreeEdgeError, match="no free edge in any of the 2 frames"):
        run_edge_profiles(small_run_file, frames=[1, 2])


@pytest.mark.figures
def test_the_edge_figure_of_a_run(small_run_file, tmp_path):
    from PIL import Image

    from cellsheet.figures import edge_figure, edge_profile_data

    data = edge_profile_data([small_run_file], windows=2)
    assert len(data) == 2 and data[0][0][0] == 0.0 and data[1][0][1] == pytest.approx(0.2)
    png = edge_figure(small_run_file, tmp_path / "edge.png", windows=2)
    with Image.open(png) as im:
        assert im.size[0] > 1000 and np.asarray(im.convert("RGB")).std() > 5
