"""Labels: which triangles a recording covered (paper eq. 2).

A theoretically visible triangle is covered when a recorded point lies within ε_d = 0.3 mm of it
(point-to-triangle distance), after the recording is registered to the mesh (ICP from the nominal
pose, :mod:`vpp.coverage.register`). :func:`covered_triangles` is the distance part: given points in
the part frame, the triangles within ε_d of at least one point.
"""

from __future__ import annotations

import numpy as np

from vpp.simulation.geometry import closest_point_on_triangles
from vpp.simulation.part import Part

EPS_D_MM = 0.3
#: a recording of fewer points is not refused as "not of this part" (:func:`register_points`)
FEW_POINTS = 100


def covered_triangles(part: Part, points: np.ndarray, eps_mm: float = EPS_D_MM,
                      chunk: int = 100_000, mask: np.ndarray | None = None) -> np.ndarray:
    """(T,) bool: triangles with at least one of ``points`` (N, 3, part frame) within ``eps_mm``.

    ``mask`` (T,) bool restricts the test to those triangles (the others come out False): callers
    that keep only theoretically visible ones save most of the work. Exact, in two steps: the
    nearest point to each triangle's barycentre decides most triangles at once (within eps of the
    barycentre: covered; further than eps + the triangle's largest barycentre-to-corner distance
    r: not); for the others, the (triangle, point) pairs within eps + r from two k-d trees
    (``sparse_distance_matrix``) get the exact point-to-triangle distance.
    """
    return covered_triangles_sets(part, [points], eps_mm, chunk, mask)[0]


def covered_triangles_sets(part: Part, point_sets, eps_mm: float = EPS_D_MM, chunk: int = 100_000,
                           mask: np.ndarray | None = None) -> list[np.ndarray]:
    """:func:`covered_triangles` of each of several point sets (the scans of one pose at several
    exposures, say); the triangles' geometry is gathered once."""
    from scipy.spatial import cKDTree

    sets = [np.asarray(p, float).reshape(-1, 3) for p in point_sets]
    out = np.zeros((len(sets), part.n_triangles), bool)
    tris = np.arange(part.n_triangles) if mask is None else np.flatnonzero(mask)
    if len(tris) == 0:
        return list(out)
    trees = [cKDTree(pts) if len(pts) else None for pts in sets]
    for s in range(0, len(tris), chunk):
        t = tris[s:s + chunk]
        corners = part.corners[t]
        centres = part.barycentres[t]
        reach = np.sqrt(((corners - centres[:, None]) ** 2).sum(axis=2).max(axis=1))
        for k, (pts, tree) in enumerate(zip(sets, trees)):
            if tree is None:
                continue
            d, _ = tree.query(centres, k=1, distance_upper_bound=eps_mm + reach.max())
            out[k, t[d <= eps_mm]] = True
            unsure = np.flatnonzero((d > eps_mm) & (d <= eps_mm + reach))
            if len(unsure) == 0:
                continue
            pairs = cKDTree(centres[unsure]).sparse_distance_matrix(tree, eps_mm + reach[unsure].max(),
                                                                     output_type="ndarray")
            i, j = unsure[pairs["i"]], pairs["j"]
            keep = pairs["v"] <= eps_mm + reach[i]
            i, j = i[keep], j[keep]
            if len(i) == 0:
                continue
            q = closest_point_on_triangles(pts[j], corners[i, 0], corners[i, 1], corners[i, 2])
            dq = q - pts[j]
            out[k, t[i[np.einsum("ij,ij->i", dq, dq) <= eps_mm ** 2]]] = True
    return list(out)


def label_recording(part: Part, scanner, recording, eps_mm: float = EPS_D_MM, register: bool = True,
                    strict: bool = True, distance=None):
    """Labels of a recording (simulated or real): (visible (T,), covered (T,), registration).

    ``covered`` is restricted to theoretically visible triangles, as in the paper. Raises
    RecordingError when the points do not overlap the part; with ``strict=False`` (simulated
    recordings, whose pose is known) such a recording is labelled at its nominal pose instead: a
    scan that caught only the table and none of the glossy part is a real outcome, coverage 0.
    ``distance``: the part's :class:`vpp.coverage.register.MeshDistance`, to reuse over recordings.
    """
    from vpp.coverage.visibility import visible
    from vpp.simulation.linalg import transform

    pts = recording.points_in_part()
    if len(pts) == 0:  # a scan that acquired nothing (a real recording file is never empty)
        vis = visible(part, scanner, recording.config)
        return vis, np.zeros(part.n_triangles, bool), None
    reg = register_points(part, pts, strict, recording.source, distance=distance) if register else None
    if reg is not None:
        pts = transform(pts, reg.T)
    vis = visible(part, scanner, recording.config)
    cov = covered_triangles(part, pts, eps_mm, mask=vis)
    return vis, cov, reg


def units_hint(points: np.ndarray, part: Part) -> str:
    """"; …in metres?" when a cloud of points spans under a hundredth of the part (a recording
    exported in metres); "; …in inches or metres?" when it spans over ten times the part (a mesh
    in inches, or a part too small by its unit), else ""."""
    p = np.asarray(points, float).reshape(-1, 3)
    if len(p) < 10:
        return ""
    span, size = float(np.linalg.norm(np.ptp(p, axis=0))), float(np.linalg.norm(np.ptp(part.vertices, axis=0)))
    if 0 < span < 0.01 * size:
        return (f"; its points span {span:.3g} mm where the part spans {size:.0f} mm: exported in metres? "
                "(points.ply is in mm)")
    if span > 10 * size > 0:
        mesh = not part.source.lower().endswith((".step", ".stp"))
        return (f"; its points span {span:.4g} mm where the part spans {size:.3g} mm: "
                + ("the mesh in inches or metres? (a mesh carries no unit and is read in mm)" if mesh else
                   "points in another unit? (points.ply is in mm)"))
    return ""


def register_points(part: Part, pts: np.ndarray, strict: bool = True, source: str = "", distance=None,
                    max_points: int = 20000):
    """ICP of recorded points (part frame at the nominal pose) to the mesh: the registration, or
    None when the points do not overlap the part and ``strict=False`` or they are fewer than
    :data:`FEW_POINTS` (see :func:`label_recording`; RecordingError otherwise;
    ``distance``: a :class:`vpp.coverage.register.MeshDistance` of the part to reuse; ICP runs on
    ``max_points`` of the points, drawn at random)."""
    from vpp.coverage.register import icp, icp_coarse_to_fine
    from vpp.errors import RecordingError

    # a recording made elsewhere (``strict``) may miss its nominal pose by millimetres (a
    # hand–eye calibration off): coarse to fine where the fine ICP leaves points off the surface;
    # the twin's own scans miss by under a millimetre, the fine ICP's reach
    reg = (icp_coarse_to_fine(part, pts, distance=distance, max_points=max_points) if strict else
           icp(part, pts, distance=distance, max_points=max_points))
    # Points off the part (the table, fixtures) are normal; a recording none of whose points lie
    # near the part at the nominal pose is not of this part, or not at this pose. One of a few
    # points shows neither: a glossy part seen at the wrong angle or exposure acquires next to
    # nothing, an outcome, labelled at its config's pose.
    if reg.inliers * min(len(pts), max_points) < min(50, 0.5 * len(pts)):
        if not strict or len(pts) < FEW_POINTS:
            return None
        raise RecordingError(f"{source}: the recorded points do not overlap the part "
                             f"(only {reg.inliers:.1%} lie within 2 mm of its surface at the nominal pose)"
                             + units_hint(pts, part))
    return reg
