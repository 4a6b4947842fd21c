"""Theoretical visibility against closed forms, the numpy reference tracer and HPR."""

import json

import numpy as np
import pytest
import trimesh

from conftest import assert_close
from scenes import box_mesh, coincident_scanner, grid_plane, looking_down, make_part
from vpp.coverage.visibility import hpr_visible, visibility, visible
from vpp.errors import ConfigError
from vpp.simulation.config import ScanConfig
from vpp.simulation.raytrace import Tracer, intersect_reference
from vpp.simulation.scanner import Scanner


@pytest.mark.parametrize("standoff", [180.0, 219.0, 262.0])
def test_plane_visible_area_is_the_scaled_volume_section(standoff):
    """A plane facing the scanner: visible area = fov_scale² × section at that depth (±1 %)."""
    scanner = Scanner.preset()
    part = make_part([grid_plane(220.0, 0.5)])
    vis = visible(part, scanner, looking_down(standoff))
    v = scanner.measurement_volume
    ex, ey = v.extents(np.array([standoff]))[0]
    assert_close(part.areas[vis].sum(), ex * ey, rtol=0.01, what="visible area")


def test_plane_outside_the_range_is_invisible():
    part = make_part([grid_plane(220.0, 2.0)])
    assert not visible(part, Scanner.preset(), looking_down(280.0)).any()
    assert not visible(part, Scanner.preset(), looking_down(160.0)).any()


def test_box_on_a_plate_casts_the_closed_form_shadow():
    """One shadow-casting centre (cameras moved onto the projector): the occluded part of the plate is
    the box's top square projected onto the plate, side a · z_plate / z_top."""
    scanner = coincident_scanner()
    a, h, z_plate = 20.0, 30.0, 230.0
    plate = grid_plane(120.0, 0.4)
    part = make_part([plate, box_mesh([-a / 2, -a / 2, 0], [a / 2, a / 2, h])])
    vis = visibility(part, scanner, looking_down(z_plate))
    on_plate = part.face_ids == 1
    reachable = on_plate & vis.in_volume  # plate triangles in the volume (all face the scanner)
    occluded = part.areas[reachable & ~vis.visible].sum()
    side = a * z_plate / (z_plate - h)
    assert_close(occluded, side ** 2, rtol=0.02, what="shadow + footprint area")
    # and the box's top is visible, its sides not (they do not face a centre on the axis ... except
    # by n · d > 0 with the centre above: each side faces away from the axis, so it is visible only
    # where the centre lies outside the box's footprint, which it does not)
    top = (part.face_ids == 2) & (part.normals[:, 2] > 0.9)
    sides = (part.face_ids == 2) & (np.abs(part.normals[:, 2]) < 0.1)
    assert vis.visible[top].all() and not vis.visible[sides].any()


def test_stereo_needs_both_cameras_independent_either():
    scanner = Scanner.preset()
    plate = grid_plane(120.0, 1.0)
    part = make_part([plate, box_mesh([-10, -10, 0], [10, 10, 30])])
    cfg = looking_down(230.0)
    stereo = visible(part, scanner, cfg)
    indep = visible(part, scanner.with_mode("independent"), cfg)
    assert np.all(indep >= stereo) and indep.sum() > stereo.sum()
    vis = visibility(part, scanner, cfg)
    assert np.array_equal(stereo, vis.seen_by("projector") & vis.seen_by("left") & vis.seen_by("right"))
    assert np.array_equal(indep, vis.seen_by("projector") & (vis.seen_by("left") | vis.seen_by("right")))


def test_visibility_matches_a_numpy_reference_computation():
    """DESIGN's definition evaluated independently with the float64 reference tracer."""
    scanner = Scanner.preset()
    part = make_part([grid_plane(100.0, 4.0), box_mesh([-12, -8, 0], [12, 8, 25], subdivisions=2),
                      box_mesh([20, 10, 0], [30, 30, 40], subdivisions=1)])
    cfg = looking_down(235.0, x=5.0, y=-3.0)
    got = visible(part, scanner, cfg)
    p, n = part.barycentres, part.normals
    inside = scanner.measurement_volume.contains(cfg.to_scanner(p))
    ok = inside.copy()
    for dev in (scanner.projector, scanner.left, scanner.right):
        c = cfg.to_part(dev.centre[None])[0]
        seg = c - (p + 1e-4 * n)
        dist = np.linalg.norm(seg, axis=1)
        hits = intersect_reference(part.vertices, part.triangles, p + 1e-4 * n, seg / dist[:, None])
        ok &= (np.einsum("ij,ij->i", n, c - p) > 0) & (hits.t >= dist)
    assert got.sum() > 100 and (~got).sum() > 100
    assert np.array_equal(got, ok), np.flatnonzero(got != ok)[:10]
    # restricted to a subset of triangles: the same answer there, nothing elsewhere
    sub = np.random.default_rng(0).random(part.n_triangles) < 0.3
    assert np.array_equal(visible(part, scanner, cfg, mask=sub), ok & sub)


