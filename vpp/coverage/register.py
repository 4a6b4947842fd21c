"""Registration of a recorded point cloud to the part's mesh: point-to-plane ICP.

A real robot misses the nominal pose by a fraction of a millimetre, so recordings are registered
before labelling (paper eq. 2) and before the diagnosis compares them. ICP starts at the nominal
pose (the points taken to the part frame with the configured ``T_part_scanner``) and solves, per
iteration, the linearised point-to-plane problem

    min Σ w_i ((p_i + ω × (p_i − c) + t − q_i) · n_i)²

over the small rotation ω about the cloud's centroid c and the translation t, q_i being the closest
point of the mesh to p_i and n_i that triangle's normal. Pairs further than ``max_dist`` are
ignored, and of the rest those beyond 3 × the median distance (but never those within
:data:`TRIM_FLOOR_MM`), so that off-surface points (inter-reflection, fixtures) do not pull the
fit; and those where the cloud's own normal at p_i (:func:`point_normals`, the flattest axis of its
12 nearest neighbours) differs from n_i by more than :data:`NORMAL_DEG`, so that the table or a
clamp beside a wall's foot, within reach of the wall's plane on one side only, does not slide the
fit along the wall's normal. The unknowns are all in millimetres (ω is
solved as ω·r, the motion it gives at the cloud's radius r), and the normal equations are damped
(Levenberg–Marquardt, λ = 10⁻³ · trace(AᵀA)/6), so that directions the surface leaves
unconstrained (a plane seen alone lets the points slide) do not drift with the noise. The result is
the correction T_corr (part frame) with T_corr · p on the surface.

Why centred and scaled: rotating about the part's origin, 100–300 mm from the points, puts lever
arms of that size into the rotation's columns, so that trace(AᵀA) is the rotation's, λ outweighs
every translation, and a translation that only a few of the points' faces constrain (the step
faces across a stair's treads) moved by a percent of its error per iteration: the fit stopped at
0.37 mm of a 0.42 mm pose error, its steps under the tolerance (``benchmarks/RESULTS.md``,
"Registration against the twin's true pose error").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vpp.simulation.geometry import MeshDistance, closest_point_on_triangles
from vpp.simulation.linalg import transform
from vpp.simulation.part import Part


@dataclass(frozen=True)
class Registration:
    """ICP result: ``T`` (4, 4) correction in the part frame, ``rms`` of the inlier point-to-plane
    residuals (mm), ``inliers`` fraction, ``iterations``, ``converged``."""

    T: np.ndarray
    rms: float
    inliers: float
    iterations: int
    converged: bool

    @property
    def translation_mm(self) -> float:
        return float(np.linalg.norm(self.T[:3, 3]))

    @property
    def rotation_deg(self) -> float:
        c = np.clip((np.trace(self.T[:3, :3]) - 1) / 2, -1, 1)
        return float(np.degrees(np.arccos(c)))


DAMPING = 1e-3
#: Pairs within this of their face are never trimmed as outliers (ε_d of the labels, mm): once most
#: points lie on their planes the median residual is near zero, and 3 × the median would drop the
#: few points on the faces across the pose error, the only ones that show it.
TRIM_FLOOR_MM = 0.3
#: A pair counts only where the cloud's own normal at the point (:func:`point_normals`) is within
#: this of its triangle's (either sign): the table and the clamps beside a wall's foot lie within
#: ε_d of the wall's plane on one side only, and pulled the fit along the wall's normal by up to
#: a millimetre, a step a visit (``benchmarks/RESULTS.md``, session 25). Rusinkiewicz & Levoy,
#: "Efficient variants of the ICP algorithm" (2001), list it among the pair rejections.
NORMAL_DEG = 45.0


def point_normals(points: np.ndarray, k: int = 12, planarity: float = 0.1) -> np.ndarray:
    """(N, 3) unit normals of a point cloud (up to sign): the least principal axis of each point's
    ``k`` nearest neighbours; NaN where the neighbourhood is not flat (its least variance over
    ``planarity`` of the middle one) or too small."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, float)
    out = np.full(pts.shape, np.nan)
    if len(pts) < k:
        return out
    _, idx = cKDTree(pts).query(pts, k=k)
    nb = pts[idx] - pts[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb) / k
    lam, vec = np.linalg.eigh(cov)
    flat = lam[:, 0] <= planarity * np.maximum(lam[:, 1], 1e-18)
    out[flat] = vec[flat, :, 0]
    return out


