"""Robot reachability: can a UR5e carrying the scanner stand where a candidate pose asks?

The robot is a Universal Robots UR5e, described by its standard Denavit–Hartenberg parameters
(link transform ``A_i = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)``), converted to millimetres:

==========  ========  =======  =======  ===========
joint       a [mm]    d [mm]   α [rad]  limit [deg]
==========  ========  =======  =======  ===========
1 base         0       162.5    π/2       ±360
2 shoulder  −425.0       0       0        ±360
3 elbow     −392.2       0       0        ±180
4 wrist 1      0       133.3    π/2       ±360
5 wrist 2      0        99.7   −π/2       ±360
6 wrist 3      0        99.6     0        ±360
==========  ========  =======  =======  ===========

Sources. DH table: Universal Robots, "Parameters for calculations of kinematics and dynamics"
(support article 45257, valid for e-Series software 5.1), UR5e rows, checked against a stored copy of the
page. Working range: the UR5e technical specifications / user manual (e-Series, v5.8) give ±360°
for every joint. The elbow's range is nonetheless physically about ±180°, because the shoulder
lift link gets in the way beyond that; Universal Robots' own ROS 2 description
(``Universal_Robots_ROS2_Description/config/ur5e/joint_limits.yaml``) limits the elbow to ±π for
this reason, and so does this module.

Frames (all 4x4 rigid, mm, ``T_a_b`` maps frame-b coordinates into frame a):

- base: the UR base frame (z up along joint 1, origin on the mounting flange's face plane as in
  the DH table; at q = 0 the arm lies stretched along base −x).
- flange: the DH frame 6, the tool flange (z out of the flange face).
- scanner: the scanner frame of DESIGN.md (origin at the projector's centre, +z towards the part),
  mounted rigidly on the flange by ``T_flange_scanner``.
- part: the part frame, placed in the cell by ``T_base_part``.

A candidate pose ``T_part_scanner`` therefore asks the flange for
``T_base_flange = T_base_part · T_part_scanner · T_flange_scanner⁻¹``.

Closed form at q = 0 (derived from the table; the tests check FK against it): the flange sits at
``(a2 + a3, −(d4 + d6), d1 − d5) = (−817.2, −232.9, 62.8)`` mm with axes x6 = x0, y6 = z0,
z6 = −y0. With q1 = q5 = 0 the arm is planar and the flange position is
``x = a2 c2 + a3 c23 + d5 s234``, ``y = −(d4 + d6)``, ``z = d1 + a2 s2 + a3 s23 − d5 c234``.

Inverse kinematics is solved by IPOPT (through casadi) as a bound-constrained least-squares
problem on the pose error, from a few seeds: the seed the caller gives, and the branches of the
UR's analytic solution (Hawkins 2013, "Analytic inverse kinematics for the Universal Robots
UR-5/UR-10 arms"; shoulder left/right × wrist up/down × elbow up/down), ordered by their distance
to the reference configuration. The analytic branches are only seeds: IPOPT is what enforces the
joint limits (the ±360° joints are shifted by 2π to the representative nearest the reference)
and what the acceptance test (position error ≤ 0.01 mm, rotation error ≤ 0.01°) is applied to.
A cheap necessary condition (the wrist centre within the arm's annulus around the shoulder)
rejects far targets before any solve. A solution is accepted only where the link capsules
stay :data:`TABLE_CLEARANCE_MM` above the table (the base's mounting plane, z = 0) and, where the
robot knows the part (:meth:`Robot.avoiding`; the planner attaches it), where the arm's links stay
:data:`LINK_CLEARANCE_MM` clear of the part (:func:`links_clear_of`, the capsules of
:data:`LINKS`), and where the arm is clear of itself and of its scanner's body
(:func:`self_collisions`, the pairs :data:`SELF_PAIRS`, :data:`SELF_CLEARANCE_MM` apart); a
solution failing any is no solution, and IK tries the other branches. The scanner body is
checked against the part by the candidates themselves
(:func:`vpp.planning.candidates.body_collides`), so the last link (wrist 3) and the scanner are
not checked against the part here.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.spatial import cKDTree

from vpp.simulation.geometry import closest_point_on_triangles

# --- the UR5e ---------------------------------------------------------------------------------

#: Standard DH parameters of the UR5e in mm / rad (Universal Robots support article 45257).
UR5E_A_MM = np.array([0.0, -425.0, -392.2, 0.0, 0.0, 0.0])
UR5E_D_MM = np.array([162.5, 0.0, 0.0, 133.3, 99.7, 99.6])
UR5E_ALPHA = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])

#: Joint limits, rad: ±360° except the elbow, physically ±180° (see the module docstring).
UR5E_LIMITS = np.array([[-2 * math.pi, 2 * math.pi]] * 2 + [[-math.pi, math.pi]]
                       + [[-2 * math.pi, 2 * math.pi]] * 3)

#: A scanning posture: turned towards base +x (the part), upper arm up, forearm forward, flange
#: pointing down (base −z); the flange is then at about (491.9, 133.3, 487.9) mm.
Q_HOME = np.array([math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])

POSITION_TOL_MM = 0.01
ROTATION_TOL_DEG = 0.01

#: The arm's link capsules (:data:`LINKS`: the housings and tubes, radius included) must stay
#: this far above the table, the base's mounting plane z = 0: a solution that puts the elbow
#: housing through the table is no solution, and IK tries the other branches. The same margin
#: as against the part (:data:`LINK_CLEARANCE_MM`).
TABLE_CLEARANCE_MM = 10.0


#: What :func:`is_rigid` asks of a transform, for messages.
RIGID = "its rotation must be orthonormal with determinant +1, its last row 0 0 0 1"


def is_rigid(T: np.ndarray) -> bool:
    """A finite 4x4 ``T`` is a rigid transform (:data:`RIGID`, to 1e-6)."""
    R = T[:3, :3]
    return bool(np.abs(R.T @ R - np.eye(3)).max() <= 1e-6 and np.linalg.det(R) > 0
                and np.abs(T[3] - [0, 0, 0, 1]).max() <= 1e-12)


def joint_origins(q: np.ndarray) -> np.ndarray:
    """(6, 3) base-frame origins of DH frames 1–6 (shoulder, elbow, wrist 1–3, flange), mm."""
    return joint_frames(q)[:, :3, 3]


def table_gaps(q: np.ndarray) -> np.ndarray:
    """(6,) heights (mm) of the lowest point of each link capsule of :data:`LINKS` above the
    table z = 0: its axis's lower end less its radius (a capsule's lowest point lies below the
    lower end of its axis)."""
    return table_gaps_of(link_segments(q))


def table_gaps_of(segments: np.ndarray) -> np.ndarray:
    """:func:`table_gaps` from the link segments (:func:`link_segments`) already computed."""
    return segments[..., 2].min(axis=-1) - LINK_RADII_MM


def clear_of_table(q: np.ndarray, clearance_mm: float = TABLE_CLEARANCE_MM) -> bool:
    """Every link capsule of :data:`LINKS` (shoulder to wrist 2, radii included) at least
    ``clearance_mm`` above the table, z = 0 (:func:`table_gaps`). Wrist 3 and the flange sit
    in the scanner's mount, whose body the candidates check against the table themselves
    (:func:`vpp.planning.candidates.body_collides`)."""
    return bool(np.all(table_gaps(q) >= clearance_mm))


# --- the arm's links against the part ---------------------------------------------------------

#: Offsets (mm) of the physical upper arm and forearm from the DH plane (the plane of DH frames
#: 1–3 origins, normal to the parallel joint 2–4 axes), along those axes (DH z1 = z2 = z3, towards
#: wrist 1): the upper arm runs 138 mm out along the shoulder axis, the forearm comes back to
#: 7 mm, and the wrist 1 housing carries on to d4 = 133.3 mm where the wrist 2 axis is. Source:
#: Universal Robots' ROS 2 description, ``Universal_Robots_ROS2_Description/config/ur5e/
#: physical_parameters.yaml`` (``shoulder_offset: 0.138``, ``elbow_offset: 0.007``, "measured
#: from model").
UR5E_SHOULDER_OFFSET_MM = 138.0
UR5E_ELBOW_OFFSET_MM = 7.0

#: The UR5e's links as capsules (name, radius mm), in the order of :func:`link_segments`, whose
#: docstring gives the segments. Radii: the collision spheres NVIDIA fitted to Universal Robots'
#: UR5e collision meshes (cuRobo, ``src/curobo/content/configs/robot/ur5e.yml``): shoulder and
#: elbow housings 0.076–0.078 m at the upper arm's ends (75 mm here: the housings are cylinders
#: that those end spheres round off), the upper arm tube 0.061–0.062 m, the forearm tube
#: 0.056–0.057 m, the wrist 1 and wrist 2 housings 0.045–0.047 m. Wrist 3 (0.043 m, from the
#: wrist 3 axis point to the flange) and the scanner are not checked here: the scanner's body box
#: is checked against the part by the candidates (:func:`vpp.planning.candidates.body_collides`).
LINKS = (("shoulder", 75.0), ("upper arm", 62.0), ("elbow", 75.0), ("forearm", 57.0),
         ("wrist 1", 47.0), ("wrist 2", 47.0))
LINK_NAMES = tuple(n for n, _ in LINKS)
LINK_RADII_MM = np.array([r for _, r in LINKS])

#: A link's capsule must stay this far from the part (mm, beyond its radius): a margin for what
#: capsules do not model (the housings' covers, cables) and for a part placed by hand on the table.
LINK_CLEARANCE_MM = 10.0

#: spacing (mm) of the points along a link's axis whose neighbours in the part's k-d trees are
#: the triangles tested exactly (see :class:`Obstacle`)
_AXIS_STEP_MM = 10.0


def joint_frames(q: np.ndarray) -> np.ndarray:
    """(6, 4, 4) base-frame DH frames 1–6 (``T_base_i``) of joint angles q (6,), mm; (N, 6, 4, 4)
    for (N, 6) joint angles."""
    q = np.asarray(q, float)
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4))
    out = []
    for i in range(6):
        T = T @ _dh(q[..., i], UR5E_D_MM[i], UR5E_A_MM[i], UR5E_ALPHA[i])
        out.append(T)
    return np.stack(out, axis=-3)


def link_segments(q: np.ndarray) -> np.ndarray:
    """(6, 2, 3) base-frame axes (start, end; mm) of the link capsules :data:`LINKS` ((N, 6, 2, 3)
    for (N, 6) joint angles).

    Consecutive DH origins are not the physical links: DH frames 1–3 (shoulder, elbow, wrist 1)
    lie in one plane through the base axis, while the UR5e's upper arm is offset from it by
    :data:`UR5E_SHOULDER_OFFSET_MM` along the shoulder axis z1 and its forearm by
    :data:`UR5E_ELBOW_OFFSET_MM`; d4 = 133.3 mm is the net offset of the wrist 2 axis. With P_i
    the origin of DH frame i, s = 138, e = 7 (mm) and z1 the shared axis of joints 2–4:

    ==========  ==================  ===================  ======================================
    link        from                to                   what
    ==========  ==================  ===================  ======================================
    shoulder    P1                  P1 + s z1            joint 2 housing, along its axis
    upper arm   P1 + s z1           P2 + s z1            tube from the shoulder to the elbow
    elbow       P2 + e z1           P2 + s z1            joint 3 housing, along its axis
    forearm     P2 + e z1           P3 + e z1            tube from the elbow to wrist 1
    wrist 1     P3 + e z1           P4 = P3 + d4 z1      joint 4 housing, along its axis
    wrist 2     P4                  P5 = P4 + d5 z4      joint 5 housing, along its axis
    ==========  ==================  ===================  ======================================

    Not modelled: the base (fixed, below the shoulder), wrist 3 (P5 to the flange P6, inside the
    scanner's mount) and the scanner, whose body the candidates check.
    """
    return segments_of_frames(joint_frames(np.asarray(q, float)))


def segments_of_frames(F: np.ndarray) -> np.ndarray:
    """:func:`link_segments` from the DH frames (:func:`joint_frames`) already computed."""
    P = [F[..., i, :3, 3] for i in range(5)]          # P[0] = P1 ... P[4] = P5
    z1 = F[..., 0, :3, 2]
    s, e = UR5E_SHOULDER_OFFSET_MM * z1, UR5E_ELBOW_OFFSET_MM * z1
    ends = [(P[0], P[0] + s), (P[0] + s, P[1] + s), (P[1] + e, P[1] + s),
            (P[1] + e, P[2] + e), (P[2] + e, P[3]), (P[3], P[4])]
    return np.stack([np.stack(pair, axis=-2) for pair in ends], axis=-3)


# --- the arm against itself and its scanner ----------------------------------------------------

#: The UR5e's fixed base housing as a capsule on the base axis, from the mounting plane to the
#: shoulder (DH origin 1): radius 75 mm, the base's Ø 149 mm footprint (UR5e technical
#: specifications).
BASE_RADIUS_MM = 75.0

#: Pairs of the arm's parts that can meet, checked by :func:`self_gaps`: the links of
#: :data:`LINKS`, ``"base"`` (:data:`BASE_RADIUS_MM`) and ``"scanner"`` (its body box,
#: :data:`vpp.planning.candidates.BODY_MIN` … ``BODY_MAX`` in the scanner frame). The link pairs
#: are those cuRobo's UR5e configuration checks (``self_collision_ignore`` in
#: ``src/curobo/content/configs/robot/ur5e.yml``: the shoulder link against the forearm and the
#: wrists, the upper arm, elbow housing included, against the wrists), the base against what
#: swings past it, and the scanner against every part of the arm but wrist 2 and 3, which carry
#: it (its mount sits on wrist 3, and wrist 2's housing lies in a plane 2.6 mm behind the box's
#: back whatever the joints: not a pair that can move into each other). Not checked: neighbours,
#: which touch at their joint by construction, and pairs the joints' geometry keeps apart
#: (the upper arm and forearm tubes, 131 mm apart along the elbow axis against radii of 119 mm).
SELF_PAIRS = (("shoulder", "forearm"), ("shoulder", "wrist 1"), ("shoulder", "wrist 2"),
              ("upper arm", "wrist 1"), ("upper arm", "wrist 2"), ("elbow", "wrist 1"), ("elbow", "wrist 2"),
              ("base", "elbow"), ("base", "forearm"), ("base", "wrist 1"), ("base", "wrist 2"),
              ("scanner", "base"), ("scanner", "shoulder"), ("scanner", "upper arm"), ("scanner", "elbow"),
              ("scanner", "forearm"), ("scanner", "wrist 1"))

#: Two parts of the arm (or the arm and its scanner) must stay this far apart (mm, beyond the
#: capsules' radii): cuRobo's collision-sphere buffer for the UR5e (0.005 m), the capsules'
#: radii already being those of its spheres.
SELF_CLEARANCE_MM = 5.0


def segment_box_distance(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exact distances (S,) between the segments p0–p1 ((S, 3) each, mm) and the axis-aligned
    box [lo, hi] ((3,) each); 0 where a segment enters the box.

    The squared distance of the point p0 + t (p1 − p0) to the box is a convex piecewise quadratic
    in t, whose pieces change where a coordinate crosses one of the box's six planes: between two
    such crossings the coordinates outside their slab stay the same, the quadratic is theirs, and
    its minimum on the piece is its stationary point clipped to it. The least of those and of the
    pieces' ends is the distance."""
    p0, p1 = np.atleast_2d(np.asarray(p0, float)), np.atleast_2d(np.asarray(p1, float))
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    d = p1 - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.concatenate([(lo - p0) / d, (hi - p0) / d], axis=1)             # (S, 6)
    cross = np.where(np.isfinite(cross), np.clip(cross, 0.0, 1.0), 0.0)
    ends = np.sort(np.concatenate([np.zeros((len(d), 1)), np.ones((len(d), 1)), cross], axis=1), axis=1)
    a, b = ends[:, :-1], ends[:, 1:]                                                # (S, 7) pieces
    mid = p0[:, None] + ((a + b) / 2)[..., None] * d[:, None]
    low, high = mid < lo, mid > hi
    bound = np.where(low, lo, np.where(high, hi, 0.0))
    out = low | high                                                                # (S, 7, 3)
    num = -np.sum(out * d[:, None] * (p0[:, None] - bound), axis=-1)
    den = np.sum(out * d[:, None] ** 2, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        stationary = np.where(den > 0, np.clip(num / np.where(den > 0, den, 1.0), a, b), a)
    t = np.concatenate([ends, stationary], axis=1)
    pts = p0[:, None] + t[..., None] * d[:, None]
    return np.linalg.norm(pts - np.clip(pts, lo, hi), axis=-1).min(axis=1)


#: Wrist 3 as a mount meets it: radius 45 mm (cuRobo's wrist 3 sphere, 0.043 m, and 2 mm), around
#: the flange axis from wrist 2's axis (d6 = 99.6 mm behind the flange face) to the face.
WRIST3_RADIUS_MM = 45.0


def mount_overlap(T_flange_scanner: np.ndarray | None = None) -> float:
    """How far (mm) the scanner's body box (:data:`vpp.planning.candidates.BODY_MIN` …
    ``BODY_MAX`` in the scanner frame), mounted by ``T_flange_scanner`` (default
    :data:`DEFAULT_T_FLANGE_SCANNER`), reaches into wrist 3; 0 where it stays clear. Wrist 3 is a
    capsule of :data:`WRIST3_RADIUS_MM` whose axis runs from wrist 2's axis to one radius behind
    the flange face, so that it ends flat-ish at the face and a housing resting on the face is
    clear. A positive overlap means the mount and the body the planner assumes disagree: the
    joints would be for a scanner that cannot be mounted so."""
    from vpp.planning.candidates import BODY_MAX, BODY_MIN

    T = DEFAULT_T_FLANGE_SCANNER if T_flange_scanner is None else np.asarray(T_flange_scanner, float)
    axis = np.array([[0.0, 0.0, -UR5E_D_MM[5]], [0.0, 0.0, -WRIST3_RADIUS_MM]])    # flange frame
    T_sf = _inv(T)
    a = axis @ T_sf[:3, :3].T + T_sf[:3, 3]                                        # scanner frame
    gap = float(segment_box_distance(a[0], a[1], BODY_MIN, BODY_MAX)[0])
    return max(0.0, WRIST3_RADIUS_MM - gap)


def self_gaps_batch(qs: np.ndarray, T_flange_scanner: np.ndarray | None = None) -> np.ndarray:
    """(N, len(:data:`SELF_PAIRS`)) gaps of :func:`self_gaps` for N configurations (N, 6), in the
    order of :data:`SELF_PAIRS`."""
    F = joint_frames(np.asarray(qs, float).reshape(-1, 6))          # (N, 6, 4, 4)
    return self_gaps_of(F, segments_of_frames(F), T_flange_scanner)


def self_gaps_of(F: np.ndarray, links: np.ndarray, T_flange_scanner: np.ndarray | None = None) -> np.ndarray:
    """:func:`self_gaps_batch` from the DH frames F (N, 6, 4, 4) and link segments (N, 6, 2, 3)
    already computed."""
    from vpp.planning.candidates import BODY_MAX, BODY_MIN

    n = len(F)
    seg = {name: links[:, i] for i, name in enumerate(LINK_NAMES)}
    seg["base"] = np.broadcast_to(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, UR5E_D_MM[0]]]), (n, 2, 3))
    radius = dict(zip(LINK_NAMES, LINK_RADII_MM)) | {"base": BASE_RADIUS_MM}
    T_fs = DEFAULT_T_FLANGE_SCANNER if T_flange_scanner is None else np.asarray(T_flange_scanner, float)
    T_bs = F[:, 5] @ T_fs                                        # scanner in the base frame
    R, t = T_bs[:, :3, :3], T_bs[:, :3, 3]
    out = np.empty((n, len(SELF_PAIRS)))
    for k, (a, b) in enumerate(SELF_PAIRS):
        if a == "scanner":                                       # base → scanner frame: Rᵀ (x − t)
            s = np.einsum("nji,nkj->nki", R, seg[b] - t[:, None])
            out[:, k] = segment_box_distance(s[:, 0], s[:, 1], BODY_MIN, BODY_MAX) - radius[b]
        else:
            out[:, k] = (_segment_segment_distance(seg[a][:, 0], seg[a][:, 1], seg[b][:, 0], seg[b][:, 1])
                         - radius[a] - radius[b])
    return out


