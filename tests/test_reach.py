import math

import numpy as np
import pytest

from conftest import assert_close
from vpp.planning.reach import (POSITION_TOL_MM, Q_HOME, ROTATION_TOL_DEG, UR5E_LIMITS, Robot,
                                analytic_ik, fk, fk_batch, pose_error)

A2, A3 = -425.0, -392.2
D1, D4, D5, D6 = 162.5, 133.3, 99.7, 99.6


@pytest.fixture(scope="module")
def robot():
    return Robot()


def random_q(rng, n):
    return rng.uniform(UR5E_LIMITS[:, 0], UR5E_LIMITS[:, 1], size=(n, 6))


def test_fk_zero_is_the_documented_home():
    T = fk(np.zeros(6))
    assert_close(T[:3, 3], [A2 + A3, -(D4 + D6), D1 - D5], atol=1e-9, what="flange position")
    assert_close(T[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12, what="flange axes")
    assert_close(T[:3, 3], [-817.2, -232.9, 62.8], atol=1e-9)


@pytest.mark.parametrize("q2, q3, q4", [(-math.pi / 2, 0.0, 0.0), (-0.4, 1.1, -0.3), (0.7, -2.0, 2.5)])
def test_fk_planar_closed_form(q2, q3, q4):
    p = fk(np.array([0.0, q2, q3, q4, 0.0, 0.0]))[:3, 3]
    s234, c234 = math.sin(q2 + q3 + q4), math.cos(q2 + q3 + q4)
    x = A2 * math.cos(q2) + A3 * math.cos(q2 + q3) + D5 * s234
    z = D1 + A2 * math.sin(q2) + A3 * math.sin(q2 + q3) - D5 * c234
    assert_close(p, [x, -(D4 + D6), z], atol=1e-9)


def test_base_joint_rotates_about_base_z_and_wrist3_spins_the_flange(rng):
    q = random_q(rng, 1)[0]
    T = fk(q)
    phi = 0.7
    Rz = np.array([[math.cos(phi), -math.sin(phi), 0], [math.sin(phi), math.cos(phi), 0], [0, 0, 1]])
    assert_close(fk(q + [phi, 0, 0, 0, 0, 0])[:3, 3], Rz @ T[:3, 3], atol=1e-9)
    T6 = fk(q + [0, 0, 0, 0, 0, phi])
    assert_close(T6[:3, 3], T[:3, 3], atol=1e-9)
    assert_close(T6[:3, 2], T[:3, 2], atol=1e-12)


def test_fk_batch_matches_fk(rng):
    q = random_q(rng, 5)
    assert_close(fk_batch(q), np.stack([fk(x) for x in q]), atol=1e-9)


def test_analytic_branches_reproduce_the_pose(rng):
    for q in random_q(rng, 20):
        T = fk(q)
        sols = analytic_ik(T)
        assert 2 <= len(sols) <= 8
        wrapped = np.arctan2(np.sin(q), np.cos(q))
        assert np.abs(np.angle(np.exp(1j * (sols - wrapped)))).max(axis=1).min() < 1e-6
        for s in sols:
            dp, dr = pose_error(fk(s), T)
            assert dp < 1e-6 and dr < 1e-6


def test_ik_reproduces_random_reachable_targets(robot, rng):
    from vpp.planning.reach import clear_of_table, self_collisions

    # targets of configurations clear of the table and of themselves: each has at least that
    # branch to answer
    qs = [q for q in random_q(rng, 400) if clear_of_table(q) and not self_collisions(q)][:40]
    assert len(qs) == 40
    seeds = random_q(rng, 40)
    for i, (q, seed) in enumerate(zip(qs, seeds)):
        T_part_scanner = np.linalg.inv(robot.T_base_part) @ fk(q) @ robot.T_flange_scanner
        r = robot.ik(T_part_scanner, q0=seed if i % 2 else None)
        assert r.ok, (i, r)
        assert np.all(r.q >= UR5E_LIMITS[:, 0] - 1e-12) and np.all(r.q <= UR5E_LIMITS[:, 1] + 1e-12)
        dp, dr = pose_error(robot.flange_target(T_part_scanner), fk(r.q))
        assert dp <= POSITION_TOL_MM and dr <= ROTATION_TOL_DEG
        assert_close(robot.T_base_part @ T_part_scanner, fk(r.q) @ robot.T_flange_scanner, atol=0.01)


def test_far_target_is_unreachable(robot):
    T = np.eye(4)
    T[:3, 3] = (3000.0, 0.0, 0.0)
    assert not robot.within_reach(T)
    r = robot.ik(T)
    assert not r.ok and r.iterations == 0
    ok, q = robot.reachable([T])
    assert not ok[0] and np.isnan(q[0]).all()


def test_wrist_centre_on_the_base_axis_is_rejected_by_the_prefilter(robot):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (0.0, 0.0, 700.0)
    T_ps = np.linalg.inv(robot.T_base_part) @ T @ robot.T_flange_scanner
    assert not robot.within_reach(T_ps)
    assert not robot.ik(T_ps).ok


def test_joint_limits_are_enforced_by_the_solver():
    limits = np.stack([Q_HOME - 0.2, Q_HOME + 0.2], axis=1)
    tight = Robot(limits=limits)
    q = Q_HOME + [0.6, 0, 0, 0, 0, 0]
    T_ps = np.linalg.inv(tight.T_base_part) @ fk(q) @ tight.T_flange_scanner
    assert tight.within_reach(T_ps)
    r = tight.ik(T_ps)
    assert not r.ok and r.iterations > 0 and r.position_error_mm > 1.0
    assert np.all(r.q >= limits[:, 0]) and np.all(r.q <= limits[:, 1])
    q_in = Q_HOME + [0.1, -0.1, 0.15, 0.0, 0.1, -0.1]
    assert tight.ik(np.linalg.inv(tight.T_base_part) @ fk(q_in) @ tight.T_flange_scanner).ok


def test_scanner_looking_down_at_the_part_is_reachable_and_chains(robot):
    poses = []
    for dx in (-40.0, 0.0, 40.0):
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])      # scanner +z = part −z
        T[:3, 3] = (dx, 0.0, 219.0)
        poses.append(T)
    ok, q = robot.reachable(poses)
    assert ok.all()
    assert np.abs(np.diff(q, axis=0)).max() < 0.5  # seeded by the previous solution: nearby joints
    assert_close(fk(q[1]) @ robot.T_flange_scanner, robot.T_base_part @ poses[1], atol=0.01)


