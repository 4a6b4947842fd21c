"""The robot's moves between poses (vpp.planning.moves): sampled finely enough to prove them."""

import math

import numpy as np
import pytest

from vpp.planning.reach import Q_HOME, UR5E_LIMITS, Robot, fk, joint_frames, link_segments, self_collisions


def test_no_point_travels_more_than_the_step_between_samples(rng):
    """Along 30 random joint moves, every link capsule's axis ends and every corner of the
    scanner's body move less than STEP_MM between consecutive samples (a chord is no longer than
    the path, which the bound holds); and the bound is not wildly loose: some point moves more
    than a tenth of it in every move."""
    from vpp.planning.moves import STEP_MM, move_samples, travel_bounds

    from vpp.planning.candidates import BODY_CORNERS

    robot = Robot()
    bounds = travel_bounds(robot.T_flange_scanner)
    for _ in range(30):
        q0, q1 = rng.uniform(-math.pi, math.pi, (2, 6))
        qs = move_samples(q0, q1, bounds)
        assert np.allclose(qs[0], q0) and np.allclose(qs[-1], q1)
        pts = link_segments(qs).reshape(len(qs), -1, 3)
        F = joint_frames(qs)[:, 5] @ robot.T_flange_scanner
        body = np.einsum("nij,kj->nki", F[:, :3, :3], BODY_CORNERS) + F[:, None, :3, 3]
        step = np.linalg.norm(np.diff(np.concatenate([pts, body], axis=1), axis=0), axis=2).max()
        assert 0.1 * STEP_MM < step <= STEP_MM + 1e-9
    # closed form: the base alone turning by θ needs ⌈θ R₁ / step⌉ + 1 samples
    q1 = Q_HOME.copy()
    q1[0] += 1.0
    assert len(move_samples(Q_HOME, q1, bounds)) == math.ceil(1.0 * bounds[0] / STEP_MM) + 1


def test_a_move_through_the_folded_wrist_is_blocked_and_turned_the_other_way_round():
    """Wrist 2 turning by 2 rad through a posture that swings the scanner 50 mm into the forearm:
    both ends are clear of themselves, the joint move is not (the scanner against the forearm,
    near the start); the planned move turns wrist 2 the other way round, q5 − 2π, and that move
    is clear; the joints reproduce the same flange pose."""
    from vpp.planning.moves import check_move, moves_summary, plan_moves

    q_mid = np.array([2.999, -1.395, 0.823, -1.519, 2.83, -1.287])
    assert "scanner / forearm" in self_collisions(q_mid)
    q0, q1 = q_mid.copy(), q_mid.copy()
    q0[4] -= 1.0
    q1[4] += 1.0
    assert not self_collisions(q0) and not self_collisions(q1)
    robot = Robot()
    m = check_move(robot, None, q0, q1)
    assert not m.clear and m.by == "self: scanner / forearm" and 0 < m.at < 0.5
    joints, moves = plan_moves(robot, None, [q0, q1, q1])          # two exposures at the second pose
    assert len(moves) == 1
    row = moves[0]
    assert row["clear"] and row["turned"] == [5] and not row["other_branch"] and row["by"] == m.by
    assert joints[1][4] == pytest.approx(q1[4] - 2 * math.pi) and np.allclose(joints[1], joints[2])
    assert UR5E_LIMITS[4, 0] <= joints[1][4] <= UR5E_LIMITS[4, 1]
    assert np.abs(fk(joints[1]) - fk(q1)).max() < 1e-9
    assert check_move(robot, None, q0, joints[1]).clear
    assert "1→2 clear with a joint turning the other way round" in moves_summary(moves)


def test_a_move_into_the_part_is_blocked_by_the_part():
    """A point of the part on the forearm's way (its middle at half the move): the move of a robot
    that knows the part is blocked by it at about half way, and clear without it."""
    from vpp.planning.moves import check_move
    from vpp.planning.reach import Obstacle

    q0 = np.array([math.pi, -1.2, 1.4, -1.8, -math.pi / 2, 0.0])
    q1 = q0.copy()
    q1[0] += 1.0
    mid = q0.copy()
    mid[0] += 0.5
    point_base = link_segments(mid)[3].mean(axis=0)
    plain = Robot()
    obstacle = Obstacle.from_points((point_base - plain.T_base_part[:3, 3])[None])
    assert check_move(plain, None, q0, q1).clear
    m = check_move(plain.avoiding(obstacle), None, q0, q1)
    assert not m.clear and m.by == "part: forearm" and 0.1 < m.at < 0.5


def test_via_posture_keeps_the_scanners_orientation():
    from vpp.planning.moves import via_posture

    q = np.array([2.9, -1.0, 1.9, -2.4, -1.4, 0.3])
    v = via_posture(q)
    assert np.allclose(v[1:3], Q_HOME[1:3]) and v[0] == q[0] and np.allclose(v[4:], q[4:])
    assert np.abs(fk(v)[:3, :3] - fk(q)[:3, :3]).max() < 1e-9        # the same orientation, lifted


def test_a_move_blocked_whatever_the_next_pose_does_is_cleared_from_the_start_poses_other_joints():
    """The wrist-2 move of the test above under joint limits that leave the next pose no other
    joints (its wrist 2 a whole turn away is out of range, its other branches too) and the start
    pose one: wrist 2 a turn up. The move is cleared by starting from there (start_changed), the
    way round that avoids the forearm; the start's joints still put the flange where they did."""
    from vpp.planning.moves import alternatives, check_move, plan_moves

    q_mid = np.array([2.999, -1.395, 0.823, -1.519, 2.83, -1.287])
    q0, q1 = q_mid.copy(), q_mid.copy()
    q0[4] -= 1.0
    q1[4] += 1.0
    limits = np.stack([q_mid - 0.3, q_mid + 0.3], axis=1)
    limits[4] = [q0[4] - 0.1, q0[4] + 2 * math.pi + 0.1]
    robot = Robot(limits=limits)
    assert alternatives(q1, q0, robot.limits) == []
    assert not check_move(robot, None, q0, q1).clear
    joints, moves = plan_moves(robot, None, [q0, q0, q1])              # two exposures at the start
    row = moves[0]
    assert row["clear"] and row["start_changed"] and row["robot_poses"] == [1, 2]
    assert joints[0][4] == pytest.approx(q0[4] + 2 * math.pi) and np.allclose(joints[0], joints[1])
    assert np.allclose(joints[2], q1) and np.abs(fk(joints[0]) - fk(q0)).max() < 1e-9
    assert check_move(robot, None, joints[1], joints[2]).clear


def test_a_blocked_move_is_a_warning_naming_it():
    from vpp.planning.moves import blocked_note

    clear = {"from": 0, "to": 1, "robot_poses": [1, 2], "clear": True, "samples": 10}
    via = {"from": 1, "to": 2, "robot_poses": [2, 3], "clear": False, "samples": 10, "blocked_at": 0.3,
           "by": "table", "via": True}
    stuck = {"from": 2, "to": 3, "robot_poses": [3, 4], "clear": False, "samples": 10, "blocked_at": 0.05,
             "by": "part: shoulder", "via": False}
    assert blocked_note([clear, via]) is None and blocked_note([]) is None
    note = blocked_note([clear, via, stuck])
    assert note.startswith("1 of the 3 moves") and "3→4 (part: shoulder at 5% of the way)" in note
