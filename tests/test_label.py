"""Labels (paper eq. 2) and ICP registration."""

import numpy as np
import pytest

from conftest import EXAMPLES, assert_close
from scenes import small_scanner
from vpp.coverage.label import covered_triangles, covered_triangles_sets, label_recording
from vpp.coverage.register import _rodrigues, icp
from vpp.errors import RecordingError
from vpp.simulation.config import ScanConfig
from vpp.simulation.geometry import MeshDistance, closest_point_on_triangles
from vpp.simulation.part import load_part
from vpp.simulation.recording import Recording
from vpp.simulation.virtual import VirtualScanner


@pytest.fixture(scope="module")
def stair():
    return load_part(EXAMPLES / "stair" / "part.step", edge_length=3.0)


def test_closest_point_on_triangle_matches_brute_force(rng):
    a, b, c = (rng.normal(size=(400, 3)) for _ in range(3))
    p = rng.normal(size=(400, 3)) * 2
    q = closest_point_on_triangles(p, a, b, c)
    # brute force: dense barycentric grid
    s = np.linspace(0, 1, 201)
    uu, vv = np.meshgrid(s, s)
    m = uu + vv <= 1
    uu, vv = uu[m], vv[m]
    for i in range(0, 400, 40):
        grid = a[i] + uu[:, None] * (b[i] - a[i]) + vv[:, None] * (c[i] - a[i])
        best = np.linalg.norm(grid - p[i], axis=1).min()
        got = np.linalg.norm(q[i] - p[i])
        assert got <= best + 1e-12 and best - got < 0.02


def test_closest_point_on_degenerate_triangles(rng):
    """Collinear corners, two equal corners, three equal corners: the nearest point of the
    triangle's edges (a dense sampling of them), never NaN; the same answers as before for the
    proper triangles beside them."""
    n = 300
    a, d = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    kind = np.arange(n) % 4
    b = np.where((kind == 1)[:, None], a, a + d)                      # 1: a = b
    c = np.where((kind == 0)[:, None], a + rng.uniform(-1, 2, (n, 1)) * d,   # 0: collinear
                 np.where((kind == 2)[:, None], a, rng.normal(size=(n, 3))))  # 2: c = a
    b = np.where((kind == 3)[:, None], a, b)
    c = np.where((kind == 3)[:, None], a, c)                          # 3: a = b = c
    p = rng.normal(size=(n, 3)) * 2
    with np.errstate(all="raise"):
        q = closest_point_on_triangles(p, a, b, c)
    assert np.isfinite(q).all()
    s = np.linspace(0, 1, 2001)[:, None]
    for i in range(n):
        edges = np.concatenate([a[i] + s * (b[i] - a[i]), b[i] + s * (c[i] - b[i]), c[i] + s * (a[i] - c[i])])
        best = np.linalg.norm(edges - p[i], axis=1).min()
        got = np.linalg.norm(q[i] - p[i])
        assert got <= best + 1e-12 and best - got < 2e-3 * np.linalg.norm(d[i]) + 1e-12, (kind[i], got, best)
    # a proper triangle's answer does not move when degenerate ones share the call
    good = rng.normal(size=(3, 50, 3))
    alone = closest_point_on_triangles(p[:50], *good)
    mixed = closest_point_on_triangles(np.concatenate([p[:50], p]), *(np.concatenate([g, x]) for g, x in zip(good, (a, b, c))))
    assert np.array_equal(alone, mixed[:50])


def test_covered_triangles_equal_brute_force(stair, rng):
    pts = stair.barycentres[rng.choice(stair.n_triangles, 300)] + rng.normal(scale=0.25, size=(300, 3))
    got = covered_triangles(stair, pts, 0.3)
    c = stair.corners
    want = np.zeros(stair.n_triangles, bool)
    for p in pts:
        q = closest_point_on_triangles(np.tile(p, (stair.n_triangles, 1)), c[:, 0], c[:, 1], c[:, 2])
        want |= np.linalg.norm(q - p, axis=1) <= 0.3
    assert want.sum() > 100
    assert np.array_equal(got, want)
    mask = rng.random(stair.n_triangles) < 0.5
    assert np.array_equal(covered_triangles(stair, pts, 0.3, mask=mask), want & mask)
    assert np.array_equal(covered_triangles(stair, pts, 0.3, chunk=37), want)   # chunked alike
    # several sets at once (the exposures of one pose): each as on its own, an empty one empty
    sets = covered_triangles_sets(stair, [pts[:120], np.zeros((0, 3)), pts], 0.3)
    assert np.array_equal(sets[2], want) and not sets[1].any()
    assert np.array_equal(sets[0], covered_triangles(stair, pts[:120], 0.3)) and 0 < sets[0].sum() < want.sum()


