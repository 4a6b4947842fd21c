"""The virtual scanner: part + scan configuration → camera images → decoded columns → points.

:class:`VirtualScanner` composes the renderer (:mod:`vpp.simulation.render`), the physics terms
(:mod:`vpp.simulation.terms`), the sensor, the phase decoder and triangulation:

1. the terms' ``scene`` hooks build the scanned scene (true pose, true lenses, materials, extra
   geometry);
2. each camera's pixel grid (``scale`` = 1: every pixel; 0.25: every fourth) is traced in chunks;
   the direct term and the terms' paths give each pixel's signal under all 14 patterns at once;
3. image terms (camera defocus) act on whole images, then the sensor adds noise, rounds and clips;
4. each camera decodes its 13 fringe images (modulation and saturation decide where it can);
5. each decoded pixel is triangulated with the *nominal* scanner: camera ray ∩ column plane;
6. stereo mode keeps a left point only where the right camera's point at the pixel it projects to
   agrees within ``decoder.stereo_tolerance_mm``; independent mode keeps every camera's points.

Points come out of decoding, never of a visibility rule: a grazing or glossy surface is missed
because its modulation is too low or its images saturate, and inter-reflection shows up as wrong
phases, i.e. off-surface or inconsistent points, as on a real scanner.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from vpp.errors import ConfigError
from vpp.simulation.config import ScanConfig
from vpp.simulation.decode import Decoded, decode
from vpp.simulation.part import Part
from vpp.simulation.recording import Recording
from vpp.simulation.render import DEVICES, CameraHits, Scene, camera_signal, fringe_spec
from vpp.simulation.scanner import Scanner
from vpp.simulation.sensor import expose
from vpp.simulation.triangulate import stereo_fuse, triangulate

CHUNK_PIXELS = 1 << 17


@dataclass
class CameraResult:
    """One camera's share of a scan, on its (H', W') pixel grid (flattened row-major).

    ``signal``: (K, P) DN before the sensor; ``images``: (K, P) recorded DN; ``decoded``: the
    decoder's output; ``points``: (P, 3) nominal triangulation, scanner frame (NaN where nothing
    decoded); ``hits``: primary hits (the ground truth the simulation knows).
    """

    shape: tuple[int, int]
    uv: np.ndarray
    signal: np.ndarray
    images: np.ndarray
    decoded: Decoded
    points: np.ndarray
    hits: CameraHits


@dataclass
class Scan:
    """A simulated scan: the recording it yields and what the simulation knows besides."""

    config: ScanConfig
    scene: Scene
    points: np.ndarray
    intensity: np.ndarray
    cameras: dict[str, CameraResult] = field(default_factory=dict)

    def recording(self, meta: dict | None = None) -> Recording:
        images = {c: r.images.reshape((-1,) + r.shape).astype(np.uint8) for c, r in self.cameras.items()}
        return Recording(self.config, self.points, self.intensity, images, meta or {})


class VirtualScanner:
    """A structured-light scanner simulated by ray tracing.

    Args:
        scanner: the nominal (calibrated) scanner; the terms may render with a different true one.
        terms: physics terms in effect (none: the nominal simulation).
        seed: seeds every random draw (noise, Monte-Carlo paths, nuisance).
        scale: camera resolution factor (1: full resolution).
        noise: sensor noise on (always on in DESIGN's nominal simulation; off for closed-form tests).
    """

    def __init__(self, scanner: Scanner, terms=(), seed: int = 0, scale: float = 1.0, noise: bool = True):
        if not 0 < scale <= 1:
            raise ValueError(f"scale must be in (0, 1], got {scale}")
        self.scanner = scanner
        self.terms = tuple(terms)
        self.seed = int(seed)
        self.scale = float(scale)
        self.noise = noise

    def check(self, part: Part, config: ScanConfig) -> None:
        """Refuse configurations the scanner cannot scan: exposure out of range, part outside the
        measurement volume."""
        config.check_exposure(self.scanner.sensor.exposure_range_us)
        inside = self.scanner.measurement_volume.contains(config.to_scanner(part.barycentres), scale=1.0)
        if not inside.any():
            raise ConfigError(f"{config.source}: the pose puts the part outside the measurement volume "
                              f"({self.scanner.measurement_volume.near:g}–{self.scanner.measurement_volume.far:g} mm "
                              "along the scanner's +z)")

    def build_scene(self, part: Part, config: ScanConfig, hr: bool = False) -> Scene:
        scene = Scene.build(part, self.scanner, config, self.terms, self.seed, hr=hr)
        generator = self.term_generators()
        for term in self.terms:
            scene = term.scene(scene, generator(term))
        return scene

    def term_generators(self):
        """term → the random generator its scene hook draws from (one per scan, in term order)."""
        rng = np.random.default_rng([self.seed, 7])
        return lambda term: rng

    def render_camera(self, scene: Scene, camera: str) -> tuple[np.ndarray, np.ndarray, CameraHits, tuple]:
        """Signal (K, P) of one camera's grid, its sample positions and hits, and the grid shape."""
        cam = scene.scanner.cameras[camera]
        uv, shape = cam.pixel_grid(self.scale)
        pix = np.rint(uv[:, 1]).astype(np.int64) * cam.width + np.rint(uv[:, 0]).astype(np.int64)
        cam_index = DEVICES.index(camera)
        signal = hits = None
        for k, start in enumerate(range(0, len(uv), CHUNK_PIXELS)):
            sl = slice(start, start + CHUNK_PIXELS)
            rng = np.random.default_rng([self.seed, cam_index, k])
            sig, part_hits = camera_signal(scene, camera, uv[sl], pix[sl], rng)
            if signal is None:  # allocate once, fill chunk by chunk
                signal = np.empty((sig.shape[0], len(uv)))
                hits = _empty_hits(camera, uv, pix)
            signal[:, sl] = sig
            _fill_hits(hits, part_hits, sl)
        for term in scene.terms:
            img = term.image(scene, camera, signal.reshape((-1,) + shape), shape, hits)
            signal = img.reshape(signal.shape[0], -1)
        return signal, uv, hits, shape

    def scan(self, part: Part, config: ScanConfig) -> Scan:
        """Simulate one scan of ``part`` from ``config`` (see the module docstring)."""
        return self.scan_exposures(part, config, [config.exposure_us])[0]

    def scan_exposures(self, part: Part, config: ScanConfig, exposures_us) -> list[Scan]:
        """Scans of one pose at several exposures, tracing the scene once.

        Every signal term is linear in the exposure time (light transport, ambient light), so the
        signals of the configured exposure are scaled to each other exposure before the sensor;
        noise, clipping, decoding and triangulation then run per exposure.
        """
        self.check(part, config)
        for e in exposures_us:
            ScanConfig(config.T_part_scanner, float(e), source=config.source).check_exposure(
                self.scanner.sensor.exposure_range_us)
        scene = self.build_scene(part, config)
        spec = fringe_spec(self.scanner)
        sensor = self.scanner.sensor
        with ThreadPoolExecutor(2) as pool:
            rendered = dict(zip(DEVICES, pool.map(lambda c: self.render_camera(scene, c), DEVICES)))
        scans = []
        normals = {camera: {} for camera in DEVICES}  # the same noise numbers at every exposure
        for e in exposures_us:
            factor = float(e) / config.exposure_us

            def one_camera(camera: str) -> CameraResult:
                signal, uv, hits, shape = rendered[camera]
                sig = signal if factor == 1.0 else signal * factor
                images = expose(sig, sensor, hits.pixel_ids, self.seed, DEVICES.index(camera), self.noise,
                                normals[camera])
                dec = decode(images, spec, self.scanner.decoder.min_modulation_dn, sensor.max_dn)
                pts = triangulate(self.scanner.cameras[camera], self.scanner.projector, uv,
                                  np.where(dec.valid, dec.column, np.nan))
                return CameraResult(shape, uv, sig, images, dec, pts, hits)

            # The two cameras are independent; numpy and Embree release the GIL on large arrays,
            # so two threads keep both cores busy (results are seeded per camera, order-free).
            with ThreadPoolExecutor(2) as pool:
                results = dict(zip(DEVICES, pool.map(one_camera, DEVICES)))
            cfg_e = config if factor == 1.0 else ScanConfig(config.T_part_scanner, float(e), config.materials,
                                                          config.ambient_lux, config.source)
            scans.append(self._assemble(cfg_e, scene, results, spec))
        return scans

    def _assemble(self, config, scene, results, spec) -> Scan:
        left, right = results["left"], results["right"]
        flat = spec.n_patterns
        if self.scanner.stereo:
            points, rows = stereo_fuse(left.points, right.points, self.scanner.right, right.shape,
                                       self.scanner.decoder.stereo_tolerance_mm)
            intensity = left.images[flat, rows]
        else:
            pts, inten = [], []
            for r in (left, right):
                ok = np.isfinite(r.points).all(axis=1)
                pts.append(r.points[ok])
                inten.append(r.images[flat, ok])
            points, intensity = np.concatenate(pts), np.concatenate(inten)
        # the scanner outputs only what lies in its measurement volume (a Gocator's range and
        # field of view; with visibility's margin, ``fov_scale``): the stereo search and the
        # projector's fringes may triangulate beyond it, a real sensor does not report those
        inside = self.scanner.measurement_volume.contains(points)
        if not inside.all():
            points, intensity = points[inside], intensity[inside]
        return Scan(config, scene, points, intensity, results)


_HIT_FIELDS = ("hit", "tri", "point", "normal", "shading", "wo", "dist")


def _empty_hits(camera: str, uv: np.ndarray, pix: np.ndarray) -> CameraHits:
    n = len(uv)
    return CameraHits(camera, uv, pix, np.zeros(n, bool), np.full(n, -1, np.int64), np.empty((n, 3)),
                      np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n))


def _fill_hits(hits: CameraHits, part: CameraHits, sl: slice) -> None:
    for f in _HIT_FIELDS:
        getattr(hits, f)[sl] = getattr(part, f)
