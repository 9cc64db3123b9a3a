"""Poppy ErgoJr DMP ranges and 3D forward kinematics (robot spec §1.1, §1.3).

The chain is pypot's ``IKChain`` of the ErgoJr: the joints of ``poppy_ergo_jr.urdf`` (each a translation, a fixed
roll-pitch-yaw rotation, then a rotation about the joint axis) and a tool tip 0.07 m along −z of the last frame.
Joint angles are given in the joint convention (what pypot reports); the chain turns the raw motor angle
``orientation · q``. Base frame: z up from the base plate, the arm points along −y at the zero pose.
"""

from __future__ import annotations

import numpy as np

from imgep.hardware.joints import ANGLE_LIMITS_DEG, JOINT_NAMES, MOTOR_IDS, ORIENTATIONS
from imgep.portable import sincos

__all__ = [
    "ANGLE_LIMITS_DEG",
    "DMP_HIGH_DEG",
    "DMP_LOW_DEG",
    "JOINT_NAMES",
    "MOTOR_IDS",
    "ORIENTATIONS",
    "TIP_M",
    "POINT_NAMES",
    "dmp_to_degrees",
    "end_effector",
    "forward_kinematics",
    "forward_kinematics_urdf",
]
DMP_LOW_DEG = (-180.0, -40.0, -50.0, -70.0, -50.0, -50.0)  # DMP output −1 maps here (APEX environments.py)
DMP_HIGH_DEG = (180.0, 0.0, 30.0, 70.0, 20.0, 70.0)  # ... and +1 here
TIP_M = 0.07  # pypot chain tip, metres beyond m6 along −z of its frame
POINT_NAMES = ("shoulder", "m3", "m4", "m5", "m6", "tip")  # rows of forward_kinematics' output

# URDF joints m1..m6: (origin xyz in metres, origin rpy in radians, axis index, axis sign).
_HALF_PI = np.pi / 2
_URDF_JOINTS = (
    ((0.0, 0.0, 0.0327993216120967), (0.0, 0.0, 0.0), 2, -1),
    ((0.0, 0.0, 0.0240006783879033), (_HALF_PI, 0.0, 0.0), 0, -1),
    ((0.0, 0.054, 0.0), (0.0, 0.0, 0.0), 0, -1),
    ((0.0, 0.0298217741221248, 0.0), (np.pi, 0.0, 0.0), 1, 1),
    ((0.0, -0.0151782258778753, -0.048), (-_HALF_PI, 0.0, 0.0), 0, -1),
    ((0.0, 0.054, 0.0), (_HALF_PI, _HALF_PI, 0.0), 1, -1),
)


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF fixed rotation Rz(yaw)·Ry(pitch)·Rx(roll), (3, 3)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return _product(_product(rz, ry), rx)


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The (3, 3) matrix product a·b without BLAS, which no constant of the simulator depends on."""
    return (a[:, :, None] * b[None, :, :]).sum(axis=1)


def _signed_permutation(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) with (R @ matrix)[:, j] = sign[j] · R[:, perm[j]]; the URDF's fixed rotations are all of this
    kind (multiples of 90°), which turns each fixed rotation into a column shuffle."""
    rounded = np.round(matrix)
    if not np.allclose(matrix, rounded, atol=1e-9) or not (np.abs(rounded).sum(axis=0) == 1).all():
        raise AssertionError("URDF fixed rotation is not a signed permutation")
    perm = np.abs(rounded).argmax(axis=0)
    return perm, rounded[perm, np.arange(3)]


# link lengths of the closed form, metres (from the URDF origins above)
_SHOULDER_Z = _URDF_JOINTS[0][0][2] + _URDF_JOINTS[1][0][2]  # shoulder axis above the base plate
_LINK_M3 = _URDF_JOINTS[2][0][1]  # shoulder -> m3 along the column
_LINK_M4 = _URDF_JOINTS[3][0][1]  # m3 -> m4 along the column
_HEAD_UP, _HEAD_FORWARD = -_URDF_JOINTS[4][0][1], -_URDF_JOINTS[4][0][2]  # m4 -> m5: up the column, then forward
_LINK_M6 = _URDF_JOINTS[5][0][1]  # m5 -> m6 along the head

_CHAIN = tuple(
    (np.asarray(xyz), *_signed_permutation(_rpy_matrix(*rpy)), axis, axis_sign * orientation)
    for (xyz, rpy, axis, axis_sign), orientation in zip(_URDF_JOINTS, ORIENTATIONS, strict=True)
)


def dmp_to_degrees(y: np.ndarray) -> np.ndarray:
    """Normalised DMP output (..., 6) in [-1, 1] -> joint angles (..., 6) in degrees, q = (y+1)/2·(max−min)+min."""
    low, high = np.asarray(DMP_LOW_DEG), np.asarray(DMP_HIGH_DEG)
    return (np.asarray(y, dtype=np.float64) + 1.0) * (0.5 * (high - low)) + low


