"""The robot's moves between a plan's poses, checked for collisions along the way.

A plan's joints are checked pose by pose (:mod:`vpp.planning.reach`); the robot also has to get
from one pose to the next. The move is taken as the controller's joint move (UR ``movej``): every
joint turns linearly from the one configuration to the next (the joints
:meth:`vpp.planning.reach.Robot.chain` chose, no full turns). It is sampled finely enough that no
point of the arm or of the scanner travels more than :data:`STEP_MM` between two samples, and each
sample must pass what IK asks of a pose: the links :data:`~vpp.planning.reach.TABLE_CLEARANCE_MM`
above the table, the arm clear of itself and its scanner (:func:`~vpp.planning.reach.self_gaps`,
:data:`~vpp.planning.reach.SELF_CLEARANCE_MM` apart), the links
:data:`~vpp.planning.reach.LINK_CLEARANCE_MM` clear of the part, and the scanner's body clear of
the part (:func:`vpp.planning.candidates.body_collides`, its 5 mm margin) and of the table (its
corners 5 mm above it); the links against the part at every third sample only (7.5 mm apart,
under their 10 mm clearance). Since no point moves more than 2.5 mm between samples, nothing
that keeps those clearances at the samples it is checked at can touch between them: a sampled
check with a proof, not a hope (the scanner's box against the part is checked on the part's
vertices, as the candidates are, so a part meshed coarser than the box leaves that one check to
its vertices).

The bound: a point beyond joint j lies within R_j of joint j's axis, R_j the sum of the link
lengths (|a| + |d|) from that joint to the flange, the upper arm's offset, the largest capsule
radius, and the farthest corner of the scanner's body from the flange; when every joint turns by
Δq_j, no point travels more than Σ_j R_j |Δq_j| (:func:`travel_bounds`).

A move that fails is tried again with the next pose's joints turned the other way round (the
base's and the wrists' ±360° give each angle two representatives: :func:`representatives`), then
through *via* postures: a pose's joints with the shoulder and elbow raised to the home posture's
(:data:`~vpp.planning.reach.Q_HOME`) and wrist 1 compensating, which lifts the scanner away from
the part without turning it (:func:`via_posture`), then with other joints at the pose it starts
from (the move into that pose kept clear). plan.json's ``solver.moves`` says, for each
move, whether it is clear, else where the chained move was blocked and by what, and how it was
cleared (:func:`plan_moves`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vpp.planning.reach import (LINK_NAMES, LINK_RADII_MM, Q_HOME, SELF_CLEARANCE_MM, SELF_PAIRS, TABLE_CLEARANCE_MM,
                                UR5E_A_MM, UR5E_D_MM, UR5E_LIMITS, UR5E_SHOULDER_OFFSET_MM, _inv,
                                joint_frames, segments_of_frames, self_gaps_of, table_gaps_of)

#: No point of the arm or the scanner travels more than this between two samples of a move (mm):
#: half the smallest clearance the samples are held to (the arm against itself, 5 mm), so that two
#: parts that keep it at both samples cannot meet between them.
STEP_MM = SELF_CLEARANCE_MM / 2

#: the scanner's body corners must stay this far above the table (mm), as the candidates ask
BODY_TABLE_MARGIN_MM = 5.0


def travel_bounds(T_flange_scanner: np.ndarray) -> np.ndarray:
    """(6,) R_j (mm): no point of the arm (its capsules, radii included) or of the scanner's body
    lies farther than R_j from joint j's axis (see the module docstring)."""
    from vpp.planning.candidates import BODY_CORNERS

    T = np.asarray(T_flange_scanner, float)
    scanner = float(np.linalg.norm(BODY_CORNERS @ T[:3, :3].T + T[:3, 3], axis=1).max())
    links = np.abs(UR5E_A_MM) + np.abs(UR5E_D_MM)
    tail = np.array([links[j:].sum() for j in range(6)])      # joint j's origin to the flange
    return tail + UR5E_SHOULDER_OFFSET_MM + 75.0 + scanner