def test_nearest_triangle_equals_brute_force(stair, rng):
    """MeshDistance.nearest (the k nearest barycentres first, every triangle within reach only
    where those do not decide) against every triangle: points on the surface, off it by up to
    3 mm, beyond the radius; on the stair and on a mesh of one large and many small triangles
    (where the largest triangle's reach makes the k nearest undecided)."""
    import trimesh

    big = trimesh.creation.box((80, 60, 20))
    small = trimesh.creation.icosphere(3, radius=4.0)
    small.vertices += [0, 0, 16]
    mixed = trimesh.util.concatenate([big, small])
    for verts, tris in [(stair.vertices, stair.triangles), (mixed.vertices, mixed.faces)]:
        corners = np.asarray(verts, float)[np.asarray(tris)]
        centres = corners.mean(axis=1)
        pts = np.concatenate([centres[rng.choice(len(tris), 300)] + rng.normal(0, s_, (300, 3))
                              for s_ in (0.01, 0.5, 1.5, 4.0)])
        want = np.empty(len(pts))
        for i, p in enumerate(pts):
            q = closest_point_on_triangles(np.tile(p, (len(tris), 1)), corners[:, 0], corners[:, 1], corners[:, 2])
            want[i] = np.linalg.norm(q - p, axis=1).min()
        for radius in (2.0, 10.0):
            d, tri = MeshDistance(verts, tris).nearest(pts, radius)
            near = want <= radius
            assert near.sum() > 600 and (radius > 2 or (~near).sum() > 50)
            assert np.array_equal(np.isfinite(d), near) and np.all(tri[~near] == -1)
            assert np.allclose(d[near], want[near], rtol=0, atol=1e-12)
            q = closest_point_on_triangles(pts[near], *corners[tri[near]].transpose(1, 0, 2))
            assert np.allclose(np.linalg.norm(q - pts[near], axis=1), want[near], atol=1e-12)   # tri is that one


def test_icp_recovers_a_known_pose_error(stair, rng):
    pts = stair.barycentres[rng.choice(stair.n_triangles, 5000, replace=False)]
    R = _rodrigues(np.radians([0.3, -0.2, 0.4]))
    t = np.array([0.4, -0.3, 0.25])
    moved = pts @ R.T + t
    reg = icp(stair, moved)
    back = moved @ reg.T[:3, :3].T + reg.T[:3, 3]
    assert reg.converged
    assert_close(back, pts, atol=0.01, what="registered point")


def test_icp_recovers_an_error_only_a_few_faces_show(stair, rng):
    """98 % of the points on the treads (normal z), 2 % on the risers (normal x), moved 0.4 mm along
    x: only the risers show it. The fit rotated about the part's origin (lever arms of 100 mm,
    so the damping outweighed every translation) and trimmed pairs beyond 3 × the median residual
    (the risers', once the treads fitted): it left 0.36 mm. Centred, scaled, and never trimming a
    pair within ε_d, it recovers the shift."""
    n = stair.normals
    treads, risers = np.flatnonzero(n[:, 2] > 0.99), np.flatnonzero(np.abs(n[:, 0]) > 0.99)
    tri = np.concatenate([rng.choice(treads, 4900), rng.choice(risers, 100)])
    w = rng.dirichlet(np.ones(3), len(tri))                   # points inside the triangles
    pts = np.einsum("nk,nkj->nj", w, stair.vertices[stair.triangles[tri]])
    R = _rodrigues(np.radians([0.02, -0.03, 0.0]))
    moved = pts @ R.T + np.array([0.4, 0.0, 0.2])
    reg = icp(stair, moved)
    back = moved @ reg.T[:3, :3].T + reg.T[:3, 3]
    assert np.sqrt(np.mean(np.sum((back - pts) ** 2, axis=1))) < 0.02


def test_the_table_beside_a_wall_does_not_pull_the_fit():
    """A box on a table, scanned at its true pose: its top, a few points on its +y and +x walls,
    and the table beside the +y wall's foot. The table's points within ε_d of the wall's plane lie
    on one side of it only, and pulled the fit 0.05–0.07 mm along −y (each step bringing more of
    them within reach; on the twin's stair, up to 0.9 mm). With pairs kept only where the cloud's
    normal agrees with the triangle's, the fit stays put."""
    from scenes import faced_box

    part = faced_box(subdivisions=3)
    rng = np.random.default_rng(1)

    def on(n, x, y, z):
        return np.stack([rng.uniform(*v, n) if isinstance(v, tuple) else np.full(n, v) for v in (x, y, z)], 1)

    pts = np.concatenate([on(4000, (-29, 29), (-19, 19), 25.0), on(150, (-29, 29), 20.0, (1, 24)),
                          on(150, 30.0, (-19, 19), (1, 24)), on(6000, (-29, 29), (20.0, 50.0), 0.0)])
    pts += rng.normal(scale=0.01, size=pts.shape)
    before = icp(part, pts, normal_deg=None)
    now = icp(part, pts)
    assert before.T[1, 3] < -0.04                       # the slide this guards against
    assert np.abs(now.T[:3, 3]).max() < 0.01 and now.rotation_deg < 0.005


