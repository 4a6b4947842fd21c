"""The structured-light scanner: two cameras, a projector, a measurement volume, a sensor.

Frames and axis signs (written down once, used everywhere):

- **Scanner frame**: origin at the projector's optical centre, +z towards the part (the viewing
  direction), +x from the left camera to the right one, +y = z × x (down, as in OpenCV).
- **Device frame** (each camera and the projector): OpenCV pinhole, x right, y down, z forward.
  ``T_scanner_camera`` maps device coordinates to scanner coordinates.
- **Pixels**: OpenCV convention, the centre of pixel (column j, row i) is at (u, v) = (j, i); the
  image spans u in [-0.5, width - 0.5].

Projection (paper eq. 4, OpenCV model): a point X_c = (x, y, z) in the device frame has normalised
coordinates (x/z, y/z), distorted by ``dist = (k1, k2, p1, p2, k3)``

    r² = x'² + y'²,   ρ = 1 + k1 r² + k2 r⁴ + k3 r⁶
    x'' = x' ρ + 2 p1 x' y' + p2 (r² + 2 x'²)
    y'' = y' ρ + p1 (r² + 2 y'²) + 2 p2 x' y'

and lands at (u, v, 1) = K (x'', y'', 1). Back-projection inverts the distortion by Newton's
method on the 2x2 Jacobian above.

The file format (``scanner.json``) is DESIGN.md's, exactly; :meth:`Scanner.load` refuses unknown
keys and names missing ones. The Gocator 3210-like preset ships beside this module
(``data/gocator3210.json``) and is what :meth:`Scanner.preset` returns.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vpp.errors import ScannerError
from vpp.simulation.linalg import rotate, transform
from vpp.simulation.jsonio import Reader, load_json, readonly, rigid

PRESET_NAME = "gocator3210.json"
MODES = ("stereo", "independent")


@dataclass(frozen=True, eq=False)
class PinholeDevice:
    """A pinhole camera or projector with OpenCV distortion.

    Attributes:
        width, height: image size in pixels.
        K: (3, 3) intrinsic matrix (fx, fy in pixels; principal point cx, cy; skew K[0, 1]).
        dist: (5,) OpenCV distortion (k1, k2, p1, p2, k3), unitless.
        T_scanner_device: (4, 4) rigid transform from device to scanner coordinates.
    """

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    T_scanner_device: np.ndarray

    @cached_property
    def T_device_scanner(self) -> np.ndarray:
        """(4, 4) inverse of ``T_scanner_device``."""
        t = np.eye(4)
        r = self.T_scanner_device[:3, :3]
        t[:3, :3] = r.T
        t[:3, 3] = -r.T @ self.T_scanner_device[:3, 3]
        return readonly(t)

    @property
    def centre(self) -> np.ndarray:
        """(3,) optical centre in the scanner frame, mm."""
        return self.T_scanner_device[:3, 3]

    @property
    def axis(self) -> np.ndarray:
        """(3,) unit viewing direction (device +z) in the scanner frame."""
        return self.T_scanner_device[:3, 2]

    @cached_property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    # -- projection -------------------------------------------------------------------------
    def to_device(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) scanner-frame points to (N, 3) device-frame points."""
        return transform(points, self.T_device_scanner)

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) undistorted normalised coordinates to distorted ones (OpenCV model)."""
        k1, k2, p1, p2, k3 = self.dist
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        rho = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * rho + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rho + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def undistort(self, xy_d: np.ndarray, iterations: int = 20) -> np.ndarray:
        """(N, 2) distorted normalised coordinates to undistorted ones (Newton on the model).

        Converges to 1e-12 in a few steps for the distortions lenses have (|k1| r² < 0.3);
        the result is checked by re-distorting in the tests.
        """
        xy_d = np.asarray(xy_d, float)
        if not self.has_distortion:
            return xy_d.copy()
        k1, k2, p1, p2, k3 = self.dist
        xy = xy_d.copy()
        for _ in range(iterations):
            x, y = xy[:, 0], xy[:, 1]
            r2 = x * x + y * y
            rho = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            drho = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # dρ/d(r²)
            res = self.distort(xy) - xy_d
            j11 = rho + 2 * x * x * drho + 2 * p1 * y + 6 * p2 * x
            j12 = 2 * x * y * drho + 2 * p1 * x + 2 * p2 * y
            j21 = j12
            j22 = rho + 2 * y * y * drho + 6 * p1 * y + 2 * p2 * x
            det = j11 * j22 - j12 * j21
            dx = (j22 * res[:, 0] - j12 * res[:, 1]) / det
            dy = (-j21 * res[:, 0] + j11 * res[:, 1]) / det
            xy[:, 0] -= dx
            xy[:, 1] -= dy
            if max(np.abs(dx).max(initial=0), np.abs(dy).max(initial=0)) < 1e-14:
                break
        return xy

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scanner-frame points (N, 3) to pixels (N, 2) and device depth z (N,), mm.

        Points behind the device (z <= 0) get NaN pixels.
        """
        pc = self.to_device(points)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pc[:, :2] / z[:, None]
        xy[z <= 0] = np.nan
        xy = self.distort(xy) if self.has_distortion else xy
        K = self.K
        u = K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2]
        v = K[1, 1] * xy[:, 1] + K[1, 2]
        return np.stack([u, v], axis=1), z

    def normalised(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) to undistorted normalised coordinates (N, 2)."""
        uv = np.asarray(uv, float)
        K = self.K
        y = (uv[:, 1] - K[1, 2]) / K[1, 1]
        x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return self.undistort(np.stack([x, y], axis=1))

    def rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) to rays in the scanner frame: origins (N, 3) (the optical centre) and
        unit directions (N, 3)."""
        xy = self.normalised(uv)
        d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d = rotate(d, self.T_scanner_device[:3, :3])
        return np.broadcast_to(self.centre, d.shape).copy(), d

    def pixel_grid(self, scale: float = 1.0) -> tuple[np.ndarray, tuple[int, int]]:
        """Pixel centres of the image sampled at ``scale`` (1 = every pixel, 0.25 = every 4th).

        Returns (uv (H'*W', 2) in full-resolution pixel coordinates, row-major; (H', W')).
        """
        w, h = max(1, round(self.width * scale)), max(1, round(self.height * scale))
        us = (np.arange(w) + 0.5) * (self.width / w) - 0.5
        vs = (np.arange(h) + 0.5) * (self.height / h) - 0.5
        uu, vv = np.meshgrid(us, vs)
        return np.stack([uu.ravel(), vv.ravel()], axis=1), (h, w)

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """(N,) bool: pixel coordinates inside the image (NaN is outside)."""
        u, v = uv[:, 0], uv[:, 1]
        with np.errstate(invalid="ignore"):
            return (u >= -0.5) & (u <= self.width - 0.5) & (v >= -0.5) & (v <= self.height - 0.5)

    def to_dict(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
        }