def move_samples(q0: np.ndarray, q1: np.ndarray, bounds: np.ndarray, step_mm: float = STEP_MM) -> np.ndarray:
    """(n, 6) configurations from q0 to q1 (both included), joints linear in between, so that no
    point travels more than ``step_mm`` between consecutive ones (``bounds``: :func:`travel_bounds`)."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    travel = float(np.abs(q1 - q0) @ bounds)
    n = max(2, int(math.ceil(travel / step_mm)) + 1)
    return q0 + np.linspace(0.0, 1.0, n)[:, None] * (q1 - q0)


@dataclass(frozen=True)
class MoveCheck:
    """One move's verdict: ``clear``; else ``at`` (the share of the way, 0–1, of the first sample
    that fails) and ``by`` (what: ``"table"``, ``"self: scanner / forearm"``, ``"part: forearm"``,
    ``"scanner in the part"``, ``"scanner in the table"``); ``samples`` checked."""

    clear: bool
    samples: int
    at: float | None = None
    by: str | None = None


#: samples checked at a time: a move blocked early stops early
CHUNK = 512


def check_move(robot, part, q0: np.ndarray, q1: np.ndarray) -> MoveCheck:
    """:class:`MoveCheck` of the joint move q0 → q1 of ``robot`` (its placement, mount and, when
    it carries one, the part's obstacle for the links) near ``part`` (a
    :class:`vpp.simulation.part.Part` in the part frame, for the scanner's body; None: not
    checked). The samples are checked :data:`CHUNK` at a time, from the start."""
    qs = move_samples(q0, q1, travel_bounds(robot.T_flange_scanner))
    n = len(qs)
    for start in range(0, n, CHUNK):
        i, why = _first_failure(robot, part, qs[start:start + CHUNK], start, n)
        if i is not None:
            return MoveCheck(False, n, round((start + i) / (n - 1), 4), why)
    return MoveCheck(True, n)


def _first_failure(robot, part, qs: np.ndarray, offset: int, n_all: int) -> tuple[int | None, str | None]:
    """The first of the samples ``qs`` (those from ``offset`` of a move of ``n_all``) that fails a
    check of :func:`check_move`, and what it fails; (None, None) where none does."""
    from vpp.planning.candidates import BODY_CORNERS as corners
    from vpp.planning.candidates import body_collides

    T_fs = robot.T_flange_scanner
    n = len(qs)
    F = joint_frames(qs)                        # the frames and links of every sample, once
    links = segments_of_frames(F)
    fails = np.zeros(n, bool)
    why = np.full(n, None, object)
    low = table_gaps_of(links).min(axis=1) < TABLE_CLEARANCE_MM
    fails |= low
    why[low] = "table"
    if robot.self_clearance_mm is not None:
        gaps = self_gaps_of(F, links, T_fs)
        folded = gaps.min(axis=1) < robot.self_clearance_mm
        for i in np.flatnonzero(folded & ~fails):
            a, b = SELF_PAIRS[int(np.argmin(gaps[i]))]
            why[i] = f"self: {a} / {b}"
        fails |= folded
    T_bs = F[:, 5] @ T_fs                                           # the scanner in the base frame
    corner_z = np.einsum("nj,kj->nk", T_bs[:, 2, :3], corners) + T_bs[:, 2, 3:4]
    sunk = (corner_z.min(axis=1) < BODY_TABLE_MARGIN_MM) & ~fails
    why[sunk] = "scanner in the table"
    fails |= sunk
    first = int(np.argmax(fails)) if fails.any() else n
    # the part: the costlier checks, sample by sample, up to the first failure found so far, and
    # only where the sample comes near the part's bounding box at all
    T_part_base = _inv(robot.T_base_part)
    near_links = np.zeros(n, bool)
    if robot.obstacle is not None and robot.obstacle.n:
        # a link whose axis's bounding box, grown by its radius and clearance, misses the part's
        # bounding box is farther than that from every point of the part
        seg = links @ T_part_base[:3, :3].T + T_part_base[:3, 3]                  # (n, 6, 2, 3)
        grow = (LINK_RADII_MM + robot.link_clearance_mm + 1.0)[None, :, None]
        near_links = np.all((seg.min(axis=2) - grow <= robot.obstacle.hi)
                            & (seg.max(axis=2) + grow >= robot.obstacle.lo), axis=2).any(axis=1)
        # the links keep link_clearance_mm (10) from the part: checked at every third sample of
        # the move (7.5 mm apart at most, so nothing touches between) and at its last
        stride = max(1, int(math.ceil(robot.link_clearance_mm / STEP_MM)) - 1)
        k = offset + np.arange(n)
        near_links &= (k % stride == 0) | (k == n_all - 1)
        # of those, the links whose surface bound (one k-d tree query for all) does not clear them:
        # only they are decided exactly. A move from a pose clear of the part whose links never
        # come within their clearance of its surface never enters it either: no inside test here.
        idx = np.flatnonzero(near_links)
        dist = LINK_RADII_MM + robot.link_clearance_mm
        exact = np.zeros((n, 6), bool)
        if len(idx):
            bound = robot.obstacle.surface_lower_bounds(seg[idx].reshape(-1, 2, 3), upto=float(dist.max())).reshape(-1, 6)
            exact[idx] = bound < dist
        near_links = exact.any(axis=1)
    near_body = np.zeros(n, bool)
    if part is not None and part.n_triangles:
        T_ps = T_part_base @ T_bs
        pts = np.einsum("nij,kj->nki", T_ps[:, :3, :3], corners) + T_ps[:, None, :3, 3]
        lo, hi = part.vertices.min(axis=0) - 6.0, part.vertices.max(axis=0) + 6.0
        near_body = np.all((pts.min(axis=1) <= hi) & (pts.max(axis=1) >= lo), axis=1)
    for i in np.flatnonzero((near_links | near_body)[:first]):
        if near_links[i]:
            hit = np.zeros(6, bool)
            hit[exact[i]] = robot.obstacle.within(seg[i][exact[i]], dist[exact[i]], surface_only=True)
            if hit.any():
                return int(i), "part: " + ", ".join(nm for nm, h in zip(LINK_NAMES, hit) if h)
        if near_body[i] and body_collides(part, T_part_base @ T_bs[i], table_z=None):
            return int(i), "scanner in the part"
    if first < n:
        return first, str(why[first])
    return None, None


def via_posture(q: np.ndarray) -> np.ndarray:
    """The joints q with the shoulder and elbow at the home posture's (:data:`Q_HOME`: upper arm
    up, forearm level) and wrist 1 turned by what they turned, so that q2 + q3 + q4 and with it
    the scanner's orientation stay as at q: the scanner lifted and drawn in, not turned."""
    q = np.asarray(q, float)
    v = q.copy()
    v[1:3] = Q_HOME[1:3]
    v[3] = q[1] + q[2] + q[3] - v[1] - v[2]
    lo, hi = UR5E_LIMITS[3]
    v[3] += 2 * math.pi * (v[3] < lo) - 2 * math.pi * (v[3] > hi)
    return v


