"""Per-triangle features of a scan configuration: F_point (6), F_scan (15), F_light (33).

All features come from the *nominal* simulation (nominal materials, no physics term, sensor on):
the network has to learn how reality departs from it.

**F_point** (6, paper eq. 1): the triangle's barycentre (x, y, z) and unit normal (nx, ny, nz), in
the part frame, mm.

**F_scan** (15, paper eq. 3): for each device d of (projector, left camera, right camera), in that
order: the distance from the barycentre to d's optical centre (mm), the cosine between the normal
and the direction to d, and that unit direction expressed in the scanner frame (3).

**F_light** (33), at the camera pixel where the barycentre projects (each camera's nominal model,
nearest pixel centre):
- 26 pattern intensities: the 13 fringe images of the left camera, then the right's (DN, PBR);
- 3 phases Φ123 (rad): decoded from the left images, from the right images, and the ground truth
  2π u / C of the barycentre's projector coordinate u;
- 4 flat-light intensities: PBR left, PBR right, HR left, HR right (DN). HR = every material with
  roughness 0.1 (the paper's "high reflection").
A camera that does not see the barycentre (its pixel's ray hits another triangle, further than
0.5 mm from it) still reports what its pixel records: that is what the scanner would see there.

The *per-point path* (:func:`light_features`) renders only those pixels. It gives exactly the
values of the *image path* (rendering whole images, then reading the pixels), because the renderer
is per-pixel and the sensor noise is keyed by (seed, camera, pattern, pixel): the test checks it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vpp.coverage.visibility import device_centres, visible
from vpp.simulation.config import ScanConfig
from vpp.simulation.decode import heterodyne_phase
from vpp.simulation.part import Part
from vpp.simulation.render import DEVICES, Scene, camera_signal, flat_signal, fringe_spec
from vpp.simulation.scanner import Scanner
from vpp.simulation.sensor import expose

POINT_NAMES = ["x", "y", "z", "nx", "ny", "nz"]
SCAN_NAMES = [f"{d}_{q}" for d in ("projector", "left", "right")
              for q in ("distance", "cos", "dir_x", "dir_y", "dir_z")]
LIGHT_NAMES = ([f"left_I{k:02d}" for k in range(13)] + [f"right_I{k:02d}" for k in range(13)]
               + ["phi123_left", "phi123_right", "phi123_true",
                  "flat_pbr_left", "flat_pbr_right", "flat_hr_left", "flat_hr_right"])
FEATURE_NAMES = POINT_NAMES + SCAN_NAMES + LIGHT_NAMES


@dataclass(frozen=True)
class Features:
    """Features of the theoretically visible triangles of one configuration.

    ``triangles`` (N,) their indices; ``values`` (N, 54) float64 in the order of
    :data:`FEATURE_NAMES`.
    """

    triangles: np.ndarray
    values: np.ndarray

    @property
    def names(self) -> list[str]:
        return FEATURE_NAMES


def point_features(part: Part, tri: np.ndarray) -> np.ndarray:
    """(N, 6) F_point of triangles ``tri``."""
    return np.concatenate([part.barycentres[tri], part.normals[tri]], axis=1)


def scan_features(part: Part, scanner: Scanner, config: ScanConfig, tri: np.ndarray) -> np.ndarray:
    """(N, 15) F_scan of triangles ``tri``."""
    p, n = part.barycentres[tri], part.normals[tri]
    out = []
    for c in device_centres(scanner, config).values():
        v = c[None] - p
        dist = np.linalg.norm(v, axis=1)
        u = v / dist[:, None]
        out += [dist[:, None], np.einsum("ij,ij->i", n, u)[:, None], config.directions_to_scanner(u)]
    return np.concatenate(out, axis=1)


def feature_pixels(part: Part, scanner: Scanner, config: ScanConfig, tri: np.ndarray, camera: str):
    """Full-resolution pixel centres (N, 2) where the barycentres project (clamped into the image),
    and their flat pixel ids (N,)."""
    cam = scanner.cameras[camera]
    uv, _ = cam.project(config.to_scanner(part.barycentres[tri]))
    uv = np.nan_to_num(uv, nan=0.0)
    j = np.clip(np.rint(uv[:, 0]), 0, cam.width - 1)
    i = np.clip(np.rint(uv[:, 1]), 0, cam.height - 1)
    return np.stack([j, i], axis=1), (i * cam.width + j).astype(np.int64)


def light_features(part: Part, scanner: Scanner, config: ScanConfig, tri: np.ndarray, seed: int = 0,
                   noise: bool = True) -> np.ndarray:
    """(N, 33) F_light of triangles ``tri`` by the per-point path (see the module docstring)."""
    return light_features_exposures(part, scanner, config, tri, [config.exposure_us], seed, noise)[0]


def light_features_exposures(part: Part, scanner: Scanner, config: ScanConfig, tri: np.ndarray, exposures_us,
                             seed: int = 0, noise: bool = True) -> list[np.ndarray]:
    """F_light of ``tri`` at each of ``exposures_us``, tracing the pose once.

    Light transport is linear in the exposure time, so the signals traced at the configured
    exposure are scaled to each exposure before the sensor (noise keyed as always): the result
    equals :func:`light_features` at that exposure up to float rounding."""
    spec = fringe_spec(scanner)
    sensor = scanner.sensor
    pbr = Scene.build(part, scanner, config, seed=seed)
    hr = Scene.build(part, scanner, config, seed=seed, hr=True)
    flat = spec.n_patterns      # the flat pattern's index in the stack
    factors = [float(e) / float(config.exposure_us) for e in exposures_us]
    out = [np.empty((len(tri), len(LIGHT_NAMES))) for _ in factors]
    col = {name: i for i, name in enumerate(LIGHT_NAMES)}
    for ci, camera in enumerate(DEVICES):
        uv, pix = feature_pixels(part, scanner, config, tri, camera)
        uniq, inverse = np.unique(pix, return_inverse=True)
        first = np.zeros(len(uniq), np.int64)
        first[inverse] = np.arange(len(pix))
        signal, hits = camera_signal(pbr, camera, uv[first], uniq)
        # The HR scene differs only in its materials: same camera rays and hits, and only its
        # flat image is a feature, so only that pattern is computed and exposed.
        signal_hr = flat_signal(hr, hits)[None]
        normals: dict = {}              # the exposures of one pose draw the same keyed normals
        normals_hr: dict = {}
        i0 = col[f"{camera}_I00"]
        for k, factor in enumerate(factors):
            sig = signal if factor == 1.0 else signal * factor
            images = expose(sig, sensor, uniq, seed, ci, noise, normals)
            out[k][:, i0:i0 + spec.n_patterns] = images[:-1, inverse].T
            out[k][:, col[f"phi123_{camera}"]] = heterodyne_phase(images, spec)[inverse]
            out[k][:, col[f"flat_pbr_{camera}"]] = images[-1, inverse]
            sig = signal_hr if factor == 1.0 else signal_hr * factor
            out[k][:, col[f"flat_hr_{camera}"]] = expose(sig, sensor, uniq, seed + 1000, ci, noise, normals_hr,
                                                         [flat])[0, inverse]
    u_true, _ = scanner.projector.project(config.to_scanner(part.barycentres[tri]))
    axis = 0 if scanner.projector.pattern_axis == "x" else 1
    phi_true = 2 * np.pi * u_true[:, axis] / spec.columns
    for o in out:
        o[:, col["phi123_true"]] = phi_true
    return out


def features(part: Part, scanner: Scanner, config: ScanConfig, seed: int = 0,
             mask: np.ndarray | None = None) -> Features:
    """All 54 features of the theoretically visible triangles (or of ``mask``)."""
    vis = visible(part, scanner, config) if mask is None else mask
    tri = np.flatnonzero(vis)
    values = np.concatenate([point_features(part, tri), scan_features(part, scanner, config, tri),
                             light_features(part, scanner, config, tri, seed)], axis=1)
    return Features(tri, values)


def features_exposures(part: Part, scanner: Scanner, config: ScanConfig, exposures_us, seed: int = 0,
                       mask: np.ndarray | None = None) -> list[Features]:
    """:func:`features` of one pose at each of ``exposures_us`` from one trace (the theoretically
    visible set does not depend on the exposure)."""
    tri, geo, lights = feature_blocks(part, scanner, config, exposures_us, seed, mask)
    return [Features(tri, np.concatenate([geo, light], axis=1)) for light in lights]


def feature_blocks(part: Part, scanner: Scanner, config: ScanConfig, exposures_us, seed: int = 0,
                   mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """:func:`features_exposures` in blocks: ``(triangles (N,), geometry (N, 21), [F_light (N, 33)
    per exposure])``; F_point and F_scan do not depend on the exposure, so the predictor bins them
    once instead of copying them into every exposure's rows."""
    vis = visible(part, scanner, config) if mask is None else mask
    tri = np.flatnonzero(vis)
    geo = np.concatenate([point_features(part, tri), scan_features(part, scanner, config, tri)], axis=1)
    return tri, geo, light_features_exposures(part, scanner, config, tri, exposures_us, seed)