def test_home_faces_the_part():
    T = fk(Q_HOME)
    assert T[0, 3] > 0 and T[2, 2] < -0.999


def test_chained_joints_reach_the_same_poses_without_full_turns(robot, rng):
    """Poses visited in order: each joint shifted by whole turns to the value nearest the
    previous pose's, within the limits. The flange poses are unchanged; a wrist that the solver
    left a full turn away from the previous pose comes back; the elbow (±180°) is never shifted."""
    from vpp.planning.reach import fk

    lo, hi = np.array(UR5E_LIMITS).T
    qs = [rng.uniform(lo / 2, hi / 2) for _ in range(6)]
    qs[3][4] = qs[2][4] + 2 * math.pi - 0.3          # one full turn (less 0.3 rad) from the previous pose
    qs[3][4] = qs[3][4] if qs[3][4] <= hi[4] else qs[3][4] - 4 * math.pi + 0.6
    out = robot.chain(qs)
    assert np.allclose(out[0], qs[0])
    for q, c in zip(qs, out):
        assert_close(fk(c)[:3, 3], fk(q)[:3, 3], atol=1e-6, what="chained flange position")
        assert np.allclose(fk(c)[:3, :3], fk(q)[:3, :3], atol=1e-9)
        assert np.all((c >= lo - 1e-12) & (c <= hi + 1e-12)) and c[2] == q[2]
    assert abs(out[3][4] - out[2][4]) < math.pi                # no full turn between poses 2 and 3
    travel = lambda seq: sum(np.abs(np.diff(np.array(seq), axis=0)).sum(axis=1))  # noqa: E731
    assert travel(out) <= travel(qs) + 1e-9