#: The joints whose range is ±360° (base, wrists 1–3): each angle has a second representative a
#: whole turn away, which turns the link the other way round on the way.
TURNING_JOINTS = (0, 3, 4, 5)

#: other joints of a pose tried for a blocked move, the least travel first (the flange's plan of
#: session 30 cleared its last blocked move with the 16th)
MAX_ALTERNATIVES = 32


def representatives(q: np.ndarray, ref: np.ndarray, limits: np.ndarray = UR5E_LIMITS) -> list[np.ndarray]:
    """The joint vectors that put the arm where q does (each of :data:`TURNING_JOINTS` shifted by
    whole turns within ``limits``), ordered by the joints' travel from ``ref`` (Σ |Δq|), q's own
    nearest first."""
    q = np.asarray(q, float)
    options = []
    for j in range(6):
        shifts = [0.0] + ([-2 * math.pi, 2 * math.pi] if j in TURNING_JOINTS else [])
        options.append([q[j] + k for k in shifts if limits[j, 0] - 1e-9 <= q[j] + k <= limits[j, 1] + 1e-9])
    grid = np.array(np.meshgrid(*options, indexing="ij")).reshape(6, -1).T
    order = np.argsort(np.abs(grid - np.asarray(ref, float)).sum(axis=1), kind="stable")
    return [grid[i] for i in order]


def _same_angles(a: np.ndarray, b: np.ndarray) -> bool:
    """Every joint of a and b the same angle (whole turns apart at most)."""
    return bool(np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b))))).max() < 1e-6)


def _changed(alt: np.ndarray, q: np.ndarray) -> dict:
    """How ``alt`` differs from ``q`` for a move's row: ``turned`` (the joints, 1–6, that
    differ) and ``other_branch`` (not the same angles: another IK branch, not whole turns)."""
    return {"turned": [k + 1 for k in range(6) if abs(alt[k] - q[k]) > 1e-6], "other_branch": not _same_angles(alt, q)}