def forward_kinematics(q_deg: np.ndarray, *, screen: bool = False) -> np.ndarray:
    """Joint angles (..., 6) in degrees -> points (..., 6, 3) in metres in the base frame.

    Rows follow POINT_NAMES: the shoulder (m2 axis), the m3, m4, m5 and m6 joint origins, then the tool tip.
    This is the URDF chain (``forward_kinematics_urdf``) in closed form: m2 and m3 pitch the column in the arm's
    vertical plane, m4 rolls the head about the forearm, m5 and m6 pitch the head about parallel axes, and m1 turns
    it all about the vertical.

    ``screen`` takes numpy's float32 sines instead, several times faster and within 1e-7 m of the exact points,
    but not the same bits on every CPU: only for deciding where the exact ones are needed.
    """
    q = np.asarray(q_deg, dtype=np.float64)
    if q.shape[-1:] != (6,):
        raise ValueError(f"q_deg: expected shape (..., 6), got {q.shape}")
    lead = q.shape[:-1]
    # the chain's angles: yaw, column pitch (shoulder link, forearm), head roll, head pitch (m5 link, tool), with
    # the URDF's orientation and axis signs folded in; sums of two joints written out (no BLAS) and the sines from
    # imgep.portable, so that every CPU gets the same bits
    joints = q.reshape(-1, 6).T
    angles = np.empty((6, joints.shape[1]))
    angles[0], angles[1], angles[3] = joints[0], joints[1], joints[3]
    np.add(joints[1], joints[2], out=angles[2])
    np.negative(joints[4], out=angles[4])
    np.subtract(angles[4], joints[5], out=angles[5])
    angles *= np.pi / 180.0
    if screen:
        angles32 = angles.astype(np.float32)
        sin, cos = np.sin(angles32).astype(np.float64), np.cos(angles32).astype(np.float64)
    else:
        sin, cos = sincos(angles)
    c1, c2, c3, c4, c5, c6 = cos
    s1, s2, s3, s4, s5, s6 = sin
    points = np.empty((3, 6, len(c1)))  # coordinates, points, poses (rows contiguous)
    x, y, z = points  # first in the arm frame, before the m1 yaw; the column stays in its x = 0 plane
    x[:3], y[0], z[0] = 0.0, 0.0, _SHOULDER_Z
    y[1], z[1] = -_LINK_M3 * s2, _SHOULDER_Z + _LINK_M3 * c2
    y[2], z[2] = y[1] - _LINK_M4 * s3, z[1] + _LINK_M4 * c3
    head = (-s4, -c4 * c3, -c4 * s3)  # the head's direction at m5 = 0: forward, rolled by m4 about the forearm
    x[3] = _HEAD_FORWARD * head[0]
    y[3] = y[2] - _HEAD_UP * s3 + _HEAD_FORWARD * head[1]
    z[3] = z[2] + _HEAD_UP * c3 + _HEAD_FORWARD * head[2]
    for row, length, c, s in ((4, _LINK_M6, c5, s5), (5, TIP_M, c6, s6)):  # pitch the head in its plane
        x[row] = x[row - 1] + length * c * head[0]
        y[row] = y[row - 1] + length * (c * head[1] - s * s3)
        z[row] = z[row - 1] + length * (c * head[2] + s * c3)
    x_arm = x.copy()
    x *= c1
    x += s1 * y
    y *= c1
    y -= s1 * x_arm
    return points.transpose(2, 1, 0).reshape(*lead, 6, 3)


def forward_kinematics_urdf(q_deg: np.ndarray) -> np.ndarray:
    """The same points as ``forward_kinematics``, (..., 6) degrees -> (..., 6, 3) metres, by composing the URDF
    joint transforms one by one (the reference the closed form is checked against; slower)."""
    q = np.asarray(q_deg, dtype=np.float64)
    if q.shape[-1:] != (6,):
        raise ValueError(f"q_deg: expected shape (..., 6), got {q.shape}")
    lead = q.shape[:-1]
    angles = np.deg2rad(q.reshape(-1, 6).T)  # (6, N)
    cos, sin = np.cos(angles), np.sin(angles)
    n = angles.shape[1]
    axes = [np.zeros((3, n)) for _ in range(3)]  # the current frame's axes in base coordinates, each (3, N)
    for k in range(3):
        axes[k][k] = 1.0
    pos = np.zeros((3, n))
    points = np.empty((6, 3, n))
    for j, (xyz, perm, sign, axis, turn) in enumerate(_CHAIN):
        pos = pos + sum(xyz[k] * axes[k] for k in range(3))
        if j > 0:
            points[j - 1] = pos
        axes = [axes[p] * s for p, s in zip(perm, sign, strict=True)]
        _turn_about_axis(axes, axis, cos[j], turn * sin[j])
    points[5] = pos - TIP_M * axes[2]
    return points.transpose(2, 0, 1).reshape(*lead, 6, 3)


def _turn_about_axis(axes: list[np.ndarray], axis: int, cos: np.ndarray, sin: np.ndarray) -> None:
    """Turn the frame (three (3, N) axes, in place) about its own axis ``axis`` by angles with (cos, sin) (N,)."""
    i, k = (axis + 1) % 3, (axis + 2) % 3
    a_i, a_k = axes[i], axes[k]
    axes[i] = a_i * cos + a_k * sin
    axes[k] = a_k * cos - a_i * sin


def end_effector(q_deg: np.ndarray) -> np.ndarray:
    """Joint angles (..., 6) in degrees -> tool-tip position (..., 3) in metres."""
    return forward_kinematics(q_deg)[..., 5, :]