def test_ik_takes_the_elbow_up_branch_where_elbow_down_goes_through_the_table():
    """A flange pose whose nearest branch (the seed given) puts the elbow 37 mm above the table,
    inside its housing's 75 mm radius: IK answers the elbow-up branch of the same pose instead,
    and a robot reaching it only elbow-down (that branch's joint limits) answers not reachable."""
    from vpp.planning.reach import TABLE_CLEARANCE_MM, clear_of_table, joint_origins, table_gaps

    q_down = np.array([math.pi, 0.3, -1.2, -0.5, -math.pi / 2, 0.0])
    elbow_z = 162.5 - 425.0 * math.sin(0.3)
    assert joint_origins(q_down)[1, 2] == pytest.approx(elbow_z)   # the elbow, closed form
    # the elbow housing's capsule runs along the elbow axis (horizontal here): its lowest point
    # is the elbow's height less its 75 mm radius
    assert table_gaps(q_down)[2] == pytest.approx(elbow_z - 75.0)
    assert not clear_of_table(q_down)
    robot = Robot()
    T = np.linalg.inv(robot.T_base_part) @ fk(q_down) @ robot.T_flange_scanner
    r = robot.ik(T, q0=q_down)
    assert r.ok and clear_of_table(r.q) and table_gaps(r.q).min() >= TABLE_CLEARANCE_MM
    assert r.position_error_mm <= 0.01 and r.q[2] > 0 > q_down[2]           # the elbow bent the other way
    # joint limits that admit only that branch's neighbourhood: no solution clear of the table
    low = Robot(limits=np.stack([q_down - 0.3, q_down + 0.3], axis=1))
    r = low.ik(T, q0=q_down)
    assert not r.ok and r.position_error_mm <= 0.01 and not clear_of_table(r.q)
    assert r.why == "table" and r.links == ()


def test_a_housing_near_the_table_is_caught_where_its_joint_point_is_clear():
    """The elbow 60 mm above the table: its joint point clears the former 50 mm rule, but the
    75 mm housing reaches 15 mm into the table; lifted to 75 + 10 mm it is clear, at 84 mm not."""
    from vpp.planning.reach import clear_of_table, joint_origins, table_gaps

    for elbow_z, clear in ((60.0, False), (84.0, False), (86.0, True)):
        q1 = math.asin((162.5 - elbow_z) / 425.0)          # the upper arm tilted down to put the elbow there
        q = np.array([math.pi, q1, -q1 - 0.2, -math.pi / 2, -math.pi / 2, 0.0])   # the forearm rising from it
        assert joint_origins(q)[1, 2] == pytest.approx(elbow_z)
        assert table_gaps(q).min() == pytest.approx(elbow_z - 75.0)
        assert clear_of_table(q) is clear


# --- the links against the part -----------------------------------------------------------------

S_OFF, E_OFF = 138.0, 7.0          # the upper arm's and forearm's offsets along z1 (UR's ROS 2 description)
R_FOREARM = 57.0