def alternatives(q: np.ndarray, ref: np.ndarray, limits: np.ndarray = UR5E_LIMITS) -> list[np.ndarray]:
    """Other joint vectors that put the flange where q does: q's other representatives
    (:func:`representatives`) and those of the UR's other analytic branches (shoulder, elbow,
    wrist; :func:`vpp.planning.reach.analytic_ik`, kept where they reproduce the flange pose
    within 1e-6 mm and the limits hold), the least joint travel from ``ref`` first; q itself not
    included. A branch's own checks (table, itself, the part) are the move's: its last sample."""
    from vpp.planning.reach import analytic_ik, fk, pose_error

    q = np.asarray(q, float)
    T = fk(q)
    found = representatives(q, ref, limits)[1:]
    for b in analytic_ik(T):
        if _same_angles(b, q):
            continue
        dp, dr = pose_error(fk(b), T)
        if dp > 1e-6 or dr > 1e-6:
            continue
        base = b.copy()
        for j in range(6):           # into the limits, nearest ref, before the other representatives
            while base[j] > limits[j, 1] + 1e-9:
                base[j] -= 2 * math.pi
            while base[j] < limits[j, 0] - 1e-9:
                base[j] += 2 * math.pi
        if np.all((base >= limits[:, 0] - 1e-9) & (base <= limits[:, 1] + 1e-9)):
            found += representatives(base, ref, limits)
    found.sort(key=lambda a: float(np.abs(a - np.asarray(ref, float)).sum()))
    return found


def plan_moves(robot, part, joints: list[np.ndarray]) -> tuple[list[np.ndarray], list[dict]]:
    """The moves between consecutive configurations of ``joints`` (radians, in scanning order;
    equal consecutive ones, several exposures of one pose, make no move), each checked by
    :func:`check_move`. A blocked move is tried with the next pose's other joints
    (:func:`alternatives`: a wrist or the base turned the other way round, or another branch; up
    to :data:`MAX_ALTERNATIVES`, the least travel first), then through :func:`via_posture` of its
    start, its end, or both. Returns the joints (with the representatives chosen, the same poses) and per move
    ``{"from": i, "to": j, "robot_poses": [k, k + 1], "clear": bool, "samples": n}`` (i, j: the
    scans, 0-based, in ``joints``' order; k: the robot poses, 1-based), with, where the move as chained was
    blocked, ``"blocked_at"`` (share of the way) and ``"by"``, and how it was cleared: ``"turned"``
    (the joints, 1–6, that turn the other way round) or ``"via"`` (True: through the via postures
    of its start, its end, or both, whose joints ``"via_joints_deg"`` lists; False: no way found),
    or ``"start_changed"`` (other joints for the pose it starts from, :func:`_restart`; the move
    into that pose, still clear, then says ``"revised"``)."""
    out_joints = [np.asarray(q, float).copy() for q in joints]
    moves = []
    pose = 1
    for i in range(len(out_joints) - 1):
        q0, q1 = out_joints[i], out_joints[i + 1]
        if np.allclose(q0, q1, atol=1e-9):
            continue
        j = i + 1
        m = check_move(robot, part, q0, q1)
        row = {"from": i, "to": j, "robot_poses": [pose, pose + 1], "clear": m.clear, "samples": m.samples}
        pose += 1
        if not m.clear:
            row.update(blocked_at=m.at, by=m.by)
            for alt in alternatives(q1, q0, robot.limits)[:MAX_ALTERNATIVES]:
                m_alt = check_move(robot, part, q0, alt)
                if m_alt.clear:
                    row.update(clear=True, samples=m_alt.samples, **_changed(alt, q1))
                    # every later exposure of the same pose keeps the same joints
                    for k in _same_run(out_joints, j, +1):
                        out_joints[k] = alt.copy()
                    break
            else:
                # through the start's via posture, the end's, or both in turn
                v0, v1 = via_posture(q0), via_posture(q1)
                inside = lambda v: bool(np.all((v >= robot.limits[:, 0]) & (v <= robot.limits[:, 1])))  # noqa: E731
                for path in ([q0, v0, q1], [q0, v1, q1], [q0, v0, v1, q1]):
                    if all(inside(v) for v in path[1:-1]) and \
                            all(check_move(robot, part, a, b).clear for a, b in zip(path[:-1], path[1:])):
                        row.update(via=True, via_joints_deg=[np.degrees(v).round(4).tolist() for v in path[1:-1]])
                        break
                else:
                    row.update(via=False)
                    _restart(robot, part, out_joints, moves, row, i, j)
        moves.append(row)
    return out_joints, moves


#: a blocked move's start pose: other joints tried for it (each with the next pose's alternatives)
MAX_RESTARTS = 6


