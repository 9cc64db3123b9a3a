"""ErgoJr constants and forward kinematics against the check poses of the robot spec (§1.3)."""

import numpy as np
import pytest

from imgep.envs.ergojr.kinematics import (
    ANGLE_LIMITS_DEG,
    DMP_HIGH_DEG,
    DMP_LOW_DEG,
    JOINT_NAMES,
    MOTOR_IDS,
    ORIENTATIONS,
    dmp_to_degrees,
    end_effector,
    forward_kinematics,
    forward_kinematics_urdf,
)

TOLERANCE_M = 0.003  # the spec quotes its check values to 1 mm


def pose(**joints: float) -> np.ndarray:
    q = np.zeros(6)
    for name, value in joints.items():
        q[JOINT_NAMES.index(name)] = value
    return q


def radius_height(point: np.ndarray) -> tuple[float, float]:
    return float(np.hypot(point[0], point[1])), float(point[2])


def test_constants():
    assert JOINT_NAMES == ("m1", "m2", "m3", "m4", "m5", "m6")
    assert MOTOR_IDS == (1, 2, 3, 4, 5, 6)
    assert ORIENTATIONS == (1, -1, -1, 1, -1, -1)
    assert ANGLE_LIMITS_DEG[0] == (-150.0, 150.0) and ANGLE_LIMITS_DEG[1] == (-90.0, 125.0)
    assert all(limits == (-90.0, 90.0) for limits in ANGLE_LIMITS_DEG[2:])


def test_dmp_to_degrees_maps_the_bounds_linearly():
    np.testing.assert_allclose(dmp_to_degrees(-np.ones(6)), DMP_LOW_DEG)
    np.testing.assert_allclose(dmp_to_degrees(np.ones(6)), DMP_HIGH_DEG)
    np.testing.assert_allclose(
        dmp_to_degrees(np.zeros((2, 3, 6))), np.broadcast_to([0, -20, -10, 0, -15, 10], (2, 3, 6))
    )


def test_zero_pose():
    points = forward_kinematics(np.zeros(6))
    assert points.shape == (6, 3)
    np.testing.assert_allclose(points[-1], [0.0, -0.172, 0.156], atol=TOLERANCE_M)
    np.testing.assert_allclose(points[0], [0.0, 0.0, 0.0568], atol=1e-4)  # the shoulder axis
    np.testing.assert_allclose(points[:3, :2], 0.0, atol=1e-4)  # the column is vertical ...
    np.testing.assert_allclose(points[3:, 2], 0.1558, atol=1e-3)  # ... and the head horizontal


@pytest.mark.parametrize(
    ("q", "expected"),
    [
        (pose(m2=-26, m3=59, m5=-30, m6=78), (0.106, 0.045)),  # APEX joystick 'rest'
        (pose(m2=60, m3=-37, m5=-50, m6=96), (0.182, 0.066)),  # APEX joystick 'extended'
        (np.array([0, -15.4, 35.34, 0, -15.69, 71.99]), (0.117, 0.063)),  # APEX go_to_start
    ],
)
def test_check_poses_put_the_tip_at_ball_height(q, expected):
    r, z = radius_height(end_effector(q))
    assert r == pytest.approx(expected[0], abs=TOLERANCE_M)
    assert z == pytest.approx(expected[1], abs=TOLERANCE_M)


def test_closed_form_matches_the_urdf_chain(rng):
    q = rng.uniform(-150, 150, (500, 6))
    np.testing.assert_allclose(forward_kinematics(q), forward_kinematics_urdf(q), atol=1e-6)


def test_batched_equals_per_pose(rng):
    q = rng.uniform(-150, 150, (4, 5, 6))
    batched = forward_kinematics(q)
    assert batched.shape == (4, 5, 6, 3)
    single = np.array([[forward_kinematics(q[i, j]) for j in range(5)] for i in range(4)])
    np.testing.assert_allclose(batched, single, rtol=0, atol=1e-12)
    np.testing.assert_allclose(end_effector(q), batched[..., 5, :], rtol=0, atol=0)


def test_m1_turns_the_whole_arm_about_the_vertical(rng):
    q = rng.uniform(-90, 90, (20, 6))
    q[:, 0] = 0.0
    base = forward_kinematics(q)
    for angle in (35.0, -120.0):
        turned = forward_kinematics(q + [angle, 0, 0, 0, 0, 0])
        a = np.deg2rad(angle)  # m1's axis is −z: a positive angle turns the arm clockwise seen from above
        rotation = np.array([[np.cos(a), np.sin(a), 0], [-np.sin(a), np.cos(a), 0], [0, 0, 1]])
        np.testing.assert_allclose(turned, base @ rotation.T, atol=1e-6)


def test_link_lengths_do_not_depend_on_the_pose(rng):
    points = forward_kinematics(rng.uniform(-150, 150, (50, 6)))
    lengths = np.linalg.norm(np.diff(points, axis=-2), axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(lengths[0], lengths.shape), atol=1e-6)
    np.testing.assert_allclose(lengths[0, [0, 3, 4]], [0.054, 0.054, 0.07], atol=1e-9)


def test_bad_shape_is_rejected():
    with pytest.raises(ValueError, match="shape"):
        forward_kinematics(np.zeros(5))
