"""The renderer, sensor, decoder and triangulation against closed forms on a plane."""

import numpy as np
import pytest

from conftest import assert_close
from scenes import grid_plane, looking_down, make_part, small_scanner
from vpp.simulation.config import ScanConfig
from vpp.simulation.materials import MaterialArrays
from vpp.simulation.patterns import pattern_values
from vpp.simulation.render import Scene, camera_signal, fringe_spec
from vpp.simulation.scanner import Scanner
from vpp.simulation.sensor import expose, keyed_normal
from vpp.simulation.virtual import VirtualScanner

STANDOFF = 219.0


def lambertian(n):
    """Pure Lambert, albedo 1: metallic 0, specular 0 (F0 = 0, so no Fresnel weighting)."""
    one = np.ones(n)
    return MaterialArrays(one, 0 * one, 0.9 * one, 0 * one)


def plane_scene(scanner, exposure_us=500.0, standoff=STANDOFF):
    part = make_part([grid_plane(400.0, 10.0)])
    cfg = looking_down(standoff, exposure_us=exposure_us)
    scene = Scene.build(part, scanner, cfg).replace(materials=lambertian(part.n_triangles))
    return part, cfg, scene


@pytest.mark.parametrize("camera", ["left", "right"])
def test_lambertian_plane_gives_the_sensor_formula(camera):
    """DN = 255 (t/t_ref) z_ref² cos_i / d² · value/255 for albedo 1 (π cancels with Lambert's 1/π)."""
    scanner = Scanner.preset()
    part, cfg, scene = plane_scene(scanner)
    cam = scanner.cameras[camera]
    uv, _ = cam.pixel_grid(0.05)
    signal, hits = camera_signal(scene, camera, uv, np.arange(len(uv)))
    assert hits.hit.all()
    x = scene.to_scanner(hits.point)                       # on the plane z = 219
    d = np.linalg.norm(x, axis=1)                            # projector at the origin
    cos_i = x[:, 2] / d
    full = 255.0 * (500.0 / 1000.0) * 219.0 ** 2 * cos_i / d ** 2
    proj_uv, _ = scanner.projector.project(x)
    inside = scanner.projector.in_image(proj_uv)
    values = pattern_values(proj_uv[:, 0], fringe_spec(scanner))
    expected = np.where(inside[None], full[None] * values / 255.0, 0.0)
    assert inside.mean() > 0.5
    assert_close(signal, expected, rtol=1e-9, atol=1e-9, what="signal DN")
    # the centre of the range facing the projector: 127.5 DN at half the reference exposure
    centre = np.argmin(np.linalg.norm(x[:, :2], axis=1))
    assert abs(signal[-1, centre] - 127.5 * cos_i[centre] ** 3 * 1.0) < 1.0


def test_sensor_noise_has_the_declared_variance(rng):
    sensor = Scanner.preset().sensor
    signal = np.full((1, 200_000), 100.0)
    out = expose(signal, sensor, np.arange(200_000), seed=3, camera=0)
    # Poisson (100/40 = 2.5 DN²) + read noise 0.25 DN² + rounding 1/12 DN²
    assert abs(out.var() - (2.5 + 0.25 + 1 / 12)) < 0.05
    assert abs(out.mean() - 100.0) < 0.02
    z = keyed_normal(np.arange(100_000, dtype=np.uint64), 5)
    assert abs(z.mean()) < 0.02 and abs(z.std() - 1) < 0.02
    again = expose(signal[:, :10], sensor, np.arange(10), seed=3, camera=0)
    assert np.array_equal(again, out[:, :10])  # keyed by pixel: a subset gets the same noise
    # the normals drawn once serve another exposure of the same pixels, with the same result
    normals: dict = {}
    first = expose(np.full((4, 1000), 50.0), sensor, np.arange(1000), seed=3, camera=1, normals=normals)
    assert len(normals) == 2
    brighter = expose(np.full((4, 1000), 150.0), sensor, np.arange(1000), seed=3, camera=1, normals=normals)
    assert np.array_equal(brighter, expose(np.full((4, 1000), 150.0), sensor, np.arange(1000), seed=3, camera=1))
    assert not np.array_equal(first, expose(np.full((4, 1000), 50.0), sensor, np.arange(1000), seed=4, camera=1))
    # some rows of a stack, exposed alone with their pattern indices: exactly those rows
    stack = rng.uniform(0.0, 300.0, (14, 500))
    whole = expose(stack, sensor, np.arange(500), seed=7, camera=1)
    for rows in ([13], [3], [12, 13], [0, 5, 13]):
        part = expose(stack[rows], sensor, np.arange(500), seed=7, camera=1, patterns=rows)
        assert np.array_equal(part, whole[rows]), rows
    assert not np.array_equal(expose(stack[[13]], sensor, np.arange(500), seed=7, camera=1), whole[[13]])
    with pytest.raises(ValueError, match="2 pattern indices for 1 rows"):
        expose(stack[[13]], sensor, np.arange(500), seed=7, camera=1, patterns=[12, 13])


