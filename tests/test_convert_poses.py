"""Actions, state and body motion from poses: straight line, left turn, NED->FLU, yaw wrap, stationary."""

import math

import numpy as np
import pytest
from fixtures_convert import circle_poses, ned_from_flu

from dataset_conversion.errors import ConversionError
from dataset_conversion.poses import (
    body_motion,
    check_poses,
    compose,
    hold_commands,
    interpolate_poses,
    invert,
    ned_to_flu,
    planar_actions,
    quat_from_euler,
    relative_to_first,
)

DT = 0.1


def test_straight_line_forward_along_any_heading():
    for heading in (0.0, 1.0, -2.5):
        poses = circle_poses(6, w=0.0, yaw0=heading)
        a = planar_actions(poses, DT)
        np.testing.assert_allclose(a, np.tile([0.5, 0.0, 0.0], (5, 1)), atol=1e-6)
        m = body_motion(poses)
        np.testing.assert_allclose(m, np.tile([0.05, 0, 0, 0, 0, 0], (5, 1)), atol=1e-6)


def test_left_turn_is_positive_yaw_rate_in_flu():
    poses = circle_poses(20, w=0.4)
    a = planar_actions(poses, DT)
    # chord of a circular arc: v_forward = v * sinc-ish, v_left = v * (theta/2) to first order
    theta = 0.4 * DT
    np.testing.assert_allclose(a[:, 2], 0.4, atol=1e-6)
    np.testing.assert_allclose(a[:, 0], 0.5 * math.sin(theta) / theta, atol=1e-6)
    np.testing.assert_allclose(a[:, 1], 0.5 * (1 - math.cos(theta)) / theta, atol=1e-6)
    assert (a[:, 1] > 0).all()  # the chord leans left for a left turn
    m = body_motion(poses)
    np.testing.assert_allclose(m[:, 5], theta, atol=1e-6)  # dyaw
    np.testing.assert_allclose(m[:, 3:5], 0, atol=1e-9)


def test_ned_to_flu_flips_lateral_and_yaw_signs():
    flu = circle_poses(10, w=0.3)
    ned = ned_from_flu(flu)
    assert (ned[1:, 1] < 0).all()  # in NED a left turn drifts to negative y (y points right)
    back = ned_to_flu(ned)
    np.testing.assert_allclose(back, flu, atol=1e-12)
    a = planar_actions(back, DT)
    assert (a[:, 2] > 0).all() and (a[:, 1] > 0).all()
    # A NED body pitched nose-up (positive pitch about the right axis) is a FLU body with negative pitch.
    q_ned = quat_from_euler(0.0, 0.2, 0.0)
    q_flu = ned_to_flu(np.concatenate([[0, 0, -1.0], q_ned])[None])[0]
    np.testing.assert_allclose(q_flu[3:], quat_from_euler(0.0, -0.2, 0.0), atol=1e-12)
    assert q_flu[2] == pytest.approx(1.0)  # z down -1 is up +1


def test_yaw_wraps_around_pi():
    yaw = np.array([math.pi - 0.05, -math.pi + 0.05])  # +0.1 rad through the +-pi seam
    poses = np.concatenate([np.zeros((2, 3)), quat_from_euler(np.zeros(2), np.zeros(2), yaw)], 1)
    a = planar_actions(poses, DT)
    assert a[0, 2] == pytest.approx(1.0, abs=1e-5)
    assert body_motion(poses)[0, 5] == pytest.approx(0.1, abs=1e-6)


def test_stationary_robot_gives_zero_motion():
    poses = np.tile(np.concatenate([[1.0, -2.0, 0.3], quat_from_euler(0.1, -0.05, 2.0)]), (5, 1))
    np.testing.assert_allclose(planar_actions(poses, DT), 0, atol=1e-7)
    np.testing.assert_allclose(body_motion(poses), 0, atol=1e-7)
    rel = relative_to_first(poses)
    np.testing.assert_allclose(rel, np.tile([0, 0, 0, 0, 0, 0, 1], (5, 1)), atol=1e-6)


def test_relative_state_is_start_relative_and_composes_back():
    poses = circle_poses(8, w=0.3, yaw0=1.2) + np.array([5.0, -3.0, 0.2, 0, 0, 0, 0])
    rel = relative_to_first(poses).astype(np.float64)
    np.testing.assert_allclose(rel[0], [0, 0, 0, 0, 0, 0, 1], atol=1e-7)
    np.testing.assert_allclose(compose(poses[0], rel)[:, :3], poses[:, :3], atol=1e-5)
    # body motion is invariant to where the episode starts
    np.testing.assert_allclose(body_motion(rel), body_motion(poses), atol=1e-5)
    np.testing.assert_allclose(compose(invert(poses), poses)[:, 6], 1.0, atol=1e-9)


def test_interpolation_linear_and_slerp():
    src = np.array([0, 100], dtype=np.int64)
    q = quat_from_euler(np.zeros(2), np.zeros(2), np.array([0.0, 1.0]))
    poses = np.concatenate([np.array([[0, 0, 0], [2.0, 4.0, 0]]), q], 1)
    out, inside = interpolate_poses(src, poses, np.array([25, 50, 150]), "test")
    np.testing.assert_allclose(out[0, :3], [0.5, 1.0, 0], atol=1e-12)
    np.testing.assert_allclose(out[1, 3:], quat_from_euler(0.0, 0.0, 0.5), atol=1e-12)
    assert inside.tolist() == [True, True, False]


def test_bad_poses_are_errors_naming_the_row():
    poses = circle_poses(4)
    poses[2, 0] = np.nan
    with pytest.raises(ConversionError, match=r"odometry.csv: pose 2 is not finite"):
        check_poses(poses, "odometry.csv")
    with pytest.raises(ConversionError, match="not strictly increasing at row 2"):
        interpolate_poses(np.array([0, 10, 10]), circle_poses(3), np.array([5]), "odom")


def test_commands_zero_order_hold_with_timeout():
    cmd_ns = np.array([0, 100_000_000], dtype=np.int64)
    cmds = np.array([[0.5, 0, 0.1], [0.7, 0, -0.1]], dtype=np.float32)
    q = np.array([-1, 50_000_000, 150_000_000, 700_000_000], dtype=np.int64)
    out = hold_commands(cmd_ns, cmds, q, timeout_s=0.5)
    np.testing.assert_allclose(out, [[0, 0, 0], [0.5, 0, 0.1], [0.7, 0, -0.1], [0, 0, 0]])