def forearm_closed_form(q):
    """The forearm's axis (start, end) from the DH table by hand: in the arm's plane (x1 =
    (c1, s1, 0), y1 = base z), P2 = P1 + a2 (c2 x1 + s2 y1), P3 = P2 + a3 (c23 x1 + s23 y1),
    moved E_OFF along z1 = (s1, −c1, 0)."""
    c1, s1 = math.cos(q[0]), math.sin(q[0])
    x1, y1, z1 = np.array([c1, s1, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([s1, -c1, 0.0])
    P1 = np.array([0.0, 0.0, D1])
    P2 = P1 + A2 * (math.cos(q[1]) * x1 + math.sin(q[1]) * y1)
    P3 = P2 + A3 * (math.cos(q[1] + q[2]) * x1 + math.sin(q[1] + q[2]) * y1)
    return P2 + E_OFF * z1, P3 + E_OFF * z1, x1, y1, z1


def test_link_segments_follow_the_physical_links():
    """The upper arm and forearm are offset from the DH plane (138 and 7 mm along z1), the wrist 1
    housing runs from the forearm's end to P4 = P3 + d4 z1 and the wrist 2 housing from P4 to P5."""
    from vpp.planning.reach import LINK_NAMES, joint_origins, link_segments

    q = np.array([0.4, -0.9, 1.3, -0.7, 0.6, 0.2])
    seg = link_segments(q)
    P = joint_origins(q)
    a, b, x1, y1, z1 = forearm_closed_form(q)
    assert LINK_NAMES == ("shoulder", "upper arm", "elbow", "forearm", "wrist 1", "wrist 2")
    assert_close(seg[3], [a, b], atol=1e-9, what="forearm")
    assert_close(seg[1], [P[0] + S_OFF * z1, P[1] + S_OFF * z1], atol=1e-9, what="upper arm")
    assert_close(seg[4], [b, P[2] + D4 * z1], atol=1e-9, what="wrist 1")
    assert_close(seg[4][1], P[3], atol=1e-9)
    assert_close(seg[5], [P[3], P[4]], atol=1e-9, what="wrist 2")
    assert np.linalg.norm(seg[5][1] - seg[5][0]) == pytest.approx(D5)


def test_forearm_clearance_from_a_point_in_closed_form():
    """A point 100 mm from the forearm's axis, beside its middle and away from the other links: the
    links are clear of it at a clearance of d − 1 (d = 100 − 57, the forearm's radius) and the
    forearm, and only it, collides at d + 1."""
    from vpp.planning.reach import colliding_links, links_clear_of

    q = np.array([0.4, -0.9, 1.3, -0.7, 0.6, 0.2])
    a, b, x1, y1, z1 = forearm_closed_form(q)
    u = (b - a) / np.linalg.norm(b - a)
    n = np.cross(u, z1)                       # in the arm's plane, perpendicular to the forearm
    n *= np.sign(n[2])                        # above it
    point = 0.5 * (a + b) + 100.0 * n
    d = 100.0 - R_FOREARM
    assert links_clear_of(q, point[None], d - 1)
    assert colliding_links(q, point[None], d + 1) == ["forearm"]
    assert not links_clear_of(q, point[None], d + 1)


def test_forearm_clearance_from_a_box_in_closed_form():
    """At q = 0 the forearm lies along base −x at height d1, 7 mm out along −y; a meshed box under
    its middle, top face 30 mm below the capsule: clear at clearance 29, the forearm collides at
    31. A box wholly around the forearm (no face within reach of it) collides too (the inside of
    a closed mesh counts), while its corner points alone do not."""
    from vpp.planning.reach import Obstacle, colliding_links, links_clear_of, link_segments, segment_triangle_distance
    from scenes import box_mesh

    q = np.zeros(6)
    assert_close(link_segments(q)[3], [[A2, -E_OFF, D1], [A2 + A3, -E_OFF, D1]], atol=1e-9)
    top = D1 - R_FOREARM - 30.0
    v, f = box_mesh([-700.0, -50.0, 0.0], [-550.0, 50.0, top], subdivisions=2)
    box = Obstacle.from_mesh(v, f)
    assert links_clear_of(q, box, 29.0)
    assert colliding_links(q, box, 31.0) == ["forearm"]
    # the same box given as a frame away from the base: the check moves the links into its frame
    T_base_box = np.eye(4)
    T_base_box[:3, 3] = (10.0, 0.0, 0.0)
    moved = Obstacle.from_mesh(v - T_base_box[:3, 3], f)
    assert colliding_links(q, moved, 31.0, T_obstacle_base=np.linalg.inv(T_base_box)) == ["forearm"]
    assert links_clear_of(q, moved, 29.0, T_obstacle_base=np.linalg.inv(T_base_box))
    # wholly inside a big box, 175 mm or more from each face
    v, f = box_mesh([-1000.0, -300.0, -100.0], [-250.0, 300.0, 400.0])
    big = Obstacle.from_mesh(v, f)
    seg = link_segments(q)[3]
    assert segment_triangle_distance(seg[0], seg[1], v[f]).min() > 150.0
    assert "forearm" in colliding_links(q, big, 10.0)
    assert links_clear_of(q, v, 10.0)           # its eight corners as points: nothing near


def test_segment_triangle_distance_closed_forms():
    from vpp.planning.reach import segment_triangle_distance

    tri = np.array([[[0.0, 0, 0], [10, 0, 0], [0, 10, 0]]])
    d = lambda p0, p1: float(segment_triangle_distance(np.array(p0, float), np.array(p1, float), tri)[0])  # noqa: E731
    assert d([1, 1, 5], [3, 2, 7]) == pytest.approx(5.0)              # above the inside: the lower end
    assert d([1, 1, -5], [2, 2, 5]) == 0.0                              # through it
    assert d([2, 2, 3], [8, 2, 3]) == pytest.approx(3.0)              # parallel, above it
    assert d([-3, -4, 0], [-3, 20, 0]) == pytest.approx(3.0)          # in its plane, beside an edge
    assert d([20, -5, 2], [20, 5, 2]) == pytest.approx(math.hypot(10, 2))  # nearest its corner (10, 0, 0)
    # a skew segment past the hypotenuse: the distance between two lines, in closed form
    assert d([10, 10, -10], [10, 10, 10]) == pytest.approx(10 / math.sqrt(2))
    point = np.repeat(np.array([[3.0, 4.0, 12.0]])[:, None], 3, axis=1)   # a triangle of one point
    assert segment_triangle_distance(np.array([0.0, 0, 0]), np.array([6.0, 8, 0]), point)[0] == pytest.approx(12.0)


def test_ik_takes_another_branch_where_the_seed_branch_forearm_hits_the_part():
    """A point of the part on the axis of the seed branch's forearm: the robot that knows the part
    answers another branch of the same flange pose, its links clear of the point; one whose joint
    limits admit only the seed's neighbourhood answers not reachable, because of the part, naming
    the forearm; the robot that does not know the part answers the seed branch."""
    from vpp.planning.reach import LINK_CLEARANCE_MM, Obstacle, colliding_links, link_segments, links_clear_of

    q_seed = np.array([math.pi, -1.2, 1.4, -1.8, -math.pi / 2, 0.0])
    assert clear_of_table_(q_seed)
    point_base = link_segments(q_seed)[3].mean(axis=0)           # the forearm's middle
    assert colliding_links(q_seed, point_base[None]) == ["forearm"]
    plain = Robot()
    T = np.linalg.inv(plain.T_base_part) @ fk(q_seed) @ plain.T_flange_scanner
    obstacle = Obstacle.from_points((point_base - plain.T_base_part[:3, 3])[None])   # in the part frame
    r0 = plain.ik(T, q0=q_seed)
    assert r0.ok and np.abs(r0.q - q_seed).max() < 1e-6                   # without the part: the seed branch
    robot = plain.avoiding(obstacle)
    r = robot.ik(T, q0=q_seed)
    assert r.ok and r.why is None and r.position_error_mm <= POSITION_TOL_MM
    assert np.abs(np.angle(np.exp(1j * (r.q - q_seed)))).max() > 0.3      # another branch
    assert links_clear_of(r.q, point_base[None], LINK_CLEARANCE_MM) and clear_of_table_(r.q)
    ok, q, why = robot.reachable([T], reasons=True)
    assert ok[0] and why == [None]
    near = Robot(limits=np.stack([q_seed - 0.3, q_seed + 0.3], axis=1)).avoiding(obstacle)
    r = near.ik(T, q0=q_seed)
    assert not r.ok and r.why == "part" and r.links == ("forearm",) and r.position_error_mm <= POSITION_TOL_MM
    ok, q, why = near.reachable([T], reasons=True)
    assert not ok[0] and np.isnan(q[0]).all() and why == ["part"]
    # placed elsewhere, the part's geometry goes with it (it is in the part frame)
    moved = near.placed_at(plain.T_base_part)
    assert moved.obstacle is obstacle and not moved.ik(T, q0=q_seed).ok


def clear_of_table_(q):
    from vpp.planning.reach import clear_of_table

    return clear_of_table(q)


def test_example_part_poses_stay_reachable_with_the_links_checked():
    """The pocket example (as `vpp plan` places it by default, coarse mesh): its candidate poses are
    still reachable with the links checked against the part, every answer's links clear of it."""
    from vpp.planning.plan import reachable_candidates
    from vpp.planning.reach import LINK_CLEARANCE_MM, Obstacle, links_clear_of
    from vpp.planning.roi import load_roi
    from vpp.simulation.part import load_part
    from vpp.simulation.scanner import Scanner

    from conftest import EXAMPLES

    part = load_part(EXAMPLES / "pocket" / "part.step", edge_length=4.0)
    roi = load_roi(EXAMPLES / "pocket" / "roi.json", part)
    robot = Robot()
    rejected = {}
    cands, joints, out = reachable_candidates(part, Scanner.preset(), roi.mask(part), robot, "fov", 0, None,
                                              lambda m: None, rejected=rejected)
    assert len(cands) > 100 and len(cands) > 10 * len(out)
    assert sum(rejected.values()) == len({c.view for c in out})
    assert set(rejected) == {"reach", "table", "self", "part"}
    ob = Obstacle.from_mesh(part.vertices, part.triangles)
    T_part_base = np.linalg.inv(robot.T_base_part)
    for q in list(joints.values())[::10]:
        assert links_clear_of(q, ob, LINK_CLEARANCE_MM, T_obstacle_base=T_part_base)
    # and clear of itself: no joints of the arm folded into itself or into its scanner
    from vpp.planning.reach import self_collisions
    assert not any(self_collisions(q, robot.T_flange_scanner) for q in joints.values())


def test_a_part_around_the_shoulder_makes_every_pose_unreachable_because_of_the_links():
    """A 1.2 m slab 100 mm thick with the robot's base at its middle (part_in_base = 0): the
    shoulder housing (axis at d1 = 162.5 mm, radius 75 mm) dips into it in every configuration,
    so no candidate pose is reachable, and the plan says it is the links that hit the part."""
    import trimesh

    from vpp.planning.plan import plan
    from vpp.planning.reach import part_placement
    from vpp.planning.roi import parse_roi
    from vpp.simulation.part import Part
    from vpp.simulation.scanner import Scanner
    from scenes import box_mesh

    v, f = box_mesh([-600.0, -600.0, 0.0], [600.0, 600.0, 100.0])
    up = np.asarray(trimesh.Trimesh(v, f, process=False).face_normals)[:, 2] > 0.5
    part = Part(v, f, np.where(up, 1, 2))
    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1]}]}, part)
    opts = dict(n_cap=12, standoffs=(200.0, 240.0), normals_per_face=4, rolls_deg=(0.0,), exposures_us=(400.0,))
    said = []
    p = plan(part, roi, Scanner.preset(), coverage="fov", candidate_options=opts,
             robot=Robot(part_in_base=part_placement((0.0, 0.0, 0.0))), progress=said.append)
    why = p.solver["unreachable_poses"]
    assert p.candidates == 0 and not p.poses and why["part"] > 0 and why["table"] == 0
    assert any(f"{why['part']} of {sum(why.values())} poses rejected" in m and "links through the part" in m
               for m in said)
    assert p.specs[0]["status"] == "unreachable"
    assert f"puts the arm's links through the part: {why['part']} poses" in p.specs[0]["reason"]