def _same_run(joints: list[np.ndarray], k: int, step: int) -> list[int]:
    """Indices of the scans of the pose at scan k (its exposures: equal consecutive joints),
    going from k by ``step`` (−1 back, +1 on) while the joints stay equal."""
    out, q = [k], joints[k]
    k += step
    while 0 <= k < len(joints) and np.allclose(joints[k], q, atol=1e-9):
        out.append(k)
        k += step
    return out


def _restart(robot, part, joints: list[np.ndarray], moves: list[dict], row: dict, i: int, j: int) -> None:
    """A move i → j blocked whatever the next pose's joints: try other joints for its start pose
    (:func:`alternatives` of scan i's, up to :data:`MAX_RESTARTS`), each keeping the move into it
    clear (the previous one, if any), with the next pose's joints or their alternatives. On
    success the joints of both poses are replaced in ``joints``, the previous move's row says
    ``revised``, and ``row`` becomes clear with ``start_changed``."""
    start = _same_run(joints, i, -1)
    before = start[-1] - 1                       # the scan the robot comes from, if any
    q_prev = joints[before] if before >= 0 else None
    q0, q1 = joints[i], joints[j]
    for alt0 in alternatives(q0, q0 if q_prev is None else q_prev, robot.limits)[:MAX_RESTARTS]:
        into = None if q_prev is None else check_move(robot, part, q_prev, alt0)
        if into is not None and not into.clear:
            continue
        for alt1 in [q1] + alternatives(q1, alt0, robot.limits)[:MAX_RESTARTS]:
            m = check_move(robot, part, alt0, alt1)
            if not m.clear:
                continue
            for k in start:
                joints[k] = alt0.copy()
            for k in _same_run(joints, j, +1):
                joints[k] = alt1.copy()
            if into is not None and moves:
                for key in ("via", "via_joints_deg"):
                    moves[-1].pop(key, None)
                moves[-1].update(clear=True, samples=into.samples, revised=True)
            row.pop("via", None)
            row.update(clear=True, samples=m.samples, start_changed=True, **_changed(alt1, q1))
            return


def blocked_note(moves: list[dict]) -> str | None:
    """The plan's warning where some move between its poses stays blocked (what, where), else
    None: whoever programs the robot must route those moves by hand."""
    blocked = [m for m in moves or [] if not m["clear"] and not m.get("via")]
    if not blocked:
        return None
    return (f"{len(blocked)} of the {len(moves)} moves between poses found no clear joint move: "
            + ", ".join(f"{_pair(m)} ({m['by']} at {m['blocked_at']:.0%} of the way)" for m in blocked)
            + " (robot poses in scanning order); route them by hand, or plan with the part placed elsewhere "
            "(--part-in-base, --part-yaw)")


def _pair(m: dict) -> str:
    a, b = m.get("robot_poses", (m["from"] + 1, m["to"] + 1))
    return f"{a}→{b}"


def moves_summary(moves: list[dict]) -> str:
    """One line for the report and the progress: how many moves are clear, with other joints
    for the next pose, through via postures, or blocked (robot poses numbered from 1)."""
    if not moves:
        return "no move between poses"
    direct = sum(m["clear"] and "turned" not in m and not m.get("start_changed") for m in moves)
    restarted = [m for m in moves if m.get("start_changed")]
    turned = [m for m in moves if m.get("turned") and not m.get("other_branch") and not m.get("start_changed")]
    branch = [m for m in moves if m.get("other_branch") and not m.get("start_changed")]
    via = [m for m in moves if not m["clear"] and m.get("via")]
    blocked = [m for m in moves if not m["clear"] and not m.get("via")]
    text = f"{direct} of {len(moves)} moves between poses clear as joint moves"
    if turned:
        text += "; " + ", ".join(_pair(m) for m in turned) + \
            " clear with a joint turning the other way round"
    if branch:
        text += "; " + ", ".join(_pair(m) for m in branch) + \
            " clear with the next pose's arm in another branch"
    if restarted:
        text += "; " + ", ".join(_pair(m) for m in restarted) + " clear with other joints at the pose it starts from"
    if via:
        text += "; " + ", ".join(_pair(m) for m in via) + " clear through raised via postures"
    if blocked:
        text += "; blocked: " + ", ".join(f"{_pair(m)} ({m['by']} at {m['blocked_at']:.0%} of the way)"
                                         for m in blocked) + " (robot poses numbered in scanning order)"
    return text