@dataclass(frozen=True, eq=False)
class Camera(PinholeDevice):
    """A camera of the scanner (see :class:`PinholeDevice`)."""

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "T_scanner_camera": self.T_scanner_device.tolist()}


@dataclass(frozen=True, eq=False)
class Projector(PinholeDevice):
    """The projector, a pinhole device used in reverse: each pixel emits along its ray.

    ``pattern_axis`` "x": fringes vary along columns (the decoded coordinate is the column u);
    "y": along rows.
    """

    pattern_axis: str = "x"

    @property
    def pattern_extent(self) -> int:
        """Number of pixels along the pattern axis (C in T_k = C / f_k)."""
        return self.width if self.pattern_axis == "x" else self.height

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "T_scanner_projector": self.T_scanner_device.tolist(),
                "pattern_axis": self.pattern_axis}


@dataclass(frozen=True)
class MeasurementVolume:
    """The frustum the scanner measures in, in the scanner frame.

    Between ``near`` and ``far`` (mm along +z) the cross-section is a rectangle centred on the z
    axis whose extents ([x, y], mm) grow linearly from ``fov_near`` to ``fov_far``. Theoretical
    visibility uses the volume with its cross-sections scaled by ``fov_scale`` (near and far stay).
    """

    near: float
    far: float
    fov_near: tuple[float, float]
    fov_far: tuple[float, float]
    fov_scale: float = 1.05

    @property
    def middle(self) -> float:
        """Middle of the range along +z, mm (the nominal standoff)."""
        return 0.5 * (self.near + self.far)

    def extents(self, z: np.ndarray, scale: float | None = None) -> np.ndarray:
        """(N, 2) full cross-section extents [x, y] at depths ``z`` (N,), mm, scaled."""
        s = self.fov_scale if scale is None else scale
        t = (np.asarray(z, float) - self.near) / (self.far - self.near)
        fn, ff = np.asarray(self.fov_near), np.asarray(self.fov_far)
        return s * (fn[None, :] + t[:, None] * (ff - fn)[None, :])

    def contains(self, points: np.ndarray, scale: float | None = None) -> np.ndarray:
        """(N,) bool: scanner-frame points (N, 3) inside the (scaled) volume, boundary included."""
        p = np.asarray(points, float)
        z = p[:, 2]
        half = 0.5 * self.extents(z, scale)
        return ((z >= self.near) & (z <= self.far)
                & (np.abs(p[:, 0]) <= half[:, 0]) & (np.abs(p[:, 1]) <= half[:, 1]))

    def planes(self, scale: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The (scaled) volume as six half spaces ``n · p <= d`` of the scanner frame:
        (normals (6, 3), unit length; offsets (6,)). :meth:`contains` is their intersection."""
        s = self.fov_scale if scale is None else scale
        fn, ff = np.asarray(self.fov_near, float), np.asarray(self.fov_far, float)
        k = 0.5 * s * (ff - fn) / (self.far - self.near)        # half extent's growth with depth
        b = 0.5 * s * fn - k * self.near                        # and its value at z = 0
        n = np.array([[0, 0, -1.0], [0, 0, 1.0], [1, 0, -k[0]], [-1, 0, -k[0]], [0, 1, -k[1]], [0, -1, -k[1]]])
        d = np.array([-self.near, self.far, b[0], b[0], b[1], b[1]])
        length = np.linalg.norm(n, axis=1)
        return n / length[:, None], d / length

    def corners(self, scale: float | None = None) -> np.ndarray:
        """(8, 3) corners: the near rectangle (4) then the far one (4), same winding."""
        out = []
        for z in (self.near, self.far):
            ex, ey = 0.5 * self.extents(np.array([z]), scale)[0]
            out += [[-ex, -ey, z], [ex, -ey, z], [ex, ey, z], [-ex, ey, z]]
        return np.array(out)

    def to_dict(self) -> dict[str, Any]:
        return {"near": self.near, "far": self.far, "fov_near": list(self.fov_near),
                "fov_far": list(self.fov_far), "fov_scale": self.fov_scale}


@dataclass(frozen=True)
class Sensor:
    """Camera sensor: linear, then noise, then rounding and clipping (DESIGN.md "Sensor")."""

    bit_depth: int
    electrons_per_dn: float
    read_noise_dn: float
    exposure_ref_us: float
    exposure_default_us: float
    exposure_range_us: tuple[float, float]

    @property
    def max_dn(self) -> int:
        """The saturation value (255 for 8 bit)."""
        return 2 ** self.bit_depth - 1

    def to_dict(self) -> dict[str, Any]:
        return {"bit_depth": self.bit_depth, "electrons_per_dn": self.electrons_per_dn,
                "read_noise_dn": self.read_noise_dn, "exposure_ref_us": self.exposure_ref_us,
                "exposure_default_us": self.exposure_default_us,
                "exposure_range_us": list(self.exposure_range_us)}


@dataclass(frozen=True)
class DecoderSettings:
    """Decoding thresholds: minimum fringe modulation (DN) and stereo agreement (mm)."""

    min_modulation_dn: float
    stereo_tolerance_mm: float

    def to_dict(self) -> dict[str, Any]:
        return {"min_modulation_dn": self.min_modulation_dn,
                "stereo_tolerance_mm": self.stereo_tolerance_mm}


@dataclass(frozen=True)
class PatternSettings:
    """Fringe pattern parameters (paper eq. 5): I = I0 + Ib cos(2π x / T_k + δ_i), T_k = C / f_k."""

    I0: float = 125.0
    Ib: float = 115.0
    frequencies: tuple[int, ...] = (90, 116, 143)
    steps: tuple[int, ...] = (3, 4, 6)

    def to_dict(self) -> dict[str, Any]:
        return {"I0": self.I0, "Ib": self.Ib, "frequencies": list(self.frequencies),
                "steps": list(self.steps)}


@dataclass(frozen=True, eq=False)
class Scanner:
    """A structured-light scanner (DESIGN.md "Scanner").

    ``mode`` "stereo": a point needs both cameras (and the two must agree); "independent": each
    camera triangulates with the projector on its own and one camera suffices.
    """

    name: str
    cameras: dict[str, Camera]
    projector: Projector
    measurement_volume: MeasurementVolume
    sensor: Sensor
    decoder: DecoderSettings
    patterns: PatternSettings = field(default_factory=PatternSettings)
    mode: str = "stereo"
    source: str = "<memory>"

    @property
    def left(self) -> Camera:
        return self.cameras["left"]

    @property
    def right(self) -> Camera:
        return self.cameras["right"]

    @property
    def stereo(self) -> bool:
        return self.mode == "stereo"

    # -- files ---------------------------------------------------------------------------------
    @classmethod
    def preset(cls) -> "Scanner":
        """The Gocator 3210-like preset shipped with the package (the default scanner)."""
        ref = resources.files("vpp.simulation") / "data" / PRESET_NAME
        with resources.as_file(ref) as path:
            return cls.load(path)

    @classmethod
    def load(cls, path: str | Path | None) -> "Scanner":
        """Read and validate a scanner.json (``None``: the preset)."""
        if path is None:
            return cls.preset()
        return cls.from_dict(load_json(path, ScannerError), source=str(path))

    @classmethod
    def from_dict(cls, obj: Any, source: str = "<scanner>") -> "Scanner":
        """Build from a parsed scanner.json, refusing unknown keys and naming missing ones."""
        r = Reader(obj, source, ScannerError)
        name = r.string("name")
        mode = r.string("mode", "stereo", choices=MODES)
        cams_r = r.sub("cameras")
        cameras = {side: _device(cams_r.sub(side), Camera, "T_scanner_camera") for side in ("left", "right")}
        cams_r.finish()
        projector = _device(r.sub("projector"), Projector, "T_scanner_projector")
        mv = r.sub("measurement_volume")
        near = mv.number("near", lo=0, lo_open=True)
        far = mv.number("far")
        if far <= near:
            mv.fail("far", f"expected far > near ({near}), got {far}")
        fov_near = mv.array("fov_near", (2,))
        fov_far = mv.array("fov_far", (2,))
        for key, arr in (("fov_near", fov_near), ("fov_far", fov_far)):
            if np.any(arr <= 0):
                mv.fail(key, f"expected positive extents, got {arr.tolist()}")
        volume = MeasurementVolume(near, far, tuple(fov_near), tuple(fov_far),
                                   mv.number("fov_scale", 1.05, lo=0, lo_open=True))
        mv.finish()
        se = r.sub("sensor")
        bit_depth = se.number("bit_depth", lo=1, hi=16, integer=True)
        sensor_vals = dict(
            bit_depth=bit_depth,
            electrons_per_dn=se.number("electrons_per_dn", lo=0, lo_open=True),
            read_noise_dn=se.number("read_noise_dn", lo=0),
            exposure_ref_us=se.number("exposure_ref_us", lo=0, lo_open=True),
            exposure_default_us=se.number("exposure_default_us", lo=0, lo_open=True),
        )
        rng = se.array("exposure_range_us", (2,))
        if not (0 < rng[0] <= rng[1]):
            se.fail("exposure_range_us", f"expected [min, max] with 0 < min <= max, got {rng.tolist()}")
        if not rng[0] <= sensor_vals["exposure_default_us"] <= rng[1]:
            se.fail("exposure_default_us", f"expected a value inside exposure_range_us {rng.tolist()}")
        sensor = Sensor(**sensor_vals, exposure_range_us=(float(rng[0]), float(rng[1])))
        se.finish()
        de = r.sub("decoder")
        decoder = DecoderSettings(de.number("min_modulation_dn", lo=0),
                                  de.number("stereo_tolerance_mm", lo=0, lo_open=True))
        de.finish()
        if r.has("patterns"):
            pa = r.sub("patterns")
            freqs = pa.array("frequencies", (3,), [90, 116, 143])
            steps = pa.array("steps", (3,), [3, 4, 6])
            patterns = PatternSettings(pa.number("I0", 125.0), pa.number("Ib", 115.0),
                                       tuple(int(f) for f in freqs), tuple(int(s) for s in steps))
            if np.any(freqs != np.round(freqs)) or np.any(steps != np.round(steps)) or np.any(steps < 3):
                pa.fail("steps", "expected integer frequencies and integer steps >= 3")
            if not (np.all(np.diff(freqs) > 0) and (freqs[2] - freqs[1]) - (freqs[1] - freqs[0]) == 1):
                pa.fail("frequencies", "expected three increasing frequencies whose beat "
                        f"(f3 − f2) − (f2 − f1) is 1, got {freqs.tolist()}")
            if patterns.I0 - patterns.Ib < 0 or patterns.I0 + patterns.Ib > 255:
                pa.fail("Ib", "expected 0 <= I0 − Ib and I0 + Ib <= 255")
            pa.finish()
        else:
            r.seen.add("patterns")
            patterns = PatternSettings()
        r.finish()
        return cls(name, cameras, projector, volume, sensor, decoder, patterns, mode, source)

    def to_dict(self) -> dict[str, Any]:
        """The scanner.json content (round-trips through :meth:`from_dict`)."""
        return {
            "name": self.name,
            "mode": self.mode,
            "cameras": {k: c.to_dict() for k, c in self.cameras.items()},
            "projector": self.projector.to_dict(),
            "measurement_volume": self.measurement_volume.to_dict(),
            "sensor": self.sensor.to_dict(),
            "decoder": self.decoder.to_dict(),
            "patterns": self.patterns.to_dict(),
        }

    def with_mode(self, mode: str) -> "Scanner":
        """A copy in another mode ("stereo" or "independent")."""
        if mode not in MODES:
            raise ScannerError(f"{self.source}: mode must be one of {list(MODES)}, got {mode!r}")
        from dataclasses import replace
        return replace(self, mode=mode)


def _device(r: Reader, cls, pose_key: str):
    width = r.number("width", lo=1, integer=True)
    height = r.number("height", lo=1, integer=True)
    K = r.array("K", (3, 3))
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0 or np.any(K[2] != [0, 0, 1]):
        r.fail("K", "expected an upper-triangular intrinsic matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] "
               "with fx, fy > 0")
    dist = r.array("dist", (5,), [0, 0, 0, 0, 0])
    T = rigid(r.array(pose_key, (4, 4)), lambda msg: r.fail(pose_key, msg))
    kwargs = {}
    if cls is Projector:
        kwargs["pattern_axis"] = r.string("pattern_axis", "x", choices=("x", "y"))
    r.finish()
    return cls(width, height, readonly(K), readonly(dist), readonly(T), **kwargs)