def test_an_open_mesh_has_no_inside():
    """A closed box is a solid (a forearm inside it collides); the same box without its top is
    open: the forearm inside it, far from every face, is clear, as in an open tray."""
    from vpp.planning.reach import Obstacle, colliding_links
    from scenes import box_mesh

    v, f = box_mesh([-1000.0, -300.0, -100.0], [-250.0, 300.0, 400.0])
    closed = Obstacle.from_mesh(v, f)
    top = v[f][:, :, 2].min(axis=1) > 399.0
    tray = Obstacle.from_mesh(v, f[~top])
    assert closed.solid and not tray.solid and top.sum() == 2
    # (the upper arm crosses the box's face x = -250 either way)
    assert "forearm" in colliding_links(np.zeros(6), closed) and colliding_links(np.zeros(6), tray) == ["upper arm"]


def test_segment_box_distance_against_dense_sampling_and_closed_forms(rng):
    """Exact segment–box distances: equal to the least distance over 200 001 points along each of
    200 random segments (never above it, within the sampling's 0.002 mm), and three closed forms."""
    from vpp.planning.reach import segment_box_distance

    lo, hi = np.array([-100.0, -35.0, -130.0]), np.array([100.0, 35.0, 10.0])
    p0, p1 = rng.uniform(-300, 300, (200, 3)), rng.uniform(-300, 300, (200, 3))
    d = segment_box_distance(p0, p1, lo, hi)
    t = np.linspace(0.0, 1.0, 200_001)[:, None]
    dense = np.array([np.linalg.norm((pts := a + t * (b - a)) - np.clip(pts, lo, hi), axis=1).min()
                      for a, b in zip(p0, p1)])
    assert np.all(d <= dense + 1e-9) and np.abs(d - dense).max() < 2e-3
    assert (d == 0).sum() >= 10 and (d > 50).sum() >= 10            # both kinds drawn
    # parallel to the top face, 7 mm above it and overhanging both ends: 7
    assert segment_box_distance([-300, 0, 17], [300, 0, 17], lo, hi)[0] == pytest.approx(7.0)
    # through the box: 0; a point beside a corner: the corner's distance
    assert segment_box_distance([0, -200, -60], [0, 200, -60], lo, hi)[0] == 0.0
    assert segment_box_distance([103, 39, 22], [103, 39, 22], lo, hi)[0] == pytest.approx(13.0)
    # a segment passing a vertical edge diagonally: its closest point lies inside the segment
    assert segment_box_distance([115, 25, -60], [95, 45, -60], lo, hi)[0] == pytest.approx(2.5 * math.sqrt(2))