def _rodrigues(w: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(w)
    if theta < 1e-15:
        return np.eye(3)
    k = w / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * (K @ K)


def icp(part: Part, points: np.ndarray, max_dist: float = 2.0, iterations: int = 60,
        tol: float = 1e-4, max_points: int = 20000, seed: int = 0,
        distance: MeshDistance | None = None, trim: float | None = 3.0, damping: float = DAMPING,
        centred: bool = True, normal_deg: float | None = NORMAL_DEG) -> Registration:
    """Register ``points`` (N, 3, part frame at the nominal pose) to the mesh (see module doc);
    ``trim``: pairs beyond that many times the median residual are left out (None: none, every
    pair within ``max_dist`` counts: a coarse pass, where most points may already lie on their
    planes and the few that show the error lie far beyond that median).

    ``centred=False`` is the fit before session 24: ω about the part's origin, unscaled, and the
    trim without its floor. Its damping all but freezes the directions few points constrain, so a
    recording at its true pose is hardly moved there, and a pose error there is hardly undone: the
    diagnosis keeps it, since its noise floor is the discrepancy of re-simulations registered the
    same way (the stair's, 0.88 with it, 2.25 centred), and its ``pose_error`` term models what
    registration leaves (:mod:`vpp.diagnosis.compare`)."""
    pts = np.asarray(points, float)
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(seed).choice(len(pts), max_points, replace=False)]
    md = distance or MeshDistance(part.vertices, part.triangles)
    if centred:
        centroid = pts.mean(axis=0) if len(pts) else np.zeros(3)
        # lever arm of ω about the centroid (≥ 1 mm: a cloud of one spot has no rotation to speak of)
        radius = max(float(np.linalg.norm(pts - centroid, axis=1).max()), 1.0) if len(pts) else 1.0
        lever = 1.0             # x[:3] is already the motion at the rim
    else:
        centroid, radius = np.zeros(3), 1.0
        lever = float(np.linalg.norm(pts, axis=1).max()) if len(pts) else 0.0   # ω about the origin
    floor = TRIM_FLOOR_MM if centred else 1e-4
    pn = point_normals(pts) if normal_deg is not None and centred else None
    cos_min = np.cos(np.radians(normal_deg)) if normal_deg is not None else 0.0
    T = np.eye(4)
    rms, inl, converged, it = np.inf, 0.0, False, 0
    for it in range(1, iterations + 1):
        p = transform(pts, T)
        d, tri = md.nearest(p, max_dist)
        ok = tri >= 0
        if ok.sum() < 6:
            break
        c = md.corners[tri[ok]]
        q = closest_point_on_triangles(p[ok], c[:, 0], c[:, 1], c[:, 2])
        n = part.normals[tri[ok]]
        r = np.einsum("ij,ij->i", q - p[ok], n)
        keep = np.abs(r) <= (max(trim * np.median(np.abs(r)), floor) if trim is not None else np.inf)
        if pn is not None:
            m = pn[ok]
            known = np.isfinite(m[:, 0])
            agree = np.abs(np.einsum("ij,ij->i", np.where(known[:, None], m, 0.0) @ T[:3, :3].T, n)) >= cos_min
            keep &= agree | ~known
        if keep.sum() < 6:
            break
        centre = T[:3, :3] @ centroid + T[:3, 3] if centred else np.zeros(3)  # where T has moved the centroid
        # unknowns in mm: ω·radius (the motion at the cloud's rim) and t
        A = np.concatenate([np.cross(p[ok][keep] - centre, n[keep]) / radius, n[keep]], axis=1)
        b = r[keep]
        # Damped normal equations: directions the surface does not constrain (sliding along a
        # plane) stay where the nominal pose put them instead of drifting with the noise.
        AtA = A.T @ A
        x = np.linalg.solve(AtA + damping * np.trace(AtA) / 6 * np.eye(6), A.T @ b)
        R = _rodrigues(x[:3] / radius)
        step = np.eye(4)
        step[:3, :3] = R
        step[:3, 3] = centre - R @ centre + x[3:]
        T = step @ T
        rms = float(np.sqrt(np.mean((b - A @ x) ** 2)))
        inl = float(keep.sum() / len(pts))
        # converged when the step moves no point by more than tol (mm): |ω| r_max + |t|
        if np.linalg.norm(x[:3]) * lever + np.linalg.norm(x[3:]) < tol:
            converged = True
            break
    return Registration(T, rms, inl, it, converged)


