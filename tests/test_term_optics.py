"""Optical physics terms: ambient light, defocus (projector and cameras), subsurface blur.

Each test compares with a closed form: the ambient DN of a Lambertian surface, the fringe
attenuation exp(−(ωσ)²/2) of a Gaussian pattern blur of the thin-lens / subsurface σ, and
scipy's Gaussian filter for the camera blur at uniform depth.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from scipy.special import erf

from scenes import grid_plane, looking_down, make_part, small_scanner
from conftest import assert_close
from vpp.errors import TermsError
from vpp.simulation.config import ScanConfig
from vpp.simulation.decode import wrapped_phase
from vpp.simulation.materials import Material, MaterialArrays, material, sample_brdf
from vpp.simulation.render import CameraHits, fringe_spec
from vpp.simulation.terms import TERMS, Term
from vpp.simulation.terms.ambient_light import AmbientLight, directional_albedo
from vpp.simulation.terms.defocus import Defocus, blur_depth_dependent
from vpp.simulation.terms.subsurface import Subsurface
from vpp.simulation.virtual import VirtualScanner

HEIGHT = 200.0  # plane depth below the scanner, mm (scanner z = projector depth)
EXPOSURE = 500.0
LAMBERT_ALBEDO = 0.55


@pytest.fixture(scope="module")
def plane():
    return make_part([grid_plane(400, 100)])


def _config(height=HEIGHT, ambient_lux=None):
    T = looking_down(height).T_part_scanner
    return ScanConfig(T, EXPOSURE, materials={1: "matte_white"}, ambient_lux=ambient_lux)


def _scan(part, terms, height=HEIGHT, ambient_lux=None):
    return VirtualScanner(small_scanner(), terms=terms, seed=0, noise=False).scan(part, _config(height, ambient_lux))


def _modulations(signal, spec):
    """(3, P) modulation of each frequency from the (K, P) signal before the sensor."""
    return np.stack([wrapped_phase(signal[sl], d)[1] for sl, d in zip(spec.slices, spec.shifts)])


def _omegas(spec):
    return np.array([2 * np.pi * f / spec.columns for f in spec.frequencies])


class _Lambertian(Term):
    """Test helper (not registered): every triangle becomes an exact Lambertian (F0 = 0)."""

    name = "_lambertian"

    def scene(self, scene, rng):
        m = Material("lambert", LAMBERT_ALBEDO, 0.0, 0.9, specular=0.0)
        return scene.replace(materials=MaterialArrays.from_materials([m], np.zeros(scene.part.n_triangles, int)))


# -- registration and parameters --------------------------------------------------------------

def test_registered_with_documented_tables():
    for cls in (AmbientLight, Defocus, Subsurface):
        assert TERMS[cls.name] is cls
        doc = __import__(cls.__module__, fromlist=["_"]).__doc__
        for key in cls.PARAMS:
            assert key in doc, (cls.name, key)


@pytest.mark.parametrize("cls, params", [
    (AmbientLight, {"luxx": 10}),
    (AmbientLight, {"lux": -1}),
    (AmbientLight, {"filter_transmission": 1.5}),
    (Defocus, {"aperture_mm": 1}),
    (Defocus, {"aperture_camera_mm": 51}),
    (Defocus, {"focus_projector_mm": float("nan")}),
    (Subsurface, {"mfp_mm": 2.5}),
    (Subsurface, {"mfp": 0.1}),
])
def test_bad_parameters_refused(cls, params):
    with pytest.raises(TermsError):
        cls(**params)


# -- ambient light ----------------------------------------------------------------------------

@pytest.mark.parametrize("lux_param, config_lux", [(3000.0, None), (0.0, 5000.0)])
def test_ambient_lambertian_closed_form(plane, lux_param, config_lux):
    amb = AmbientLight(lux=lux_param, projector_lux=12_000, filter_transmission=0.4)
    base = _scan(plane, [_Lambertian()], ambient_lux=config_lux)
    lit = _scan(plane, [_Lambertian(), amb], ambient_lux=config_lux)
    e = lux_param or config_lux
    sensor = small_scanner().sensor
    expected = 255 * (EXPOSURE / sensor.exposure_ref_us) * LAMBERT_ALBEDO * e * 0.4 / 12_000
    for cam in ("left", "right"):
        b, l = base.cameras[cam], lit.cameras[cam]
        assert b.hits.hit.all()
        diff = l.signal - b.signal  # every pattern, fringe and flat, rises by the same DN
        assert_close(diff, expected, rtol=1e-9, what=f"{cam} ambient DN")


def test_ambient_no_modulation_then_saturation(plane):
    spec = fringe_spec(small_scanner())
    base = _scan(plane, [])
    weak = _scan(plane, [AmbientLight(lux=4000, filter_transmission=1.0)])
    strong = _scan(plane, [AmbientLight(lux=30000, filter_transmission=1.0)])
    b, w, s = (x.cameras["left"] for x in (base, weak, strong))
    amb = w.signal[-1] - b.signal[-1]
    assert amb.min() > 25  # a real offset (≈ 255 · 0.5 · 0.74 · 0.4)
    # modulation is unchanged: exactly before the sensor, to the rounding after it
    assert_close(_modulations(w.signal, spec), _modulations(b.signal, spec), atol=1e-9, what="B signal")
    ok = b.decoded.valid & w.decoded.valid
    assert ok.mean() > 0.8
    assert_close(w.decoded.modulation[ok], b.decoded.modulation[ok], atol=1.0, what="decoded B")
    assert not w.decoded.saturated.any()
    # a strong ambient pushes the lit pixels into saturation, where nothing decodes
    lit = b.signal[-1] > 10
    assert s.decoded.saturated[lit].mean() > 0.9
    assert s.decoded.valid.mean() < 0.5 * b.decoded.valid.mean()


@pytest.mark.parametrize("name, roughness", [("matte_white", None), ("aluminium_milled", None),
                                             ("steel_ground", None), ("anodised_black", 0.1)])
def test_directional_albedo_matches_monte_carlo(name, roughness):
    m = material(name) if roughness is None else material(name).with_roughness(roughness)
    rng = np.random.default_rng(3)
    n_mc = 200_000
    for mu in (1.0, 0.6, 0.2):
        mats = MaterialArrays.from_materials([m], np.zeros(n_mc, int))
        n = np.tile([0.0, 0.0, 1.0], (n_mc, 1))
        wo = np.tile([np.sqrt(1 - mu * mu), 0.0, mu], (n_mc, 1))
        _, _, w = sample_brdf(mats, n, wo, rng)
        a = directional_albedo(mats.take(slice(0, 1)), np.array([mu]))[0]
        assert abs(a / w.mean() - 1) < 0.006, (name, mu, a, w.mean())


# -- projector defocus and subsurface: fringe attenuation ------------------------------------

#: Embree traces in float32: a hit's depth is off by ~1.4e-5 mm at 180 mm (render.py), so each
#: path's blur σ ∝ |z − focus| is off by ~4e-7 relative at 39 mm from the focus, which the
#: attenuation exp(−(ωσ)²/2) passes on times (ωσ)² (≤ 1.0 in these scenes). 1e-6 sat at that
#: floor (an embreex build rounded 2 of 89 376 pixels 1.00× past it); a wrong model is off by
#: (ωσ)² · Δσ/σ, 10⁻² and more.
ATTENUATION_RTOL = 4e-6


def _check_attenuation(scan, sigma_px, spec, rtol=ATTENUATION_RTOL):
    """Per frequency, modulation = Ib / 255 · flat · exp(−(ω σ)² / 2) at every lit pixel."""
    for cam in ("left", "right"):
        c = scan.cameras[cam]
        flat = c.signal[-1]
        lit = flat > 10
        assert lit.mean() > 0.7
        b = _modulations(c.signal, spec)[:, lit]
        att = np.exp(-0.5 * (_omegas(spec)[:, None] * sigma_px) ** 2)
        expected = spec.Ib / 255 * flat[lit][None, :] * att
        assert_close(b, expected, rtol=rtol, what=f"{cam} modulation")
        # the decoded modulation (rounded images; the finest frequency is the smallest) within 2 %
        ok = c.decoded.valid & lit
        ratio = c.decoded.modulation[ok] / (spec.Ib / 255 * flat[ok] * att[-1])
        assert abs(np.mean(ratio) - 1) < 0.02 and np.all(np.abs(ratio - 1) < 0.05)


def test_projector_defocus_closed_form(plane):
    scanner = small_scanner()
    spec = fringe_spec(scanner)
    aperture, focus = 15.0, 240.0
    scan = _scan(plane, [Defocus(aperture_projector_mm=aperture, focus_projector_mm=focus, aperture_camera_mm=0)])
    fx = scanner.projector.K[0, 0]
    sigma = aperture * abs(HEIGHT - focus) / focus * fx / HEIGHT / 4  # CoC c at the object, σ = c / 4
    assert 1.0 < sigma < 2.0
    _check_attenuation(scan, sigma, spec)
    # default focus: the middle of the measurement volume
    mid = scanner.measurement_volume.middle
    scan = _scan(plane, [Defocus(aperture_projector_mm=aperture, aperture_camera_mm=0)], height=180.0)
    _check_attenuation(scan, aperture * abs(180.0 - mid) / mid * fx / 180.0 / 4, spec)


def test_zero_aperture_is_identity(plane):
    base = _scan(plane, [])
    same = _scan(plane, [Defocus(aperture_camera_mm=0, aperture_projector_mm=0)])
    for cam in ("left", "right"):
        np.testing.assert_array_equal(same.cameras[cam].signal, base.cameras[cam].signal)
        np.testing.assert_array_equal(same.cameras[cam].images, base.cameras[cam].images)
    np.testing.assert_array_equal(same.points, base.points)


@pytest.mark.parametrize("mfp", [0.25, 0.6])
def test_subsurface_attenuation(plane, mfp):
    scanner = small_scanner()
    spec = fringe_spec(scanner)
    scan = _scan(plane, [Subsurface(mfp_mm=mfp)])
    _check_attenuation(scan, mfp * scanner.projector.K[0, 0] / HEIGHT, spec)


def test_subsurface_and_defocus_add_in_quadrature(plane):
    scanner = small_scanner()
    spec = fringe_spec(scanner)
    fx = scanner.projector.K[0, 0]
    scan = _scan(plane, [Subsurface(mfp_mm=0.3),
                         Defocus(aperture_projector_mm=10, focus_projector_mm=250, aperture_camera_mm=0)])
    s_sub = 0.3 * fx / HEIGHT
    s_def = 10 * 50 / 250 * fx / HEIGHT / 4
    _check_attenuation(scan, np.hypot(s_sub, s_def), spec)


def test_subsurface_zero_mfp_is_identity(plane):
    base = _scan(plane, [])
    same = _scan(plane, [Subsurface(mfp_mm=0)])
    np.testing.assert_array_equal(same.cameras["left"].signal, base.cameras["left"].signal)


# -- camera defocus -------------------------------------------------------------------------

def _hits_at_depth(scene, camera, depth):
    """Synthetic primary hits of every pixel of ``camera`` at camera depths ``depth`` (H, W)."""
    cam = scene.scanner.cameras[camera]
    uv, shape = cam.pixel_grid(1.0)
    o, d = cam.rays(uv)
    t = np.broadcast_to(depth, shape).ravel() / (d @ cam.axis)
    p_s = o + t[:, None] * d
    R, tr = scene.T_part_scanner[:3, :3], scene.T_part_scanner[:3, 3]
    point = p_s @ R.T + tr
    n = len(uv)
    pix = np.rint(uv[:, 1]).astype(np.int64) * cam.width + np.rint(uv[:, 0]).astype(np.int64)
    normal = np.tile([0.0, 0.0, 1.0], (n, 1))
    return CameraHits(camera, uv, pix, np.ones(n, bool), np.zeros(n, np.int64), point, normal,
                      normal.copy(), -(d @ R.T), t), shape


@pytest.fixture(scope="module")
def scene(plane):
    return VirtualScanner(small_scanner(), seed=0, noise=False).build_scene(plane, _config())


def test_camera_defocus_uniform_depth_is_gaussian(scene):
    cam = scene.scanner.cameras["left"]
    aperture, focus, z = 20.0, 219.0, 170.0
    term = Defocus(aperture_camera_mm=aperture, focus_camera_mm=focus, aperture_projector_mm=0)
    hits, (h, w) = _hits_at_depth(scene, "left", np.full((150, 240), z))
    img = np.zeros((2, h, w))
    img[0, :, w // 2:] = 100.0  # a vertical step edge
    img[1] = np.random.default_rng(0).random((h, w)) * 50
    out = term.image(scene, "left", img, (h, w), hits)
    sx = aperture * abs(z - focus) / focus * cam.K[0, 0] / z / 4
    sy = aperture * abs(z - focus) / focus * cam.K[1, 1] / z / 4
    assert 1.5 < sx < 4
    expected = np.stack([ndimage.gaussian_filter(i, (sy, sx), mode="nearest") for i in img])
    assert_close(out, expected, atol=1e-9, what="blurred images")
    # the edge profile is an erf of the predicted width
    x = np.arange(w) - (w // 2 - 0.5)
    assert_close(out[0, h // 2], 50 * (1 + erf(x / (np.sqrt(2) * sx))), atol=0.5, what="edge profile")  # sampled kernel vs erf
    # zero aperture: the images themselves
    assert Defocus(aperture_camera_mm=0).image(scene, "left", img, (h, w), hits) is img


def test_camera_defocus_depth_dependent(scene):
    cam = scene.scanner.cameras["left"]
    term = Defocus(aperture_camera_mm=8.0, focus_camera_mm=219.0, aperture_projector_mm=0)
    depth = np.full((150, 240), 170.0)
    depth[:, 120:] = 270.0
    hits, (h, w) = _hits_at_depth(scene, "left", depth)
    img = np.random.default_rng(1).random((1, h, w)) * 80
    out = term.image(scene, "left", img, (h, w), hits)
    for z, cols in ((170.0, slice(0, 120)), (270.0, slice(120, None))):
        s = 8.0 * abs(z - 219.0) / 219.0 * cam.K[0, 0] / z / 4
        ref = ndimage.gaussian_filter(img[0], (s * cam.K[1, 1] / cam.K[0, 0], s), mode="nearest")
        assert_close(out[0][:, cols], ref[:, cols], atol=1e-9, what=f"blur at z={z}")
    # a σ ramp: the ends are exact levels; in between, each pixel interpolates linearly between
    # the two bracketing levels, so a linear image (which every Gaussian leaves unchanged away
    # from the borders) stays exactly linear
    s = np.linspace(0.0, 3.0, w)[None, :].repeat(h, 0)
    mixed = blur_depth_dependent(img, s)
    hi = ndimage.gaussian_filter(img[0], 3.0, mode="nearest")
    ramp = np.broadcast_to(np.arange(h, dtype=float)[:, None], (h, w))[None]
    inner = (slice(20, -20), slice(None))
    assert_close(blur_depth_dependent(ramp, s)[0][inner], ramp[0][inner], atol=1e-9, what="linear image")
    assert_close(mixed[0][:, 0], img[0][:, 0], atol=1e-9, what="σ = 0 column")
    assert_close(mixed[0][:, -1], hi[:, -1], atol=1e-9, what="σ = 3 column")


def test_camera_defocus_through_scanner(plane):
    """Camera blur smooths the images of a scan but keeps their mean (energy)."""
    blurred = _scan(plane, [Defocus(aperture_camera_mm=25, aperture_projector_mm=0)], height=170.0)
    base170 = _scan(plane, [], height=170.0)
    b, c = base170.cameras["left"], blurred.cameras["left"]
    flat_b, flat_c = b.signal[-1].reshape(b.shape), c.signal[-1].reshape(c.shape)
    assert abs(flat_c.sum() / flat_b.sum() - 1) < 0.01
    # the projector's shadow edge (lit/unlit boundary) gets wider
    grad_b = np.abs(np.diff(flat_b, axis=1)).max()
    grad_c = np.abs(np.diff(flat_c, axis=1)).max()
    assert grad_c < 0.6 * grad_b