@pytest.mark.parametrize("q3", np.linspace(2.0, 3.1, 12))
def test_the_folded_elbow_brings_the_forearm_into_the_shoulder_in_closed_form(q3):
    """The forearm's capsule (its axis 7 mm along the elbow axis from the arm's plane) and the
    shoulder housing's (on the shoulder's DH origin, 0–138 mm along that axis) overlap along the
    axis, so their gap is the in-plane distance from the shoulder to the segment elbow–wrist 1,
    less both radii (75 + 57 mm): a 2-D closed form from |a2| = 425 and |a3| = 392.2 mm and q3.
    The pair is a collision exactly where that gap is under the 5 mm clearance."""
    from vpp.planning.reach import SELF_CLEARANCE_MM, self_collisions, self_gaps

    q = np.array([math.pi, -math.pi / 2, q3, -1.0, -math.pi / 2, 0.0])
    elbow = np.array([425.0, 0.0])
    wrist = elbow + 392.2 * np.array([math.cos(q3), math.sin(q3)])
    d = wrist - elbow
    t = np.clip(-(elbow @ d) / (d @ d), 0.0, 1.0)
    gap = np.linalg.norm(elbow + t * d) - 75.0 - 57.0
    assert self_gaps(q)[("shoulder", "forearm")] == pytest.approx(gap, abs=1e-6)
    assert ("shoulder / forearm" in self_collisions(q)) == (gap < SELF_CLEARANCE_MM)


