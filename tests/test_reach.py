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
    from vpp.planning.reach import clear_of_table

    # targets of configurations clear of the table: each has at least that branch to answer
    qs = [q for q in random_q(rng, 200) if clear_of_table(q)][:40]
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
    inside a housing's radius: IK answers the elbow-up branch of the same pose instead, and a
    robot reaching it only elbow-down (that branch's joint limits) answers not reachable."""
    from vpp.planning.reach import TABLE_CLEARANCE_MM, clear_of_table, joint_origins

    q_down = np.array([math.pi, 0.3, -1.2, -0.5, -math.pi / 2, 0.0])
    assert joint_origins(q_down)[1, 2] == pytest.approx(162.5 - 425.0 * math.sin(0.3))   # the elbow, closed form
    assert not clear_of_table(q_down)
    robot = Robot()
    T = np.linalg.inv(robot.T_base_part) @ fk(q_down) @ robot.T_flange_scanner
    r = robot.ik(T, q0=q_down)
    assert r.ok and clear_of_table(r.q) and joint_origins(r.q)[1:4, 2].min() >= TABLE_CLEARANCE_MM
    assert r.position_error_mm <= 0.01 and r.q[2] > 0 > q_down[2]           # the elbow bent the other way
    # joint limits that admit only that branch's neighbourhood: no solution clear of the table
    low = Robot(limits=np.stack([q_down - 0.3, q_down + 0.3], axis=1))
    r = low.ik(T, q0=q_down)
    assert not r.ok and r.position_error_mm <= 0.01 and not clear_of_table(r.q)