def test_flat_signal_of_another_materials_scene_equals_its_own_trace():
    """The HR variant of a glossy scene, from the PBR scene's hits: its flat row, to the bit."""
    from vpp.simulation.render import flat_signal

    scanner = Scanner.preset()
    part = make_part([grid_plane(400.0, 10.0)])
    cfg = ScanConfig(looking_down(STANDOFF).T_part_scanner @ _tilt(12.0), 500.0)
    pbr = Scene.build(part, scanner, cfg, seed=2)
    hr = Scene.build(part, scanner, cfg, seed=2, hr=True)
    uv, _ = scanner.cameras["left"].pixel_grid(0.05)
    ids = np.arange(len(uv))
    signal, hits = camera_signal(pbr, "left", uv, ids)
    assert hits.reach is not None and len(hits.reach.idx) > 0.3 * len(uv)
    own, _ = camera_signal(hr, "left", uv, ids)
    flat = flat_signal(hr, hits)
    assert np.array_equal(flat, own[-1])
    assert np.abs(flat - signal[-1]).max() > 1.0          # other materials, another signal
    with pytest.raises(ValueError, match="physics terms"):
        flat_signal(hr.replace(terms=(object(),)), hits)


def _tilt(deg):
    """4x4 rotation about the scanner's x axis (a plane no longer seen head-on)."""
    a = np.radians(deg)
    T = np.eye(4)
    T[1:3, 1:3] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return T


def _scan_plane(scanner, material="matte_white", exposure=500.0, noise=False, scale=1.0):
    part = make_part([grid_plane(400.0, 5.0)])
    cfg = ScanConfig(looking_down(STANDOFF).T_part_scanner, exposure, {1: material})
    scan = VirtualScanner(scanner, seed=0, scale=scale, noise=noise).scan(part, cfg)
    return part, cfg, scan


def test_decoded_column_and_triangulation_on_a_noise_free_plane():
    """Preset scanner, exposure using the sensor's range, no random noise (8-bit rounding stays):
    columns within 0.05 projector px, points within 0.01 mm of the plane."""
    scanner = Scanner.preset()
    part, cfg, scan = _scan_plane(scanner, exposure=1000.0, scale=0.2)
    for camera, res in scan.cameras.items():
        ok = res.decoded.valid
        assert ok.mean() > 0.5
        x = scan.scene.to_scanner(res.hits.point[ok])
        true_col = scanner.projector.project(x)[0][:, 0]
        err = np.abs(res.decoded.column[ok] - true_col)
        assert err.max() < 0.05, f"{camera}: column error {err.max():.3f} px"
        assert np.abs(res.points[ok][:, 2] - STANDOFF).max() < 0.01
    assert len(scan.points) > 0.5 * scan.cameras["left"].decoded.valid.size
    assert np.abs(scan.points[:, 2] - STANDOFF).max() < 0.01


def test_triangulation_is_exact_on_unquantised_signals():
    """Decoding the sensor-free signal itself: the column plane meets the camera ray on the plane."""
    from vpp.simulation.decode import decode
    from vpp.simulation.triangulate import triangulate

    scanner = small_scanner()
    part, cfg, scan = _scan_plane(scanner)
    res = scan.cameras["left"]
    dec = decode(res.signal, fringe_spec(scanner), 10.0, saturation_dn=1e9)
    pts = triangulate(scanner.left, scanner.projector, res.uv, np.where(dec.valid, dec.column, np.nan))
    ok = dec.valid
    assert ok.mean() > 0.5
    assert_close(pts[ok], scan.scene.to_scanner(res.hits.point[ok]), atol=1e-6, what="point")


