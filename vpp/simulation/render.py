"""Camera images of a part under the projector, ray traced with Embree.

Radiometry (DESIGN.md "Physics"). The projector is a point source at its optical centre whose
radiant intensity is the same in every direction it covers, I(ω) = I_max · value(pixel(ω)) / 255.
A surface point x with shading normal n, seen along wo, lit from the projector along wi at
distance d reflects

    L = f_r(wi, wo) · I · (n · wi) / d²

The sensor's reference L_ref is a Lambertian surface of albedo 1 facing projector and camera at the
middle of the range z_ref (219 mm for the preset) under full white: L_ref = I_max / (π z_ref²).
So a path contributes, in DN at exposure t,

    DN = 255 · (L / L_ref) · (t / t_ref) = w · value / 255,   w = 255 π z_ref² (t / t_ref) f_r (n · wi) / d²

and I_max cancels. ``w`` is a path's *weight* (DN at full white), and the projector coordinate
u it reaches is its *coordinate*: light transport is linear in the pattern, so the geometry is
traced once and every pattern's image is Σ_paths w · value_k(u) / 255
(:func:`vpp.simulation.patterns.accumulate_signal`), never re-traced per pattern.

The direct term: primary camera ray → first hit → shadow ray to the projector (Embree occlusion)
→ projector pixel (the *true* projector model, distortion included) → BRDF. Further effects
(inter-reflection, ambient light, defocus, …) come from :mod:`vpp.simulation.terms`.

Frames: the scene works in the part frame; ``Scene.T_part_scanner`` is the *true* pose (a pose
error term moves it away from the configured one), ``Scene.scanner`` the *true* scanner (a lens
distortion term changes its lenses); decoding and triangulation use the nominal model.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from vpp.errors import ConfigError
from vpp.simulation.config import ScanConfig
from vpp.simulation.materials import DEFAULT_MATERIAL, MaterialArrays, brdf, high_reflection, material
from vpp.simulation.part import Part
from vpp.simulation.patterns import FringeSpec, accumulate_signal, flat_pattern_signal
from vpp.simulation.linalg import rotate, transform
from vpp.simulation.scanner import Scanner

#: Shadow and bounce rays start this far off the surface along the geometric normal (mm):
#: Embree works in float32, whose spacing at 100 mm is 8e-6 mm.
RAY_OFFSET_MM = 2e-3

DEVICES = ("left", "right")


def fringe_spec(scanner: Scanner) -> FringeSpec:
    """The fringe patterns a scanner projects."""
    p = scanner.patterns
    return FringeSpec(columns=scanner.projector.pattern_extent, I0=p.I0, Ib=p.Ib,
                      frequencies=tuple(p.frequencies), steps=tuple(p.steps))


def materials_for(part: Part, config: ScanConfig, hr: bool = False) -> MaterialArrays:
    """Per-triangle materials: the default preset, overridden per face by ``config.materials``
    (face id or face name → preset name). ``hr``: every material with roughness 0.1 (paper's HR)."""
    names = {v: k for k, v in part.face_names.items()}
    presets = [material(DEFAULT_MATERIAL)]
    index = np.zeros(part.n_triangles, np.int64)
    for key, preset in config.materials.items():
        face = key if isinstance(key, int) else names.get(key)
        if face is None or face not in part.face_areas:
            raise ConfigError(f"{config.source}: key 'materials.{key}': the part has no face {key!r}")
        try:
            m = material(preset)
        except ValueError as exc:
            raise ConfigError(f"{config.source}: key 'materials.{key}': {exc}") from None
        presets.append(m)
        index[part.face_ids == face] = len(presets) - 1
    if hr:
        presets = [high_reflection(m) for m in presets]
    return MaterialArrays.from_materials(presets, index)


@dataclass(frozen=True, eq=False)
class Scene:
    """What one scan sees: geometry, materials, the true scanner and pose, exposure.

    Attributes:
        part: the scanned geometry; triangles [0, n_part) are the part's own, any further ones
            extra geometry (fixtures) added by a term.
        n_part: number of the part's own triangles.
        materials: (T,) per-triangle materials of ``part``.
        scanner: the true scanner (lens model used to render).
        T_part_scanner: (4, 4) the true scanner pose in the part frame.
        exposure_us: exposure time.
        ambient_lux: ambient illuminance at the part (0: dark).
        terms: the physics terms in effect.
        seed: seeds every random draw of this scan.
    """

    part: Part
    n_part: int
    materials: MaterialArrays
    scanner: Scanner
    T_part_scanner: np.ndarray
    exposure_us: float
    ambient_lux: float = 0.0
    terms: tuple = ()
    seed: int = 0
    extra: dict = field(default_factory=dict)

    @classmethod
    def build(cls, part: Part, scanner: Scanner, config: ScanConfig, terms=(), seed: int = 0,
              hr: bool = False) -> "Scene":
        """The nominal scene of a configuration, before terms change it."""
        return cls(part, part.n_triangles, materials_for(part, config, hr), scanner,
                   np.array(config.T_part_scanner, float), float(config.exposure_us),
                   float(config.ambient_lux or 0.0), tuple(terms), int(seed))

    def replace(self, **changes) -> "Scene":
        return replace(self, **changes)

    @cached_property
    def T_scanner_part(self) -> np.ndarray:
        return np.linalg.inv(self.T_part_scanner)

    def to_scanner(self, points: np.ndarray) -> np.ndarray:
        t = self.T_scanner_part
        return transform(points, t)

    def device(self, name: str):
        return self.scanner.projector if name == "projector" else self.scanner.cameras[name]

    def centre(self, name: str) -> np.ndarray:
        """(3,) optical centre of a device in the part frame (true pose)."""
        c = self.device(name).centre
        return self.T_part_scanner[:3, :3] @ c + self.T_part_scanner[:3, 3]

    @property
    def weight_scale(self) -> float:
        """255 π z_ref² (t / t_ref): DN at full white per unit of f_r (n · wi) / d² (mm⁻²)."""
        s = self.scanner
        z_ref = s.measurement_volume.middle
        return 255.0 * np.pi * z_ref ** 2 * self.exposure_us / s.sensor.exposure_ref_us


@dataclass
class CameraHits:
    """Primary hits of one camera's pixel samples.

    Attributes:
        camera: "left" or "right".
        uv: (P, 2) sample positions, full-resolution pixel coordinates.
        pixel_ids: (P,) flat index of each sample's pixel in the full-resolution image.
        hit: (P,) bool, the ray met the scene.
        tri: (P,) triangle index (-1 on a miss).
        point: (P, 3) hit point, part frame, mm (NaN on a miss).
        normal: (P, 3) geometric normal turned towards the camera.
        shading: (P, 3) shading normal (micro-geometry may perturb it).
        wo: (P, 3) unit direction from the point to the camera.
        dist: (P,) camera–point distance, mm (inf on a miss).
        reach: the :func:`projector_reach` of the hit samples (``point[hit]``), once
            :func:`direct_paths` has found it; it depends on the geometry and pose only, so a
            scene with other materials reuses it (:func:`flat_signal`).
    """

    camera: str
    uv: np.ndarray
    pixel_ids: np.ndarray
    hit: np.ndarray
    tri: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    shading: np.ndarray
    wo: np.ndarray
    dist: np.ndarray
    reach: "ProjectorReach | None" = None


@dataclass
class PathSet:
    """Light paths reaching a camera's samples: (P, S) weight (DN at full white, already divided
    by the number of Monte-Carlo samples) and projector coordinate along the pattern axis (px).
    ``vertex``: (P, S, 3) the last surface point before the projector (part frame), for terms that
    need it (subsurface, projector defocus)."""

    weight: np.ndarray
    coord: np.ndarray
    vertex: np.ndarray | None = None


def trace_camera(scene: Scene, camera: str, uv: np.ndarray, pixel_ids: np.ndarray) -> CameraHits:
    """Primary rays of ``camera`` through pixel positions ``uv`` and their first hits."""
    cam = scene.scanner.cameras[camera]
    o_s, d_s = cam.rays(uv)
    R, t = scene.T_part_scanner[:3, :3], scene.T_part_scanner[:3, 3]
    o = transform(o_s, scene.T_part_scanner)
    d = rotate(d_s, R)
    hits = scene.part.tracer.intersect(o, d)
    hit = hits.hit
    n = len(uv)
    point = np.full((n, 3), np.nan)
    point[hit] = o[hit] + hits.t[hit, None] * d[hit]
    normal = np.zeros((n, 3))
    normal[hit] = scene.part.normals[hits.tri[hit]]
    flip = np.einsum("ij,ij->i", normal, d) > 0
    normal[flip] *= -1
    hits_obj = CameraHits(camera, uv, pixel_ids, hit, hits.tri, point, normal, normal.copy(), -d, hits.t)
    for term in scene.terms:
        if hit.any():
            hits_obj.shading[hit] = term.shading_normals(scene, point[hit], hits.tri[hit], hits_obj.shading[hit])
    return hits_obj


@dataclass(frozen=True)
class ProjectorReach:
    """Which of N surface points the projector lights, and how: what :func:`direct_light` needs
    besides the materials, so that scenes that differ only in their materials share it.

    ``idx`` (M,) the points lit (in front of the surface, inside the projector's image, not
    occluded); ``wi`` (M, 3) their unit directions to the projector; ``d2`` (M,) squared distances
    to it, mm²; ``coord`` (M,) the projector coordinate along the pattern axis, px."""

    idx: np.ndarray
    wi: np.ndarray
    d2: np.ndarray
    coord: np.ndarray


def projector_reach(scene: Scene, points: np.ndarray, normal: np.ndarray) -> ProjectorReach:
    """The :class:`ProjectorReach` of surface ``points`` (N, 3, part frame) with geometric
    ``normal`` (N, 3) on the viewer's side: one shadow ray per point in front of the projector."""
    n = len(points)
    none = ProjectorReach(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    if n == 0:
        return none
    c = scene.centre("projector")
    to_p = c[None] - points
    d2 = np.einsum("ij,ij->i", to_p, to_p)
    wi = to_p / np.sqrt(d2)[:, None]
    lit = np.einsum("ij,ij->i", normal, wi) > 0
    proj = scene.scanner.projector
    uv, z = proj.project(scene.to_scanner(points))
    lit &= (z > 0) & proj.in_image(uv)
    idx = np.flatnonzero(lit)
    if len(idx) == 0:
        return none
    origin = points[idx] + RAY_OFFSET_MM * normal[idx]
    blocked = scene.part.tracer.occluded(origin, (c[None] - origin), 1.0)
    idx = idx[~blocked]
    axis = 0 if proj.pattern_axis == "x" else 1
    return ProjectorReach(idx, wi[idx], d2[idx], uv[idx, axis])


def direct_light(scene: Scene, points: np.ndarray, normal: np.ndarray, shading: np.ndarray,
                 wo: np.ndarray, tri: np.ndarray, reach: ProjectorReach | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Projector light reflected at surface points towards ``wo``.

    Args:
        points: (N, 3) surface points, part frame; normal: (N, 3) geometric normals on the side of
            ``wo``; shading: (N, 3) shading normals; wo: (N, 3) unit outgoing directions; tri: (N,)
            triangle of each point (its material).
        reach: the points' :func:`projector_reach` when already found (by a scene of the same
            geometry and pose, e.g. the same scene with other materials).
    Returns:
        weight (N,) DN at full white (0 where the projector does not reach) and the projector
        coordinate along the pattern axis (N,) (0 where weight is 0).
    """
    n = len(points)
    weight = np.zeros(n)
    coord = np.zeros(n)
    reach = projector_reach(scene, points, normal) if reach is None else reach
    idx = reach.idx
    if len(idx) == 0:
        return weight, coord
    mats = scene.materials.take(tri[idx])
    cos_i = np.maximum(np.einsum("ij,ij->i", shading[idx], reach.wi), 0.0)
    f = brdf(mats, shading[idx], reach.wi, wo[idx])
    weight[idx] = scene.weight_scale * f * cos_i / reach.d2
    coord[idx] = reach.coord
    return weight, coord


def _direct_at_hits(scene: Scene, hits: CameraHits) -> tuple[np.ndarray, np.ndarray]:
    """:func:`direct_light` at every camera sample (P,), 0 on a miss; the hits' projector reach
    is found once and kept on them."""
    n = len(hits.uv)
    weight, coord = np.zeros(n), np.zeros(n)
    h = np.flatnonzero(hits.hit)
    if hits.reach is None:
        hits.reach = projector_reach(scene, hits.point[h], hits.normal[h])
    weight[h], coord[h] = direct_light(scene, hits.point[h], hits.normal[h], hits.shading[h], hits.wo[h],
                                       hits.tri[h], hits.reach)
    return weight, coord


def direct_paths(scene: Scene, hits: CameraHits) -> PathSet:
    """The direct term of a camera's samples as a one-path-per-sample :class:`PathSet`."""
    weight, coord = _direct_at_hits(scene, hits)
    vertex = np.where(hits.hit[:, None], hits.point, 0.0)
    return PathSet(weight[:, None], coord[:, None], vertex[:, None, :])


def camera_signal(scene: Scene, camera: str, uv: np.ndarray, pixel_ids: np.ndarray,
                  rng: np.random.Generator | None = None) -> tuple[np.ndarray, CameraHits]:
    """(K, P) signal (DN, before the sensor) of every pattern at the samples, and their hits.

    Runs the direct term and the terms' ``paths``, ``pattern_blur`` and ``ambient`` hooks; image
    hooks and the sensor come after (they need whole images).
    """
    spec = fringe_spec(scene.scanner)
    rng = rng if rng is not None else np.random.default_rng(scene.seed)
    hits = trace_camera(scene, camera, uv, pixel_ids)
    path_sets = [direct_paths(scene, hits)]
    for term in scene.terms:
        path_sets.extend(term.paths(scene, camera, hits, rng))
    signal = np.zeros((spec.n_patterns + 1, len(uv)))
    for ps in path_sets:
        blur = None
        for term in scene.terms:
            b = term.pattern_blur(scene, ps)
            if b is not None:
                blur = b if blur is None else np.sqrt(blur ** 2 + b ** 2)
        accumulate_signal(ps.weight, ps.coord, spec, blur, out=signal)
    for term in scene.terms:
        a = term.ambient(scene, camera, hits)
        if a is not None:
            signal += a[None, :]
    return signal, hits


def flat_signal(scene: Scene, hits: CameraHits) -> np.ndarray:
    """(P,) the flat (full-white) pattern's signal at camera samples already traced, by a scene
    without terms: ``camera_signal(scene, ...)[0][-1]`` without tracing the camera again or
    computing the fringe patterns. ``hits`` may come from another scene of the same geometry and
    pose (the high-reflection variant of a scene differs only in its materials), and their
    projector reach with them. The same arithmetic as :func:`camera_signal`, so the same values
    to the last bit."""
    if scene.terms:
        raise ValueError("flat_signal: the scene has physics terms; use camera_signal")
    return flat_pattern_signal(_direct_at_hits(scene, hits)[0])