def test_a_recording_millimetres_off_its_nominal_pose_is_registered_coarse_to_fine(stair):
    """A recording whose config pose is 3 mm off (a hand–eye calibration error): the fine ICP
    (2 mm reach, pairs beyond 3× the median residual left out) leaves it off, since most points
    already lie on their planes; a recording made elsewhere is then registered coarse to fine and
    labelled as the recording at its true pose is."""
    from vpp.coverage.register import icp
    from vpp.simulation.geometry import MeshDistance
    from vpp.simulation.linalg import transform

    scanner = small_scanner()
    cfg = ScanConfig.load(EXAMPLES / "stair" / "config.json")
    scan = VirtualScanner(scanner, seed=0, scale=0.5).scan(stair, cfg).recording()
    _, want, _ = label_recording(stair, scanner, scan)
    md = MeshDistance(stair.vertices, stair.triangles)
    for shift in ([0.0, 3.0, 0.0], [0.0, 0.0, 3.0]):
        T = cfg.T_part_scanner.copy()
        T[:3, 3] += shift
        off = Recording(ScanConfig(T, cfg.exposure_us), scan.points, source="off")
        pts = off.points_in_part()
        fine = icp(stair, pts, distance=md)
        left = np.mean(md.nearest(transform(pts, fine.T), 0.3)[1] >= 0)
        _, got, reg = label_recording(stair, scanner, off)
        on = np.mean(md.nearest(transform(pts, reg.T), 0.3)[1] >= 0)
        assert left < 0.95 and on > 0.98, (shift, left, on)
        # the error across the shift undone (a slide along faces that show none stays unobservable)
        along = (transform(pts, reg.T) - cfg.to_part(scan.points)) @ (np.array(shift) / 3.0)
        assert (got == want).mean() > 0.99 and got.sum() >= 0.97 * want.sum(), shift
        assert abs(np.median((pts - cfg.to_part(scan.points)) @ (np.array(shift) / 3.0))) > 2.9
        assert abs(np.median(along)) < 0.5, (shift, np.median(along))


def test_label_a_simulated_recording(stair):
    scanner = small_scanner()
    cfg = ScanConfig.load(EXAMPLES / "stair" / "config.json")
    scan = VirtualScanner(scanner, seed=0).scan(stair, cfg)
    vis, cov, reg = label_recording(stair, scanner, scan.recording())
    # a recording at its true pose: the registration may slide it along the treads, which only the
    # chamfer's 21 points constrain (before the centred ICP it turned it by 0.42°, 0.27 mm rms)
    pts = cfg.to_part(scan.points)
    from vpp.simulation.linalg import transform

    moved = np.sqrt(np.mean(np.sum((transform(pts, reg.T) - pts) ** 2, axis=1)))
    assert moved < 0.2, moved
    at_pose = covered_triangles(stair, pts) & vis
    assert (at_pose ^ cov).sum() < 0.1 * at_pose.sum()
    assert cov.sum() > 0.2 * vis.sum() and not (cov & ~vis).any()
    far = Recording(cfg, scan.points + [300.0, 0, 0])
    with pytest.raises(RecordingError, match="do not overlap the part") as err:
        label_recording(stair, scanner, far)
    assert "metres" not in str(err.value)
    # the same points exported in metres: said so
    with pytest.raises(RecordingError, match=r"do not overlap the part.*exported in metres\?"):
        label_recording(stair, scanner, Recording(cfg, scan.points / 1000.0))
    # a part 25.4 times too small (a mesh in inches) under recordings in mm: said so
    from vpp.simulation.part import Part

    small = Part(stair.vertices / 25.4, stair.triangles, stair.face_ids, source="stair_in.stl")
    with pytest.raises(RecordingError, match=r"do not overlap the part.*the mesh in inches or metres\?"):
        label_recording(small, scanner, scan.recording())


def test_a_recording_of_a_few_points_is_labelled_not_refused(stair):
    """A glossy part the scanner acquired 9 points of, 4 on the part (the rest on the table): an
    outcome, not a recording of another part. Labelled at its config's pose; with 100 points, the
    same share off the part is refused."""
    scanner = small_scanner()
    cfg = ScanConfig.load(EXAMPLES / "stair" / "config.json")
    scan = VirtualScanner(scanner, seed=0).scan(stair, cfg)
    on = scan.points[:4]
    few = Recording(cfg, np.vstack([on, scan.points[4:9] + [0.0, 0.0, 40.0]]))
    vis, cov, reg = label_recording(stair, scanner, few)
    assert reg is None and 1 <= cov.sum() <= 4 and not (cov & ~vis).any()
    more = Recording(cfg, np.vstack([scan.points[:44], scan.points[44:100] + [0.0, 0.0, 40.0]]))
    with pytest.raises(RecordingError, match="do not overlap the part"):
        label_recording(stair, scanner, more)