def test_ik_takes_another_branch_where_the_seed_branch_swings_the_scanner_into_the_arm():
    """A flange pose whose seed branch puts the scanner's housing 50 mm into the forearm: IK
    answers another branch of the same pose, clear of itself; a robot whose joint limits admit only
    the seed's neighbourhood answers not reachable because of that (``why == "self"``, naming the
    pairs), and one built without the check (``self_clearance_mm=None``) answers the seed."""
    from vpp.planning.reach import clear_of_table, self_collisions, self_gaps

    q_seed = np.array([2.999, -1.395, 0.823, -1.519, 2.83, -1.287])
    gaps = self_gaps(q_seed)
    assert gaps[("scanner", "forearm")] < -40 and gaps[("scanner", "wrist 1")] < -30 and clear_of_table(q_seed)
    assert self_collisions(q_seed) == ["scanner / forearm", "scanner / wrist 1"]
    robot = Robot()
    T = np.linalg.inv(robot.T_base_part) @ fk(q_seed) @ robot.T_flange_scanner
    r = robot.ik(T, q0=q_seed)
    assert r.ok and r.position_error_mm <= POSITION_TOL_MM and not self_collisions(r.q)
    assert np.abs(np.angle(np.exp(1j * (r.q - q_seed)))).max() > 0.3       # another branch
    near = Robot(limits=np.stack([q_seed - 0.3, q_seed + 0.3], axis=1))
    r = near.ik(T, q0=q_seed)
    assert not r.ok and r.why == "self" and r.links == ("scanner / forearm", "scanner / wrist 1")
    assert r.position_error_mm <= POSITION_TOL_MM
    ok, q, why = near.reachable([T], reasons=True)
    assert not ok[0] and why == ["self"]
    blind = Robot(self_clearance_mm=None)
    r = blind.ik(T, q0=q_seed)
    assert r.ok and np.abs(r.q - q_seed).max() < 1e-6
    # the default mount keeps the housing's back in front of the flange face
    from vpp.planning.candidates import BODY_MIN
    assert robot.T_flange_scanner[2, 3] + BODY_MIN[2] > 0