def test_convex_part_hpr_agrees_with_embree():
    scanner = Scanner.preset()
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=35.0)
    part = make_part([(np.asarray(sphere.vertices) + [0, 0, 0], np.asarray(sphere.faces))])
    cfg = looking_down(219.0 + 20.0)
    ray = visible(part, scanner, cfg)
    hpr = hpr_visible(part, scanner, cfg)
    assert ray.sum() > 0.2 * part.n_triangles
    assert (ray == hpr).mean() >= 0.98


def test_embree_agrees_with_numpy_reference_on_random_rays(rng):
    m = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    v = np.asarray(m.vertices) * [1.0, 0.7, 1.3] + rng.normal(scale=0.2, size=m.vertices.shape)
    f = np.asarray(m.faces)
    o = rng.normal(size=(3000, 3)) * 20
    d = rng.normal(size=(3000, 3)) * 8 - o  # aimed near the blob, about half hit
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    got = Tracer(v, f, threads=2).intersect(o, d)
    ref = intersect_reference(v, f, o, d)
    assert 500 < ref.hit.sum() < 2900
    agree = got.tri == ref.tri
    assert agree.mean() > 0.999
    assert_close(got.t[agree & ref.hit], ref.t[agree & ref.hit], atol=1e-3, what="hit distance")
    occ = Tracer(v, f).occluded(o, d, 15.0)
    assert np.array_equal(occ, ref.t <= 15.0) or (occ != (ref.t <= 15.0)).mean() < 1e-3


def test_threaded_tracing_equals_single_thread(rng):
    m = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    o = rng.normal(size=(200_000, 3)) * 5 + [0, 0, -30]
    d = np.tile([0.0, 0.0, 1.0], (len(o), 1))
    a = Tracer(m.vertices, m.faces, threads=1).intersect(o, d)
    b = Tracer(m.vertices, m.faces, threads=2).intersect(o, d)
    assert np.array_equal(a.tri, b.tri) and np.array_equal(a.t, b.t)


@pytest.mark.parametrize("matrix, words", [
    ([[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "not orthonormal"),
    ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]], "reflection"),
    ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], "last row"),
    ([[1, 0, 0], [0, 1, 0], [0, 0, 1]], "shape 4x4"),
])
def test_config_matrix_must_be_rigid(tmp_path, matrix, words):
    path = tmp_path / "config.json"
    path.write_text(json.dumps({"T_part_scanner": matrix, "exposure_us": 500}))
    with pytest.raises(ConfigError) as err:
        ScanConfig.load(path)
    assert str(path) in str(err.value) and words in str(err.value)


def test_config_refuses_unknown_keys_and_needs_a_pose(tmp_path):
    path = tmp_path / "config.json"
    path.write_text(json.dumps({"T_part_scanner": np.eye(4).tolist(), "exposure": 500}))
    with pytest.raises(ConfigError, match="'exposure_us': missing"):
        ScanConfig.load(path)
    path.write_text(json.dumps({"exposure_us": 500}))
    with pytest.raises(ConfigError, match="'T_part_scanner': missing"):
        ScanConfig.load(path)


