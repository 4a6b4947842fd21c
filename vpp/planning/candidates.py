"""Candidate scanner poses: a sphere cap around the ROI and views along ROI face normals.

Two families, as in the paper's acquisition and in view planning practice:

- **Sphere cap** (the paper's sampling): view directions spread uniformly (Fibonacci lattice) over
  a cap of half-angle ``cap_deg`` around the part's up axis (+z: the part stands on a table
  under its lowest point, ``table_z``),
  the scanner at each standoff from the ROI's centre, looking at it.
- **Face normals**: for each ROI face, points with their normals: the face's middle (the triangle
  nearest its area-weighted centroid) and, on a face larger than the field of view, more points
  spread over it so that their views tile it; the
  scanner looks at the point along −n from each standoff (the view that sees that face best),
  and from directions raised 20° and 40° above the normal towards +z (a wall's straight-on view
  would put the scanner's body into the table), at the middle of the range.

Each geometric view is taken at several rolls about the optical axis (the triangulation baseline
turns with it) and several exposures. Views are dropped when the scanner's body collides with the
part or goes below the table, or when the view looks up from below the horizon (``max_tilt_deg``
from straight down).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vpp.errors import ConfigError
from vpp.simulation.config import ScanConfig, look_at
from vpp.simulation.linalg import transform, transform_planes
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner

#: The scanner's body in its own frame (mm): a box behind the optical centres, as a Gocator 3210's
#: housing (about 190 x 50 x 120 mm with the cameras' baseline along x).
BODY_MIN = np.array([-100.0, -35.0, -130.0])
BODY_MAX = np.array([100.0, 35.0, 10.0])
#: its eight corners (scanner frame, mm), corner k having BODY_MAX's coordinate on axis a where
#: bit 2 − a of k is set (so corners k and k ^ 1, k ^ 2, k ^ 4 share an edge)
BODY_CORNERS = np.array([[x, y, z] for x in (BODY_MIN[0], BODY_MAX[0]) for y in (BODY_MIN[1], BODY_MAX[1])
                         for z in (BODY_MIN[2], BODY_MAX[2])])


@dataclass(frozen=True)
class Candidate:
    """One candidate scan: pose, exposure and where it came from."""

    T_part_scanner: np.ndarray
    exposure_us: float
    kind: str            # "cap" or "normal"
    standoff_mm: float
    roll_deg: float
    view: int            # index of the geometric view (same for all exposures of one pose)
    meta: dict = field(default_factory=dict)

    def config(self) -> ScanConfig:
        return ScanConfig(self.T_part_scanner, self.exposure_us, source="<candidate>")


def fibonacci_cap(n: int, cap_deg: float) -> np.ndarray:
    """(n, 3) unit directions spread uniformly over the cap within ``cap_deg`` of +z."""
    i = np.arange(n) + 0.5
    z = 1.0 - (1.0 - np.cos(np.radians(cap_deg))) * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _rolled(T: np.ndarray, roll_deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ R
    return out


def _raise(n: np.ndarray, elevation_deg: float) -> np.ndarray | None:
    """``n`` turned by ``elevation_deg`` towards +z in the vertical plane through it (None when
    that would pass the zenith, i.e. the normal is already steeper than 90° − elevation)."""
    if elevation_deg == 0:
        return n
    tilt = np.degrees(np.arccos(np.clip(n[2], -1, 1)))  # from the zenith
    if tilt - elevation_deg < 0:
        return None
    h = n.copy()
    h[2] = 0.0
    norm = np.linalg.norm(h)
    if norm < 1e-9:
        return None
    h /= norm
    a = np.radians(tilt - elevation_deg)
    return np.sin(a) * h + np.cos(a) * np.array([0.0, 0.0, 1.0])


def body_collides(part: Part, T_part_scanner: np.ndarray, table_z: float | None = 0.0,
                  margin_mm: float = 5.0) -> bool:
    """True when the scanner body box contains a part vertex or reaches below the table."""
    inv = np.linalg.inv(T_part_scanner)
    lo, hi = BODY_MIN - margin_mm, BODY_MAX + margin_mm
    # only the vertices of the grid cells the box reaches can be in it (culled by cell)
    n, d = transform_planes(np.vstack([np.eye(3), -np.eye(3)]), np.concatenate([hi, -lo]), T_part_scanner)
    v = transform(part.vertices[part.vertex_blocks.inside(n, d)], inv)
    if np.any(np.all((v >= lo) & (v <= hi), axis=1)):
        return True
    if table_z is not None:
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        if transform(corners, T_part_scanner)[:, 2].min() < table_z + margin_mm:
            return True
    return False


#: Default candidate exposures (µs), see :func:`generate_candidates`.
EXPOSURES_US = (250.0, 1000.0, 4000.0, 16000.0)


#: Face-normal views of a face larger than the field of view: one per this share of the near
#: field of view's area (so that neighbouring views overlap), at most MAX_NORMALS_PER_FACE.
NORMAL_TILE_SHARE = 0.5
MAX_NORMALS_PER_FACE = 48


def normals_for_face(area_mm2: float, scanner: Scanner) -> int:
    """Face-normal views for a face of ``area_mm2``: 1 for a face within the field of view,
    else enough that their footprints (:data:`NORMAL_TILE_SHARE` of the near field of view
    each) tile it, up to :data:`MAX_NORMALS_PER_FACE`."""
    w, h = scanner.measurement_volume.fov_near
    return int(np.clip(np.ceil(area_mm2 / (NORMAL_TILE_SHARE * w * h)), 1, MAX_NORMALS_PER_FACE))


def _spread(points: np.ndarray, weights: np.ndarray, k: int, rng) -> np.ndarray:
    """k indices into ``points`` (a face's triangle barycentres, ``weights`` their areas'
    shares) spread over them: first the one nearest to the area-weighted centroid (the middle of
    the face, on it), then each next the farthest from those picked among an area-weighted draw
    of 32·k (farthest-point sampling, so that views tile a large face instead of clustering)."""
    first = int(np.argmin(np.linalg.norm(points - weights @ points, axis=1)))
    if k <= 1:
        return np.array([first])
    pool = np.unique(np.concatenate([[first], rng.choice(len(points), size=min(len(points), 32 * k),
                                                         replace=False, p=weights)]))
    picked = [first]
    d = np.linalg.norm(points[pool] - points[first], axis=1)
    while len(picked) < min(k, len(pool)):
        j = int(np.argmax(d))
        picked.append(int(pool[j]))
        d = np.minimum(d, np.linalg.norm(points[pool] - points[pool[j]], axis=1))
    return np.array(picked)


def generate_candidates(part: Part, scanner: Scanner, roi_mask: np.ndarray, *, n_cap: int = 30,
                        cap_deg: float = 60.0, normals_per_face: int | None = None, standoffs: tuple | None = None,
                        rolls_deg: tuple = (0.0, 90.0), exposures_us: tuple | None = None,
                        max_tilt_deg: float = 85.0, table_z: float | str | None = "bottom",
                        elevations_deg: tuple = (0.0, 20.0, 40.0), normal_standoffs: tuple | None = None,
                        seed: int = 0) -> list[Candidate]:
    """Candidate scans for the ROI triangles ``roi_mask`` (see the module docstring).

    Defaults: cap standoffs at 35 % and 65 % of the measurement range, face-normal views at its
    middle, one per face or, on a face larger than the field of view, enough to tile it
    (:func:`normals_for_face`; ``normals_per_face`` sets a fixed number instead); exposures 250, 1000, 4000 and 16000 µs (a factor 4 apart, clipped to the scanner's
    range): on glossy metal a near-specular view saturates beyond a few hundred µs while a view
    tilted by 40–50° decodes only at several ms (measured on the twin, benchmarks/RESULTS.md).
    """
    vol = scanner.measurement_volume
    if table_z == "bottom":  # the part rests on its lowest point, whatever its CAD origin
        table_z = float(part.bounds[0, 2])
    if standoffs is None:
        standoffs = tuple(vol.near + f * (vol.far - vol.near) for f in (0.35, 0.65))
    if normal_standoffs is None:
        normal_standoffs = (vol.middle,)
    lo, hi = scanner.sensor.exposure_range_us
    if exposures_us is None:
        exposures_us = tuple(sorted({float(np.clip(e, lo, hi)) for e in EXPOSURES_US}))
    bad = [float(e) for e in exposures_us if not lo <= e <= hi]
    if bad:
        raise ConfigError(f"candidate exposures {', '.join(f'{e:g}' for e in bad)} µs are outside the exposure "
                          f"range [{lo:g}, {hi:g}] µs of the scanner {scanner.name!r}")
    idx = np.flatnonzero(roi_mask)
    if len(idx) == 0:
        return []
    # the cap is centred on what can be seen from above the table: a face looking down (the one
    # the part stands on) would pull every cap view towards the table for nothing
    up = idx[part.normals[idx, 2] >= -0.2]
    seen = up if len(up) else idx
    areas = part.areas[seen]
    centre = (part.barycentres[seen] * areas[:, None]).sum(0) / areas.sum()
    rng = np.random.default_rng(seed)
    views: list[tuple[np.ndarray, str, float, dict]] = []
    for d in fibonacci_cap(n_cap, cap_deg):
        for s in standoffs:
            views.append((look_at(centre + s * d, centre), "cap", s, {"direction": d.tolist()}))
    faces = np.unique(part.face_ids[idx])
    for f in faces:
        tri = idx[part.face_ids[idx] == f]
        w = part.areas[tri] / part.areas[tri].sum()
        if normals_per_face is None:
            picks = tri[_spread(part.barycentres[tri], w, normals_for_face(float(part.areas[tri].sum()), scanner), rng)]
        else:
            picks = rng.choice(tri, size=min(normals_per_face, len(tri)), replace=False, p=w)
        for t in picks:
            p, n = part.barycentres[t], part.normals[t]
            if n[2] < -0.2:
                continue  # faces looking down cannot be seen from above the table
            # Along the normal, and raised towards +z (a wall's straight-on view would put the
            # scanner's body into the table): by default 0°, 20° and 40° above the normal.
            for elevation in elevations_deg:
                d = _raise(n, elevation)
                if d is None:
                    continue
                for s in normal_standoffs:
                    views.append((look_at(p + s * d, p), "normal", s,
                                  {"face": int(f), "triangle": int(t), "elevation_deg": elevation}))
    out: list[Candidate] = []
    view_id = 0
    for T, kind, s, meta in views:
        axis = T[:3, 2]
        if -axis[2] < np.cos(np.radians(max_tilt_deg)):  # looking up or too flat
            continue
        for roll in rolls_deg:
            Tr = _rolled(T, roll)
            if body_collides(part, Tr, table_z):
                continue
            for e in exposures_us:
                out.append(Candidate(Tr, float(e), kind, float(s), float(roll), view_id, meta))
            view_id += 1
    return out