def test_the_home_posture_is_clear_of_itself():
    from vpp.planning.reach import SELF_CLEARANCE_MM, self_gaps

    assert min(self_gaps(Q_HOME).values()) > SELF_CLEARANCE_MM
    with pytest.raises(ValueError, match="self_clearance_mm"):
        Robot(self_clearance_mm=-1.0)


@pytest.mark.parametrize("z, overlap", [(60.0, 45.0), (100.0, 30.0), (120.0, 10.0), (140.0, 0.0), (200.0, 0.0)])
def test_a_mount_that_puts_the_housing_into_the_wrist_is_measured_in_closed_form(z, overlap):
    """The housing (130 mm behind the projector's centre) on a mount z mm out along the flange axis:
    its back at z − 130 in the flange frame, wrist 3's axis ending 45 mm (its radius) behind the
    face, so it reaches min(45, 130 − z) mm into wrist 3 for z > 85, 45 mm (the axis inside the
    box) below; turning the scanner about the flange axis changes nothing."""
    from vpp.planning.reach import _translation, mount_overlap

    T = _translation(0.0, 0.0, z)
    assert mount_overlap(T) == pytest.approx(overlap)
    c, s = math.cos(0.7), math.sin(0.7)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    assert mount_overlap(T) == pytest.approx(overlap)
    assert mount_overlap() == 0.0




def test_surface_lower_bounds_never_pass_the_exact_distance(rng):
    """Obstacle.surface_lower_bounds: for 300 random segments about a meshed box (60 × 40 × 25 mm),
    never above the exact least segment–triangle distance, and within 25 mm of it (the 10 mm
    spacing and the triangles' radius); 0 for a segment through it. within(surface_only=True)
    calls a segment wholly inside the solid clear, and the default calls it hitting."""
    from scenes import faced_box
    from vpp.planning.reach import Obstacle, segment_triangle_distance

    box = faced_box()
    ob = Obstacle.from_mesh(box.vertices, box.triangles)
    seg = rng.uniform([-150, -150, -100], [150, 150, 150], (300, 2, 3))
    bound = ob.surface_lower_bounds(seg)
    tri = box.vertices[box.triangles]
    exact = np.array([segment_triangle_distance(a, b, tri).min() for a, b in seg])
    assert np.all(bound <= exact + 1e-9) and np.all(exact - bound < 25.0)
    capped = ob.surface_lower_bounds(seg, upto=30.0)            # the same below 30 mm, ≥ 30 above
    assert np.allclose(capped[bound < 30.0], bound[bound < 30.0]) and np.all(capped[bound >= 30.0] >= 30.0)
    assert ob.surface_lower_bounds(np.array([[[0, 0, -50.0], [0, 0, 80.0]]]))[0] == 0.0
    inside = np.array([[[-10, 0, 12.0], [10, 0, 12.0]]])
    assert ob.surface_lower_bounds(inside)[0] > 0
    assert ob.within(inside, 5.0)[0] and not ob.within(inside, 5.0, surface_only=True)[0]
