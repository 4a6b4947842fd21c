"""Theoretical visibility: the FOV-only baseline and the network's input set (DESIGN.md).

A triangle is theoretically visible from a scan configuration when

1. its barycentre lies inside the measurement volume with cross-sections scaled by ``fov_scale``
   (near and far stay),
2. its normal faces the projector and the camera(s) the mode needs, n · (c − p) > 0 for each
   optical centre c, and
3. the segment from the barycentre (offset 1e-4 mm along the normal) to each of those optical
   centres hits no other triangle (Embree occlusion query).

"The camera(s) the mode needs": stereo needs both cameras; independent needs at least one, so a
triangle is visible there when the projector test passes and the tests of either camera pass.

:func:`hpr_visible` is Katz et al.'s Hidden Point Removal (2007), kept as the paper's baseline:
spherical flipping of the barycentres about each optical centre with radius R = 10^γ · max‖p − c‖,
then the convex hull of the flipped set and the centre; points on the hull are visible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vpp.simulation.config import ScanConfig
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner

OFFSET_MM = 1e-4


@dataclass(frozen=True)
class Visibility:
    """Per-triangle parts of the visibility test, (T,) bool each.

    ``in_volume``: barycentre inside the scaled measurement volume; ``facing`` and ``clear``:
    dicts keyed by "projector", "left", "right" (normal faces that centre; segment unoccluded,
    evaluated only where the triangle is in the volume and facing); ``visible``: the combination
    the scanner's mode asks for.
    """

    in_volume: np.ndarray
    facing: dict[str, np.ndarray]
    clear: dict[str, np.ndarray]
    visible: np.ndarray

    def seen_by(self, device: str) -> np.ndarray:
        """(T,) bool: in volume, facing and unoccluded for one device."""
        return self.in_volume & self.facing[device] & self.clear[device]


def device_centres(scanner: Scanner, config: ScanConfig) -> dict[str, np.ndarray]:
    """Optical centres of projector, left and right camera in the part frame, (3,) each."""
    centres = {"projector": scanner.projector.centre, "left": scanner.left.centre,
               "right": scanner.right.centre}
    return {k: config.to_part(c[None])[0] for k, c in centres.items()}


def near_volume(part: Part, scanner: Scanner, config: ScanConfig, fov_scale: float | None = None) -> np.ndarray:
    """Indices (unsorted) of the triangles whose barycentre may lie in the (scaled) measurement
    volume: those of the part's grid cells (:attr:`Part.barycentre_blocks`) not wholly outside
    one of its six planes. Every triangle inside it is among them, and few others."""
    from vpp.simulation.linalg import transform_planes

    n, d = transform_planes(*scanner.measurement_volume.planes(fov_scale), config.T_part_scanner)
    return part.barycentre_blocks.inside(n, d)


def visibility(part: Part, scanner: Scanner, config: ScanConfig, fov_scale: float | None = None,
               mask: np.ndarray | None = None) -> Visibility:
    """All parts of the theoretical-visibility test (see module docstring).

    Only triangles inside the volume are tested further, and the occlusion rays of all three
    devices go to Embree as one batch, so that its threads stay busy. ``mask`` (T,) bool: test
    only those triangles (the others come out not visible; occluders are still the whole mesh).
    """
    t = part.n_triangles
    p = part.barycentres
    # only the barycentres of the grid cells the volume reaches can be inside it: culled by cell
    # instead of moving all of them into the scanner frame
    sel = near_volume(part, scanner, config, fov_scale)
    if mask is not None:
        sel = sel[np.asarray(mask, bool)[sel]]
    in_volume = np.zeros(t, bool)
    in_volume[sel] = scanner.measurement_volume.contains(config.to_scanner(p[sel]), scale=fov_scale)
    cand = np.flatnonzero(in_volume)
    pc, nc = p[cand], part.normals[cand]
    # Embree takes float32; build the rays in float32 once. A direction that is the whole segment
    # (not normalised) with tfar = 1 ends the ray exactly at the optical centre.
    origins = (pc + OFFSET_MM * nc).astype(np.float32)
    centres = device_centres(scanner, config)
    names = list(centres)
    facing_c, segs, owner = [], [], []
    for name in names:
        f = np.einsum("ij,ij->i", nc, centres[name][None] - pc) > 0
        facing_c.append(f)
        idx = np.flatnonzero(f)
        segs.append(centres[name].astype(np.float32)[None] - origins[idx])
        owner.append(idx)
    rows = np.concatenate(owner)
    blocked = part.tracer.occluded(origins[rows], np.concatenate(segs), 1.0)
    facing, clear = {}, {}
    start = 0
    for k, name in enumerate(names):
        f = np.zeros(t, bool)
        f[cand] = facing_c[k]
        facing[name] = f
        n_k = len(owner[k])
        cl = np.zeros(t, bool)
        cl[cand[owner[k][~blocked[start:start + n_k]]]] = True
        clear[name] = cl
        start += n_k
    ok = {k: in_volume & facing[k] & clear[k] for k in names}
    if scanner.stereo:
        vis = ok["projector"] & ok["left"] & ok["right"]
    else:
        vis = ok["projector"] & (ok["left"] | ok["right"])
    return Visibility(in_volume, facing, clear, vis)


def visible(part: Part, scanner: Scanner, config: ScanConfig, fov_scale: float | None = None,
            mask: np.ndarray | None = None) -> np.ndarray:
    """(T,) bool: triangles theoretically visible from ``config`` (DESIGN.md definition), among
    ``mask`` when given."""
    return visibility(part, scanner, config, fov_scale, mask).visible


def hpr_visible(part: Part, scanner: Scanner, config: ScanConfig, gamma: float = 3.0,
                fov_scale: float | None = None) -> np.ndarray:
    """(T,) bool: Hidden Point Removal (Katz et al. 2007) on the barycentres inside the volume.

    For each optical centre the mode needs, the in-volume barycentres are flipped about a sphere of
    radius R = 10^γ · max‖p − c‖ (p̂ = p + 2 (R − ‖p‖) p / ‖p‖, c at the origin) and a point is
    visible from c when it is a vertex of the convex hull of the flipped points and c. The modes
    combine as in :func:`visible`. Normals are not used: HPR works on points alone.
    """
    from scipy.spatial import ConvexHull

    p = part.barycentres
    in_volume = scanner.measurement_volume.contains(config.to_scanner(p), scale=fov_scale)
    idx = np.flatnonzero(in_volume)
    ok = {}
    for name, c in device_centres(scanner, config).items():
        v = np.zeros(part.n_triangles, bool)
        if len(idx) >= 4:
            q = p[idx] - c[None]
            norm = np.linalg.norm(q, axis=1, keepdims=True)
            radius = norm.max() * 10.0 ** gamma
            flipped = q + 2.0 * (radius - norm) * q / norm
            hull = ConvexHull(np.vstack([flipped, np.zeros((1, 3))]))
            verts = hull.vertices[hull.vertices < len(idx)]
            v[idx[verts]] = True
        ok[name] = v
    if scanner.stereo:
        return ok["projector"] & ok["left"] & ok["right"]
    return ok["projector"] & (ok["left"] | ok["right"])