def test_volume_and_body_culling_equal_testing_every_triangle_and_vertex():
    """Visibility tests only the barycentres of the grid cells the measurement volume reaches,
    and the body-collision check only the vertices of those the body box reaches: on a plate far
    larger than the volume, seen from tilted poses near and far, both give what moving every
    barycentre and vertex into the scanner frame gives."""
    from vpp.planning.candidates import BODY_MAX, BODY_MIN, body_collides
    from vpp.simulation.linalg import transform

    scanner = Scanner.preset()
    part = make_part([grid_plane(900.0, 6.0), box_mesh([-40, -30, 0], [40, 30, 60], subdivisions=3)])
    rng = np.random.default_rng(7)
    counts, hits = [], 0
    for k in range(12):
        near = k % 2 == 0                   # half of them over the box, some with the body in it
        cfg = looking_down(rng.uniform(20.0, 120.0) if near else rng.uniform(60.0, 320.0),
                           *rng.uniform(-60.0, 60.0, 2) if near else rng.uniform(-300.0, 300.0, 2))
        axis = rng.normal(size=3)
        angle = np.radians(rng.uniform(0.0, 40.0))
        K = np.cross(np.eye(3), axis / np.linalg.norm(axis))
        R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        T = cfg.T_part_scanner.copy()
        T[:3, :3] = R @ T[:3, :3]
        cfg = ScanConfig(T, 500.0)
        for scale in (None, 0.5):
            got = visibility(part, scanner, cfg, fov_scale=scale).in_volume
            ref = scanner.measurement_volume.contains(cfg.to_scanner(part.barycentres), scale=scale)
            assert np.array_equal(got, ref)
            counts.append(int(ref.sum()))
        sub = rng.random(part.n_triangles) < 0.5
        assert np.array_equal(visibility(part, scanner, cfg, mask=sub).in_volume,
                              scanner.measurement_volume.contains(cfg.to_scanner(part.barycentres)) & sub)
        v = transform(part.vertices, np.linalg.inv(T))
        inside = np.all((v >= BODY_MIN - 5.0) & (v <= BODY_MAX + 5.0), axis=1).any()
        assert body_collides(part, T, table_z=None) == bool(inside)
        hits += bool(inside)
    # the poses exercise both answers: volumes holding many triangles and none, bodies in the part and clear
    assert max(counts) > 500 and min(counts) == 0 and 0 < hits < 12
    # a 4 mm cube in a corner of the body box (margin included), and just beyond it
    cube = make_part([box_mesh([-2, -2, -2], [2, 2, 2])])
    for at, collides in (((BODY_MAX[0] + 3.0, BODY_MIN[1] - 3.0, BODY_MIN[2] - 3.0), True),
                         ((BODY_MAX[0] + 8.0, BODY_MIN[1] - 3.0, BODY_MIN[2] - 3.0), False)):
        T = np.eye(4)
        T[:3, 3] = -np.asarray(at)              # the cube's centre at ``at`` in the scanner frame
        assert body_collides(cube, T, table_z=None) == collides


def test_volume_planes_and_grid_cells_cull_exactly():
    """The measurement volume's six planes hold exactly the points ``contains`` holds (random
    points around it, at two scales); the grid cells of a point cloud not wholly outside a set
    of planes keep every point inside them, and drop most of the points outside."""
    from vpp.simulation.geometry import PointBlocks
    from vpp.simulation.linalg import transform, transform_planes

    vol = Scanner.preset().measurement_volume
    rng = np.random.default_rng(3)
    p = rng.uniform([-120, -120, vol.near - 40], [120, 120, vol.far + 40], (200_000, 3))
    for scale in (None, 0.6):
        n, d = vol.planes(scale)
        assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
        planes = np.all(p @ n.T <= d + 1e-9, axis=1)
        assert np.array_equal(planes, vol.contains(p, scale)) and 1000 < planes.sum() < len(p) - 1000
    # a surface-like cloud (a wavy sheet) in another frame, the volume's planes moved with it
    xy = rng.uniform(-400, 400, (300_000, 2))
    sheet = np.column_stack([xy, 15 * np.sin(xy[:, 0] / 40)])
    T = looking_down(200.0, x=60.0, y=-30.0).T_part_scanner
    blocks = PointBlocks(sheet)
    n, d = transform_planes(*vol.planes(), T)
    got = blocks.inside(n, d)
    exact = np.flatnonzero(vol.contains(transform(sheet, np.linalg.inv(T))))
    assert len(np.unique(got)) == len(got) and set(exact) <= set(got) and len(exact) > 1000
    assert len(got) < 3 * len(exact)            # the cells are tight enough to be worth it
    assert len(blocks.inside(n, d - 1e4)) == 0   # planes that hold nothing keep no cell