def self_gaps(q: np.ndarray, T_flange_scanner: np.ndarray | None = None) -> dict[tuple[str, str], float]:
    """The gap (mm: the distance between the two surfaces, negative where they overlap) of each
    pair of :data:`SELF_PAIRS` in configuration q (6,): capsules by their axes' distance less
    both radii, the scanner's body box (mounted by ``T_flange_scanner``, default
    :data:`DEFAULT_T_FLANGE_SCANNER`) by the distance of a capsule's axis to the box less its
    radius (0 inside, so a capsule entering the box reads −radius at most)."""
    return {pair: float(g) for pair, g in zip(SELF_PAIRS, self_gaps_batch(q, T_flange_scanner)[0])}


def self_collisions(q: np.ndarray, T_flange_scanner: np.ndarray | None = None,
                    clearance_mm: float = SELF_CLEARANCE_MM) -> list[str]:
    """The pairs of :data:`SELF_PAIRS` (``"shoulder / forearm"``, …) of configuration q that
    come within ``clearance_mm`` of each other (:func:`self_gaps`): the arm folded into itself,
    or its scanner swung into it."""
    return [f"{a} / {b}" for (a, b), g in self_gaps(q, T_flange_scanner).items() if g < clearance_mm]


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _segment_segment_distance(p0, p1, a, b):
    """Distances (M,) between the segments p0–p1 (not degenerate) and a–b (degenerate ones are
    points), each (3,) or (M, 3), broadcast. Ericson, Real-Time Collision Detection §5.1.9."""
    p0, p1, a, b = np.broadcast_arrays(*(np.asarray(x, float) for x in (p0, p1, a, b)))
    d1, d2, r = p1 - p0, b - a, p0 - a
    aa = _dot(d1, d1)
    e, f, c, bb = _dot(d2, d2), _dot(d2, r), _dot(r, d1), _dot(d2, d1)
    point = e <= 1e-18 * aa                    # a degenerate edge: the distance to a point
    denom = aa * e - bb * bb
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-12 * aa * e, np.clip((bb * f - c * e) / denom, 0, 1), 0.0)
        t = np.where(point, 0.0, (bb * s + f) / np.where(point, 1.0, e))
    low, high = (t < 0) | point, t > 1
    s = np.where(low, np.clip(-c / aa, 0, 1), np.where(high, np.clip((bb - c) / aa, 0, 1), s))
    t = np.clip(t, 0, 1)
    return np.linalg.norm((p0 + s[..., None] * d1) - (a + t[..., None] * d2), axis=-1)