def test_saturation_appears_exactly_where_dn_clips():
    scanner = small_scanner()
    part, cfg, scan = _scan_plane(scanner, exposure=1500.0)
    res = scan.cameras["left"]
    fringe_max = res.signal[:-1].max(axis=0)
    clipped = np.rint(fringe_max) >= 255
    assert 0.05 < clipped.mean() < 0.95  # the test has both kinds of pixels
    assert np.array_equal(res.decoded.saturated, clipped)
    assert not res.decoded.valid[clipped].any()
    assert np.isnan(res.points[clipped]).all()


def test_glossy_metal_covers_less_than_matte():
    """Milled aluminium at a grazing tilt sends little light back: fewer points than matte white."""
    scanner = small_scanner()
    counts = {}
    for mat in ("matte_white", "aluminium_polished"):
        part = make_part([grid_plane(300.0, 5.0)])
        t = looking_down(STANDOFF).T_part_scanner.copy()
        c, s = np.cos(np.radians(35)), np.sin(np.radians(35))
        rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        t[:3, :3] = rot @ t[:3, :3]
        t[:3, 3] = rot @ t[:3, 3]
        scan = VirtualScanner(scanner, seed=0).scan(part, ScanConfig(t, 500.0, {1: mat}))
        counts[mat] = len(scan.points)
    assert counts["aluminium_polished"] < 0.2 * counts["matte_white"]


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_stereo_keeps_what_both_cameras_see_on_a_plane(scale):
    """On a plane both cameras decode, the right camera confirms nearly every left point."""
    scanner = small_scanner()
    part, cfg, scan = _scan_plane(scanner, scale=scale)
    left, right = scan.cameras["left"], scan.cameras["right"]
    ok = np.isfinite(left.points).all(axis=1)
    uv, _ = scanner.right.project(left.points[ok])
    seen = scanner.right.in_image(uv)
    # (the scanner reports only what lies in its measurement volume, which the cameras overreach)
    inside = scanner.measurement_volume.contains(left.points[ok])
    assert (seen & ~inside).any()
    assert len(scan.points) >= 0.97 * (seen & inside).sum()
    assert scanner.measurement_volume.contains(scan.points).all()
    assert np.abs(scan.points[:, 2] - STANDOFF).max() < 0.05


def test_exposures_of_one_trace_equal_separate_scans():
    """scan_exposures traces once and scales the signals: the same points as scanning each
    exposure on its own (DN rounding aside), noise included."""
    scanner = small_scanner()
    part = make_part([grid_plane(400.0, 5.0)])
    cfg = ScanConfig(looking_down(STANDOFF).T_part_scanner, 500.0, {1: "aluminium_milled"})
    vs = VirtualScanner(scanner, seed=2, scale=1.0)
    exposures = [500.0, 100.0, 200.0]
    many = vs.scan_exposures(part, cfg, exposures)
    counts = []
    for e, scan in zip(exposures, many):
        one = vs.scan(part, ScanConfig(cfg.T_part_scanner, e, {1: "aluminium_milled"}))
        assert abs(len(one.points) - len(scan.points)) <= max(2, 0.002 * len(one.points)), e
        counts.append(len(scan.points))
    assert len(set(counts)) == 3  # the exposures differ


def test_nothing_is_reported_beyond_the_measurement_range():
    """Two matte squares side by side, one 219 mm from the scanner, one 285 mm, beyond the
    preset's far end (274 mm): both cameras decode both, and the scanner reports none of the far
    one, as a Gocator reports nothing outside its range."""
    scanner = Scanner.preset()
    far = scanner.measurement_volume.far
    near_sq, far_sq = grid_plane(60.0, 5.0), grid_plane(60.0, 5.0, z=-(far + 11.0 - STANDOFF))
    part = make_part([(near_sq[0] - [35.0, 0.0, 0.0], near_sq[1]), (far_sq[0] + [35.0, 0.0, 0.0], far_sq[1])])
    cfg = ScanConfig(looking_down(STANDOFF).T_part_scanner, 500.0, {1: "matte_white", 2: "matte_white"})
    scan = VirtualScanner(scanner, seed=0, scale=0.2).scan(part, cfg)
    left = scan.cameras["left"].points
    decoded_far = (np.isfinite(left).all(axis=1) & (np.nan_to_num(left[:, 2]) > far)).sum()
    assert decoded_far > 200 and len(scan.points) > 200
    assert scan.points[:, 2].max() <= far and np.abs(scan.points[:, 2] - STANDOFF).max() < 0.5