#: A registration leaving under this share of the points within ε_d of the surface is tried again
#: coarse to fine (:func:`icp_coarse_to_fine`).
COARSE_BELOW = 0.95
#: The coarse pass's reach (mm): a robot's hand–eye error of a few millimetres.
COARSE_MM = 8.0
COARSE_ITERATIONS = 60
#: the coarse pass's damping: the faces across a pose error may hold few of the points, and the
#: fine pass's damping would hold the fit back along that direction for many iterations
COARSE_DAMPING = 1e-6
#: points the coarse pass registers (drawn from the fine pass's)
COARSE_POINTS = 5000


def on_surface_share(distance: MeshDistance, points: np.ndarray, T: np.ndarray, eps_mm: float = 0.3) -> float:
    """Share of ``points`` that ``T`` puts within ``eps_mm`` of the mesh."""
    return float((distance.nearest(transform(points, T), eps_mm)[1] >= 0).mean()) if len(points) else 0.0


def icp_coarse_to_fine(part: Part, points: np.ndarray, max_points: int = 20000, seed: int = 0,
                       distance: MeshDistance | None = None, centred: bool = True) -> Registration:
    """:func:`icp`, and where it leaves under :data:`COARSE_BELOW` of the points within 0.3 mm of
    the surface, a coarse pass as well (pairs within :data:`COARSE_MM`, none trimmed by the
    median: most points may lie on their planes already, sliding, while the few that show a
    pose error of millimetres, on the faces across it, lie far beyond the median residual), then
    the fine pass from there (the coarse pass pairs every point, its normal agreeing or not: the
    few points that show an error of millimetres pair with faces beside theirs, which the normal
    test would drop); the one that puts more points on the surface is kept (by at least
    one point in a hundred: off-part points, a table, clamps, keep the fine one's share low
    either way), if it moves the points by no more than the coarse reach (rms). ``centred``: see
    :func:`icp`."""
    md = distance or MeshDistance(part.vertices, part.triangles)
    pts = np.asarray(points, float)
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(seed).choice(len(pts), max_points, replace=False)]
    fine = icp(part, pts, max_points=max_points, seed=seed, distance=md, centred=centred)
    score = on_surface_share(md, pts, fine.T)
    if score >= COARSE_BELOW or len(pts) < 6:
        return fine
    coarse = icp(part, pts, max_dist=COARSE_MM, iterations=COARSE_ITERATIONS, max_points=COARSE_POINTS, seed=seed,
                 distance=md, trim=None, damping=COARSE_DAMPING, centred=centred, normal_deg=None)
    again = icp(part, transform(pts, coarse.T), max_points=max_points, seed=seed, distance=md, centred=centred)
    T = again.T @ coarse.T
    # more than the coarse reach away is not a pose error of millimetres but another fit (a
    # recording of something else latched onto a like surface: one step of a stair for another)
    moved = float(np.sqrt(np.mean(np.sum((transform(pts, T) - pts) ** 2, axis=1))))
    if moved > COARSE_MM or on_surface_share(md, pts, T) < score + 0.01:
        return fine
    return Registration(T, again.rms, again.inliers, fine.iterations + coarse.iterations + again.iterations,
                        again.converged)