def _inside(x, A, B, C, n):
    """Whether the points x (M, 3), in the planes of triangles ABC (normals n, unnormalised), are
    inside them (degenerate triangles: never)."""
    return ((_dot(np.cross(B - A, x - A), n) >= 0) & (_dot(np.cross(C - B, x - B), n) >= 0)
            & (_dot(np.cross(A - C, x - C), n) >= 0) & (_dot(n, n) > 1e-18))


def _point_triangle_distance(p, A, B, C):
    """Distances (M,) from the point p (3,) to triangles ABC ((M, 3) each; degenerate ones
    allowed: the nearest of their edges)."""
    P = np.broadcast_to(p, A.shape)
    return np.linalg.norm(closest_point_on_triangles(P, A, B, C) - P, axis=1)


def segment_triangle_distance(p0, p1, tri: np.ndarray) -> np.ndarray:
    """Exact distances (M,) between the segment p0–p1 ((3,) each, mm) and triangles ``tri``
    (M, 3, 3); a triangle whose corners coincide is a point.

    Zero where the segment crosses a triangle; otherwise the closest pair of two convex sets
    has a point on the boundary of one of them (two interior points closest would make the
    segment parallel to the plane, where sliding along it to an end or an edge keeps the
    distance), so the distance is the least of the segment's ends to the triangle and the
    segment to the triangle's three edges."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    A, B, C = tri[:, 0], tri[:, 1], tri[:, 2]
    d = np.minimum(_point_triangle_distance(p0, A, B, C), _point_triangle_distance(p1, A, B, C))
    for a, b in ((A, B), (B, C), (C, A)):
        d = np.minimum(d, _segment_segment_distance(p0, p1, a, b))
    n = np.cross(B - A, C - A)
    s0, s1 = _dot(p0 - A, n), _dot(p1 - A, n)
    cross = (s0 * s1 < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(cross, s0 / (s0 - s1), 0.0)
    x = p0 + u[:, None] * (p1 - p0)
    return np.where(cross & _inside(x, A, B, C, n), 0.0, d)


class Obstacle:
    """What the links must stay clear of: triangles (a part's mesh) and points, in a frame of
    their own (the part frame, for :meth:`Robot.avoiding`), for exact distance tests.

    Each triangle is bounded by the sphere about its barycentre through its farthest corner.
    Triangles are grouped by that radius (powers of two from 1 mm), each group's barycentres in a
    k-d tree. A segment within D of a triangle of radius ≤ R has that barycentre within D + R of
    it, so within √((D + R)² + (h/2)²) of one of the points spaced h = 10 mm along it (ends
    included): the trees give those triangles, and :func:`segment_triangle_distance` decides
    exactly. Before that a barycentre nearer than D to one of the points (it lies on the part)
    settles a collision at once, and a segment whose box, grown by D, misses the part's box is
    clear at once. No sampling error: the answer is the exact distance against D.

    A closed mesh is a solid (``solid``): a segment farther than D from every triangle is either
    wholly outside or wholly inside it, and one of its ends is tested (:meth:`contains`, the
    parity of a vertical ray's crossings). An open mesh (:meth:`from_mesh`: an edge not shared by
    exactly two triangles) and points have no inside: only their surface counts.
    """

    def __init__(self, triangles: np.ndarray, solid: bool = True):
        tri = np.asarray(triangles, float)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3):
            raise ValueError(f"Obstacle: triangles must have shape (M, 3, 3), got {tri.shape}")
        if not np.all(np.isfinite(tri)):
            raise ValueError("Obstacle: triangles have NaN or infinite coordinates")
        self.triangles = tri
        self.solid = bool(solid)
        self.n = len(tri)
        self.lo = tri.reshape(-1, 3).min(axis=0) if self.n else np.full(3, np.inf)
        self.hi = tri.reshape(-1, 3).max(axis=0) if self.n else np.full(3, -np.inf)
        centre = tri.mean(axis=1)
        radius = np.linalg.norm(tri - centre[:, None], axis=2).max(axis=1) if self.n else np.zeros(0)
        group = np.ceil(np.log2(np.maximum(radius, 1.0))).astype(int)
        self._groups = []
        for g in np.unique(group):
            idx = np.flatnonzero(group == g)
            self._groups.append((cKDTree(centre[idx]), float(radius[idx].max()), idx))
        # the same groups in plan (x, y), for the vertical rays of contains()
        self._columns = ([(cKDTree(centre[idx, :2]), R, idx) for _, R, idx in self._groups]
                         if self.solid else [])

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the points (N, 3) are inside the mesh (odd number of triangles crossed by
        the ray from each straight up, +z); always False for points (``solid`` False)."""
        pts = np.asarray(points, float).reshape(-1, 3)
        out = np.zeros(len(pts), bool)
        if not self.solid or not self.n:
            return out
        for i, p in enumerate(pts):
            if np.any(p < self.lo) or np.any(p > self.hi):
                continue
            # off the grid of a mesh's exact coordinates, so the ray meets no edge or vertex
            x, y = p[0] + 1.23e-7, p[1] + 3.71e-7
            crossings = 0
            for tree, R, idx in self._columns:
                cand = idx[np.asarray(tree.query_ball_point((x, y), R), int)]
                if not len(cand):
                    continue
                t = self.triangles[cand]
                a, b, c = t[:, 0], t[:, 1], t[:, 2]
                det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
                keep = np.abs(det) > 1e-12          # triangles seen edge-on from above: not crossed
                with np.errstate(divide="ignore", invalid="ignore"):
                    u = ((x - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (y - a[:, 1])) / det
                    v = ((b[:, 0] - a[:, 0]) * (y - a[:, 1]) - (x - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
                    z = a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2])
                    crossings += int(np.count_nonzero(keep & (u > 0) & (v > 0) & (u + v < 1) & (z > p[2])))
            out[i] = crossings % 2 == 1
        return out

    @classmethod
    def from_mesh(cls, vertices: np.ndarray, triangles: np.ndarray) -> "Obstacle":
        """From a mesh's (V, 3) vertices (mm) and (M, 3) vertex indices; a solid where the mesh
        is closed (every edge shared by exactly two triangles)."""
        v, t = np.asarray(vertices, float), np.asarray(triangles)
        if v.ndim != 2 or v.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3:
            raise ValueError(f"Obstacle.from_mesh: vertices (V, 3) and triangles (M, 3) expected, "
                             f"got {v.shape} and {t.shape}")
        e = np.sort(t[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).astype(np.int64), axis=1)
        _, counts = np.unique(e[:, 0] * max(len(v), 1) + e[:, 1], return_counts=True)
        return cls(v[t], solid=bool(len(t)) and bool(np.all(counts == 2)))

    @classmethod
    def from_points(cls, points: np.ndarray) -> "Obstacle":
        """From (N, 3) points (mm), each a triangle of one point."""
        p = np.asarray(points, float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"Obstacle.from_points: points must have shape (N, 3), got {p.shape}")
        return cls(np.repeat(p[:, None], 3, axis=1), solid=False)

    def surface_lower_bounds(self, segments: np.ndarray, upto: float | None = None) -> np.ndarray:
        """(K,) lower bounds (mm) on the distances from segments (K, 2, 3) to every triangle, in
        one k-d tree query per group for all of them: with M + 1 points along each, spaced
        h ≤ :data:`_AXIS_STEP_MM`, every point of a segment lies within h/2 of one, which lies d
        from its nearest barycentre of a group of radius ≤ R, so no triangle of the group is
        nearer than d − R − h/2. ∞ without triangles. (A bound, not the distance: where it is
        under a clearance, :meth:`within` decides exactly.) ``upto``: bounds of ``upto`` or more
        may read ∞ (the trees then stop searching there: far faster for segments far away)."""
        seg = np.asarray(segments, float).reshape(-1, 2, 3)
        if not self.n or not len(seg):
            return np.full(len(seg), np.inf)
        length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
        m = max(1, int(np.ceil(length.max() / _AXIS_STEP_MM)))
        t = np.linspace(0.0, 1.0, m + 1)[None, :, None]
        pts = (seg[:, :1] + t * (seg[:, 1:] - seg[:, :1])).reshape(-1, 3)
        out = np.full(len(seg), np.inf)
        for tree, R, _ in self._groups:
            cut = np.inf if upto is None else float(upto) + R + _AXIS_STEP_MM
            d, _ = tree.query(pts, k=1, distance_upper_bound=cut)
            out = np.minimum(out, d.reshape(len(seg), m + 1).min(axis=1) - R - length / m / 2)
        return np.maximum(out, 0.0)

    def within(self, segments: np.ndarray, distances, surface_only: bool = False) -> np.ndarray:
        """(K,) bool: some triangle or point is nearer than ``distances[k]`` (mm) to segment k of
        ``segments`` (K, 2, 3) (in this obstacle's frame), or, unless ``surface_only``, the
        segment lies inside the solid."""
        seg = np.asarray(segments, float)
        D = np.broadcast_to(np.asarray(distances, float), (len(seg),))
        out = np.zeros(len(seg), bool)
        for k, ((p0, p1), dk) in enumerate(zip(seg, D)):
            if not self.n or np.any(np.minimum(p0, p1) - dk > self.hi) or np.any(np.maximum(p0, p1) + dk < self.lo):
                continue
            m = max(1, int(math.ceil(np.linalg.norm(p1 - p0) / _AXIS_STEP_MM)))
            h = np.linalg.norm(p1 - p0) / m
            pts = p0 + np.linspace(0.0, 1.0, m + 1)[:, None] * (p1 - p0)
            if any(np.any(tree.query(pts, k=1, distance_upper_bound=dk)[0] < dk) for tree, _, _ in self._groups):
                out[k] = True
                continue
            for tree, R, idx in self._groups:
                near = tree.query_ball_point(pts, math.sqrt((dk + R) ** 2 + (h / 2) ** 2), return_sorted=False)
                cand = np.unique(np.concatenate([np.asarray(c, int) for c in near]))
                if len(cand) and np.any(segment_triangle_distance(p0, p1, self.triangles[idx[cand]]) < dk):
                    out[k] = True
                    break
            else:       # clear of the surface: wholly outside, or wholly inside the solid
                out[k] = not surface_only and bool(self.contains(p0[None])[0])
        return out


def colliding_links(q: np.ndarray, obstacle, clearance_mm: float = LINK_CLEARANCE_MM,
                    T_obstacle_base: np.ndarray | None = None) -> list[str]:
    """Names of the links (:data:`LINKS`) of configuration q whose capsule comes within
    ``clearance_mm`` of ``obstacle``: an :class:`Obstacle`, or (N, 3) points in the robot base
    frame (mm). ``T_obstacle_base``: the base frame in the obstacle's (default: the same)."""
    if not isinstance(obstacle, Obstacle):
        obstacle = Obstacle.from_points(obstacle)
    if not math.isfinite(clearance_mm) or clearance_mm < 0:
        raise ValueError(f"colliding_links: clearance_mm must be finite and ≥ 0, got {clearance_mm}")
    seg = link_segments(q)
    if T_obstacle_base is not None:
        T = np.asarray(T_obstacle_base, float)
        seg = seg @ T[:3, :3].T + T[:3, 3]
    hit = obstacle.within(seg, LINK_RADII_MM + clearance_mm)
    return [n for n, h in zip(LINK_NAMES, hit) if h]


def links_clear_of(q: np.ndarray, obstacle, clearance_mm: float = LINK_CLEARANCE_MM,
                   T_obstacle_base: np.ndarray | None = None) -> bool:
    """The links of configuration q (shoulder, upper arm, elbow, forearm, wrist 1 and 2 housings;
    :func:`link_segments`) stay at least ``clearance_mm`` beyond their radii (:data:`LINKS`) from
    ``obstacle`` (the part: an :class:`Obstacle`, or (N, 3) points in the robot base frame, mm).
    Exact distances, no sampling (:class:`Obstacle`)."""
    return not colliding_links(q, obstacle, clearance_mm, T_obstacle_base)


def _dh(theta, d, a, alpha):
    """(..., 4, 4) standard DH link transforms for arrays of θ (any shape) and scalars d, a, α."""
    ct, st = np.cos(theta), np.sin(theta)
    ca_, sa = math.cos(alpha), math.sin(alpha)
    T = np.zeros(np.shape(theta) + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = ct, -st * ca_, st * sa, a * ct
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st, ct * ca_, -ct * sa, a * st
    T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = sa, ca_, d
    T[..., 3, 3] = 1.0
    return T


def fk_batch(q: np.ndarray) -> np.ndarray:
    """(N, 4, 4) ``T_base_flange`` of the UR5e for (N, 6) joint angles in rad (mm out)."""
    q = np.asarray(q, float)
    if q.ndim != 2 or q.shape[1] != 6:
        raise ValueError(f"fk_batch: joint angles must have shape (N, 6), got {q.shape}")
    T = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
    for i in range(6):
        T = T @ _dh(q[:, i], UR5E_D_MM[i], UR5E_A_MM[i], UR5E_ALPHA[i])
    return T


def fk(q: np.ndarray) -> np.ndarray:
    """(4, 4) ``T_base_flange`` of the UR5e for joint angles q (6,) in rad; translation in mm."""
    q = np.asarray(q, float)
    if q.shape != (6,):
        raise ValueError(f"fk: joint angles must have shape (6,), got {q.shape}")
    return fk_batch(q[None])[0]


def _fk_casadi(q):
    """Symbolic ``T_base_flange`` (4x4 casadi SX) of a 6-vector of SX joint angles."""
    T = ca.SX.eye(4)
    for i in range(6):
        c, s = ca.cos(q[i]), ca.sin(q[i])
        cal, sal = math.cos(UR5E_ALPHA[i]), math.sin(UR5E_ALPHA[i])
        a, d = UR5E_A_MM[i], UR5E_D_MM[i]
        A = ca.vertcat(ca.horzcat(c, -s * cal, s * sal, a * c),
                       ca.horzcat(s, c * cal, -c * sal, a * s),
                       ca.horzcat(0, sal, cal, d),
                       ca.horzcat(0, 0, 0, 1))
        T = ca.mtimes(T, A)
    return T


def _inv(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def analytic_ik(T_base_flange: np.ndarray) -> np.ndarray:
    """(k, 6) analytic UR5e solutions (k ≤ 8, angles in (−π, π]) of one flange pose, no limits.

    Hawkins' closed form: q1 from the wrist centre p05 = p06 − d6 z6, q5 from the flange's offset
    along the shoulder's normal, q6 from the flange orientation, then q3, q2, q4 from the planar
    three-link chain. Branches that do not exist (target out of reach) are left out; at a wrist
    singularity (sin q5 ≈ 0) q6 is set to 0, which only makes the seed worse, not wrong: IPOPT
    then polishes it.
    """
    a2, a3 = UR5E_A_MM[1], UR5E_A_MM[2]
    d1, d4, d5, d6 = UR5E_D_MM[0], UR5E_D_MM[3], UR5E_D_MM[4], UR5E_D_MM[5]
    R, p = T_base_flange[:3, :3], T_base_flange[:3, 3]
    p05 = p - d6 * R[:, 2]
    r = math.hypot(p05[0], p05[1])
    if r < d4:
        return np.zeros((0, 6))
    psi, phi = math.atan2(p05[1], p05[0]), math.acos(d4 / r)
    out = []
    for s1 in (1.0, -1.0):
        q1 = psi + s1 * phi + math.pi / 2
        c1, sn1 = math.cos(q1), math.sin(q1)
        c5 = (p[0] * sn1 - p[1] * c1 - d4) / d6
        if abs(c5) > 1.0 + 1e-9:
            continue
        for s5 in (1.0, -1.0):
            q5 = s5 * math.acos(min(1.0, max(-1.0, c5)))
            sn5 = math.sin(q5)
            if abs(sn5) < 1e-9:
                q6 = 0.0
            else:
                # rows of R06 are the base axes seen from the flange (columns of T60)
                q6 = math.atan2((-R[0, 1] * sn1 + R[1, 1] * c1) / sn5,
                                (R[0, 0] * sn1 - R[1, 0] * c1) / sn5)
            T01 = _dh(q1, d1, 0.0, UR5E_ALPHA[0])
            T45 = _dh(q5, d5, 0.0, UR5E_ALPHA[4])
            T56 = _dh(q6, d6, 0.0, UR5E_ALPHA[5])
            T14 = _inv(T01) @ T_base_flange @ _inv(T56) @ _inv(T45)
            p13 = T14 @ np.array([0.0, -d4, 0.0, 1.0])
            n13 = math.hypot(p13[0], p13[1])
            c3 = (n13 ** 2 - a2 ** 2 - a3 ** 2) / (2 * a2 * a3)
            if abs(c3) > 1.0 + 1e-9:
                continue
            for s3 in (1.0, -1.0):
                q3 = s3 * math.acos(min(1.0, max(-1.0, c3)))
                q2 = -math.atan2(p13[1], -p13[0]) + math.asin(
                    max(-1.0, min(1.0, a3 * math.sin(q3) / max(n13, 1e-12))))
                T12 = _dh(q2, 0.0, a2, 0.0)
                T23 = _dh(q3, 0.0, a3, 0.0)
                T34 = _inv(T12 @ T23) @ T14
                q4 = math.atan2(T34[1, 0], T34[0, 0])
                out.append([q1, q2, q3, q4, q5, q6])
    q = np.array(out).reshape(-1, 6)
    return np.arctan2(np.sin(q), np.cos(q))


def pose_error(T: np.ndarray, T_target: np.ndarray) -> tuple[float, float]:
    """(position error mm, rotation error deg) between two 4x4 poses.

    The angle comes from the chord ‖R − R_t‖_F = 2√2 sin(θ/2), which stays accurate for the tiny
    angles the acceptance test looks at (arccos of the trace does not).
    """
    dp = float(np.linalg.norm(T[:3, 3] - T_target[:3, 3]))
    chord = float(np.linalg.norm(T[:3, :3] - T_target[:3, :3]))
    return dp, math.degrees(2 * math.asin(min(1.0, chord / (2 * math.sqrt(2)))))


# --- the cell ---------------------------------------------------------------------------------

def _translation(x, y, z) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


#: Default part placement: on the table (the base's mounting plane), 500 mm in front of the
#: base along base +x, part z up = base z up.
DEFAULT_T_BASE_PART = _translation(500.0, 0.0, 0.0)


def resting_on_table(vertices: np.ndarray, T_base_part: np.ndarray) -> np.ndarray:
    """``T_base_part`` moved along the vertical so that the part's lowest point lies on the table,
    z = 0 of the base (the robot's mounting plane, which the arm's links keep clear of): the
    default placement of a part whose CAD origin is not at its bottom (the NIST parts' origins lie
    100–250 mm above theirs), which otherwise stands in the table while the candidates put the
    table under its lowest point. Orientation and x, y are kept."""
    T = np.array(T_base_part, float)
    v = np.asarray(vertices, float)
    if len(v):
        low = float((v @ T[2, :3]).min()) + T[2, 3]
        T[2, 3] -= low
    return T


def default_placement(vertices: np.ndarray, up: str = "+z", yaw_deg: float = 0.0) -> np.ndarray:
    """The placement of ``vpp plan`` without ``--part-in-base`` and of ``vpp.plan()``'s default
    cell: ``up`` up, turned ``yaw_deg``, the origin 500 mm in front of the base (x, y of
    :data:`DEFAULT_T_BASE_PART`), the lowest point on the table (:func:`resting_on_table`)."""
    return resting_on_table(vertices, part_placement(DEFAULT_T_BASE_PART[:3, 3], up, yaw_deg))


#: the part axes that ``part_placement`` can turn up
AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


def part_placement(at=(500.0, 0.0, 0.0), up: str = "+z", yaw_deg: float = 0.0) -> np.ndarray:
    """``T_base_part`` of a part whose axis ``up`` (one of :data:`AXES`) points up in the robot's
    base frame, turned ``yaw_deg`` about the vertical after that, its origin at ``at`` (mm): the
    part laid on another face, or turned to show the robot another side. The rotation that
    brings ``up`` to +z is the shortest one (about a horizontal axis; -z: half a turn about x)."""
    if up not in AXES:
        raise ValueError(f"part_placement: up must be one of {', '.join(AXES)}, got {up!r}")
    if not (np.all(np.isfinite(np.asarray(at, float))) and np.shape(at) == (3,)):
        raise ValueError(f"part_placement: at must be three finite coordinates (mm), got {list(np.ravel(at))}")
    if not math.isfinite(float(yaw_deg)):
        raise ValueError(f"part_placement: yaw_deg must be finite, got {yaw_deg}")
    a = np.array(AXES[up], float)
    z = np.array([0.0, 0.0, 1.0])
    if a @ z > 0.5:
        R_up = np.eye(3)
    elif a @ z < -0.5:
        R_up = np.diag([1.0, -1.0, -1.0])
    else:  # a quarter turn about the horizontal axis a × z
        k = np.cross(a, z)
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R_up = np.eye(3) + K + K @ K
    c, s_ = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    T = _translation(*at)
    T[:3, :3] = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]]) @ R_up
    return T

#: The adapter plate between the flange face and the scanner housing's back (mm).
MOUNT_PLATE_MM = 10.0

#: Default scanner mount: scanner axes parallel to the flange's, +z along the flange +z (out of
#: the flange face), the housing's back (:data:`vpp.planning.candidates.BODY_MIN` z, 130 mm
#: behind the projector's centre) on a :data:`MOUNT_PLATE_MM` plate on the flange face: the
#: projector's centre 140 mm out. (Until session 30 it was 80 mm out, which put the housing's
#: back 50 mm behind the flange face, inside the wrist; :func:`self_collisions` then found the
#: housing in wrist 1 in half of the planner's joint solutions.)
DEFAULT_T_FLANGE_SCANNER = _translation(0.0, 0.0, 130.0 + MOUNT_PLATE_MM)


@dataclass(frozen=True)
class IKResult:
    """One inverse-kinematics answer.

    Attributes:
        q: (6,) joint angles, rad (the best found, even where ``ok`` is False; NaN when the
            pre-filter rejected the target without solving).
        ok: the target is reachable: within the joint limits, position error ≤ 0.01 mm and
            rotation error ≤ 0.01°, the link capsules :data:`TABLE_CLEARANCE_MM` above the
            table (:func:`clear_of_table`), the arm clear of itself and its scanner
            (:func:`self_collisions`) and, where the robot knows the part, the links
            :data:`LINK_CLEARANCE_MM` clear of it (:func:`links_clear_of`).
        position_error_mm, rotation_error_deg: FK(q) against the target flange pose.
        iterations: IPOPT iterations summed over the seeds tried.
        why: None where ok, else why not, from the seeds' solutions: ``"part"`` where one
            reproduced the pose clear of the table and of itself but every such one puts a link
            into the part (``q`` is then one of them), ``"self"`` where one reproduced the pose
            clear of the table but every such one folds the arm into itself or its scanner,
            ``"table"`` where one reproduced the pose but every such one puts a link (its
            capsule) into the table, else ``"reach"`` (out of reach or the joint limits).
        links: the links (:data:`LINK_NAMES`) that hit the part where ``why == "part"``; the
            pairs (``"scanner / forearm"``, …, :func:`self_collisions`) where ``why == "self"``.
    """

    q: np.ndarray
    ok: bool
    position_error_mm: float
    rotation_error_deg: float
    iterations: int
    why: str | None = None
    links: tuple = ()


class Robot:
    """A UR5e carrying the scanner, with the part placed in its cell.

    Args:
        part_in_base: ``T_base_part`` (4, 4), the part frame in the robot base frame, mm.
            Default :data:`DEFAULT_T_BASE_PART` (part 500 mm in front of the base, z up).
        flange_to_scanner: ``T_flange_scanner`` (4, 4), the scanner frame on the flange, mm.
            Default :data:`DEFAULT_T_FLANGE_SCANNER` (+z along the flange's, 140 mm out).
        limits: (6, 2) joint limits, rad (default :data:`UR5E_LIMITS`).
        q_reference: (6,) configuration the solutions should stay near when no seed is given
            (default :data:`Q_HOME`).
        max_iter: IPOPT iterations per seed.
        obstacle: the part's geometry in the part frame (an :class:`Obstacle`), which the links
            must stay ``link_clearance_mm`` clear of (:func:`links_clear_of`); None: the links are
            not checked (only the table). :meth:`avoiding` attaches a part; the planner does.
        link_clearance_mm: see ``obstacle`` (default :data:`LINK_CLEARANCE_MM`).
        self_clearance_mm: how far apart the arm's parts and its scanner must stay
            (:func:`self_collisions`; default :data:`SELF_CLEARANCE_MM`); None: not checked.

    The casadi/IPOPT solver is built once here and reused for every target (building it costs
    tens of milliseconds; a solve from a good seed costs a few).
    """

    def __init__(self, part_in_base: np.ndarray | None = None,
                 flange_to_scanner: np.ndarray | None = None,
                 limits: np.ndarray | None = None,
                 q_reference: np.ndarray | None = None,
                 max_iter: int = 100, obstacle: "Obstacle | None" = None,
                 link_clearance_mm: float = LINK_CLEARANCE_MM,
                 self_clearance_mm: float | None = SELF_CLEARANCE_MM):
        self.T_base_part = np.array(DEFAULT_T_BASE_PART if part_in_base is None else part_in_base, float)
        self.T_flange_scanner = np.array(DEFAULT_T_FLANGE_SCANNER if flange_to_scanner is None
                                         else flange_to_scanner, float)
        for name, T in (("part_in_base", self.T_base_part), ("flange_to_scanner", self.T_flange_scanner)):
            if T.shape != (4, 4):
                raise ValueError(f"Robot: {name} must be a 4x4 transform, got shape {T.shape}")
            if not np.all(np.isfinite(T)):
                raise ValueError(f"Robot: {name} has NaN or infinite entries")
            if not is_rigid(T):
                raise ValueError(f"Robot: {name} is not a rigid transform ({RIGID})")
        self.T_scanner_flange = _inv(self.T_flange_scanner)
        self.limits = np.array(UR5E_LIMITS if limits is None else limits, float)
        self.q_reference = np.array(Q_HOME if q_reference is None else q_reference, float)
        if obstacle is not None and not isinstance(obstacle, Obstacle):
            raise TypeError(f"Robot: obstacle must be a vpp.planning.reach.Obstacle or None, got {type(obstacle).__name__}")
        if not (math.isfinite(link_clearance_mm) and link_clearance_mm >= 0):
            raise ValueError(f"Robot: link_clearance_mm must be finite and ≥ 0, got {link_clearance_mm}")
        if self_clearance_mm is not None and not (math.isfinite(self_clearance_mm) and self_clearance_mm >= 0):
            raise ValueError(f"Robot: self_clearance_mm must be finite and ≥ 0 or None, got {self_clearance_mm}")
        self.obstacle = obstacle
        self.link_clearance_mm = float(link_clearance_mm)
        self.self_clearance_mm = None if self_clearance_mm is None else float(self_clearance_mm)
        self._max_iter = max_iter
        self._solver = self._build_solver(max_iter)

    def placed_at(self, T_base_part: np.ndarray) -> "Robot":
        """The same robot and scanner mount with the part placed at ``T_base_part`` (the part's
        geometry, if attached, goes with it: it is in the part frame)."""
        return Robot(T_base_part, self.T_flange_scanner, self.limits, self.q_reference, self._max_iter,
                     self.obstacle, self.link_clearance_mm, self.self_clearance_mm)

    def avoiding(self, part) -> "Robot":
        """The same robot (and solver) with its links kept clear of ``part``: a
        :class:`vpp.simulation.part.Part` (its triangles, in the part frame, placed by
        ``T_base_part``), an :class:`Obstacle` in the part frame, or None (links not checked)."""
        if part is not None and not isinstance(part, Obstacle):
            if not (hasattr(part, "vertices") and hasattr(part, "triangles")):
                raise TypeError(f"Robot.avoiding: expected a Part, an Obstacle or None, got {type(part).__name__}")
            part = Obstacle.from_mesh(part.vertices, part.triangles)
        out = copy.copy(self)
        out.obstacle = part
        return out

    def self_collisions(self, q: np.ndarray) -> list[str]:
        """The pairs of the arm and its scanner (mounted by ``T_flange_scanner``) that come
        within ``self_clearance_mm`` of each other in q (:func:`self_collisions`; none when the
        robot was built with ``self_clearance_mm=None``)."""
        if self.self_clearance_mm is None:
            return []
        return self_collisions(q, self.T_flange_scanner, self.self_clearance_mm)

    def link_collisions(self, q: np.ndarray) -> list[str]:
        """The links of q that come within ``link_clearance_mm`` of the attached part (none
        without one; :func:`colliding_links`)."""
        if self.obstacle is None:
            return []
        return colliding_links(q, self.obstacle, self.link_clearance_mm, _inv(self.T_base_part))

    # -- solver ---------------------------------------------------------------------------------

    @staticmethod
    def _build_solver(max_iter: int):
        """IPOPT on f(q) = ‖p(q) − p_t‖² / (100 mm)² + ‖R(q) − R_t‖_F², q within the bounds.

        Least squares on the pose rather than equality constraints FK(q) = target: nine rotation
        equations for three degrees of freedom are degenerate for IPOPT (no LICQ), and an
        unreachable target should still return its nearest pose instead of failing to converge.
        With a zero residual at the solution Newton's method (exact Hessian) converges
        quadratically, so a tight tolerance costs only an iteration or two. The 100 mm scale puts
        1° of rotation and ~1.7 mm of position on the same footing.
        """
        q = ca.SX.sym("q", 6)
        target = ca.SX.sym("target", 12)       # R row-major (9), then p (3), mm
        T = _fk_casadi(q)
        R_t = ca.reshape(target[:9], 3, 3).T   # casadi reshapes column-major
        p_t = target[9:]
        f = ca.sumsqr(T[:3, 3] - p_t) / 100.0 ** 2 + ca.sumsqr(T[:3, :3] - R_t)
        opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                "ipopt.tol": 1e-14, "ipopt.acceptable_tol": 1e-12, "ipopt.max_iter": max_iter,
                "ipopt.acceptable_iter": 3}
        return ca.nlpsol("ur5e_ik", "ipopt", {"x": q, "p": target, "f": f}, opts)

    def _polish(self, seed: np.ndarray, target: np.ndarray, T_target: np.ndarray):
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        x0 = np.clip(seed, lo, hi)
        sol = self._solver(x0=x0, p=target, lbx=lo, ubx=hi)
        q = np.clip(np.array(sol["x"]).ravel(), lo, hi)
        its = int(self._solver.stats().get("iter_count", 0))
        dp, dr = pose_error(fk(q), T_target)
        return q, dp, dr, its

    def _wrap_near(self, q: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """q shifted by multiples of 2π, joint by joint, to the value nearest ref within limits."""
        out = q.copy()
        for i in range(6):
            k = np.round((ref[i] - q[i]) / (2 * math.pi))
            for cand in (q[i] + 2 * math.pi * k, q[i] + 2 * math.pi * (k - 1), q[i] + 2 * math.pi * (k + 1)):
                if self.limits[i, 0] <= cand <= self.limits[i, 1]:
                    if not (self.limits[i, 0] <= out[i] <= self.limits[i, 1]) or abs(cand - ref[i]) < abs(out[i] - ref[i]):
                        out[i] = cand
        return out

    # -- public ---------------------------------------------------------------------------------

    def chain(self, joints) -> list[np.ndarray]:
        """Joint angles (rad, each (6,)) of poses visited in this order, each joint shifted by
        whole turns to the value nearest the previous pose's within the limits: the same poses
        (the UR's ±360° joints reach each angle twice), without the wrist turning a full circle
        between two of them."""
        out = []
        for q in joints:
            q = np.asarray(q, float)
            out.append(q.copy() if not out else self._wrap_near(q, out[-1]))
        return out

    def flange_target(self, T_part_scanner: np.ndarray) -> np.ndarray:
        """(4, 4) ``T_base_flange`` that puts the scanner at ``T_part_scanner``."""
        return self.T_base_part @ np.asarray(T_part_scanner, float) @ self.T_scanner_flange

    def within_reach(self, T_part_scanner: np.ndarray) -> bool:
        """Cheap necessary condition for reachability (no solve).

        The wrist centre p05 = p_flange − d6 z_flange lies at d4 = 133.3 mm from the plane of the
        upper arm and forearm, and within |a2| + |a3| + d5 of the shoulder inside that plane, so
        its distance from the shoulder (0, 0, d1) is at most √((|a2|+|a3|+d5)² + d4²), and its
        distance from the base axis at least d4. Targets failing either (1 mm margin) are
        unreachable whatever the joints.
        """
        return bool(self._within_reach_flange(self.flange_target(T_part_scanner)))

    @staticmethod
    def _within_reach_flange(T: np.ndarray) -> bool:
        p05 = T[:3, 3] - UR5E_D_MM[5] * T[:3, 2]
        shoulder = np.array([0.0, 0.0, UR5E_D_MM[0]])
        outer = math.hypot(abs(UR5E_A_MM[1]) + abs(UR5E_A_MM[2]) + UR5E_D_MM[4], UR5E_D_MM[3])
        return (np.linalg.norm(p05 - shoulder) <= outer + 1.0
                and math.hypot(p05[0], p05[1]) >= UR5E_D_MM[3] - 1.0)

    def ik(self, T_part_scanner: np.ndarray, q0: np.ndarray | None = None) -> IKResult:
        """Joint angles that put the scanner at ``T_part_scanner`` (4, 4, part frame, mm).

        Args:
            q0: (6,) seed and reference, rad (e.g. the previous pose's solution); the answer is
                the first accepted solution among seeds tried in order of distance to it.
                Default: ``self.q_reference``.

        Seeds: the analytic branches, each joint shifted by 2π to the value nearest the
        reference, nearest branch first; then the reference itself. Stops at the first seed whose
        polished solution passes the tolerances, clear of the table and of itself and (with a
        part attached) with its links clear of the part; otherwise returns the best one found, and why
        (:attr:`IKResult.why`).
        """
        T_target = self.flange_target(T_part_scanner)
        if not self._within_reach_flange(T_target):
            return IKResult(np.full(6, np.nan), False, math.inf, math.inf, 0, "reach")
        ref = self.q_reference if q0 is None else np.asarray(q0, float)
        seeds = [self._wrap_near(s, ref) for s in analytic_ik(T_target)]
        seeds.sort(key=lambda s: float(np.sum((s - ref) ** 2)))
        seeds.append(ref)               # last resort: polish the reference itself
        target = np.concatenate([T_target[:3, :3].ravel(), T_target[:3, 3]])
        best, total, on_table, in_part, in_self = None, 0, False, None, None
        for s in seeds:
            q, dp, dr, its = self._polish(s, target, T_target)
            total += its
            if best is None or (dp / POSITION_TOL_MM + dr / ROTATION_TOL_DEG
                                < best[1] / POSITION_TOL_MM + best[2] / ROTATION_TOL_DEG):
                best = (q, dp, dr)
            if not (dp <= POSITION_TOL_MM and dr <= ROTATION_TOL_DEG):
                continue
            if not clear_of_table(q):
                on_table = True
                continue
            folded = self.self_collisions(q)
            if folded:
                if in_self is None:
                    in_self = (q, dp, dr, tuple(folded))
                continue
            hits = self.link_collisions(q)
            if not hits:
                return IKResult(q, True, dp, dr, total)
            if in_part is None:
                in_part = (q, dp, dr, tuple(hits))
        for why, found in (("part", in_part), ("self", in_self)):
            if found is not None:
                q, dp, dr, hits = found
                return IKResult(q, False, dp, dr, total, why, hits)
        return IKResult(best[0], False, best[1], best[2], total, "table" if on_table else "reach")

    def reachable(self, poses, reasons: bool = False):
        """Reachability of many scanner poses.

        Args:
            poses: sequence of (4, 4) ``T_part_scanner`` (or an (N, 4, 4) array).
            reasons: also return why each pose is not reachable.

        Returns:
            ok: (N,) bool.
            q: (N, 6) joint angles, rad; NaN rows where not reachable. Each solve is seeded
               with the last reachable solution, so consecutive poses get nearby joints.
            why: with ``reasons``, (N,) list of :attr:`IKResult.why` (None where reachable).
        """
        poses = np.asarray(poses, float).reshape(-1, 4, 4)
        ok = np.zeros(len(poses), bool)
        q = np.full((len(poses), 6), np.nan)
        why = []
        last = None
        for i, T in enumerate(poses):
            r = self.ik(T, q0=last)
            why.append(r.why)
            if r.ok:
                ok[i], q[i], last = True, r.q, r.q
        return (ok, q, why) if reasons else (ok, q)


def timed_ik(robot: Robot, poses) -> tuple[np.ndarray, float]:
    """(ok (N,), seconds per target) of ``robot.reachable(poses)``; for benchmarks and reports."""
    t = time.perf_counter()
    ok, _ = robot.reachable(poses)
    return ok, (time.perf_counter() - t) / max(1, len(ok))
