"""Poses -> dataset state, actions and body-frame motion.

Conventions (REP-103 / REP-105): bodies are FLU (x forward, y left, z up), worlds are ENU-like (z up).
A pose is a float array `x y z qx qy qz qw` (quaternion scalar-last, unit norm, canonical `qw >= 0`).

- `observation.state` = T_0^-1 T_t: the pose relative to the episode's first frame.
- `action` = planar, gravity-aligned `v_forward v_left yaw_rate` from t to t+1: the world displacement
  rotated into the heading of frame t, divided by dt; the yaw difference is wrapped to (-pi, pi].
- `delta_pose` = M = T_t^-1 T_{t+1} (TartanVO's pose2motion), as `dx dy dz droll dpitch dyaw` with the
  rotation written as intrinsic Z-Y-X (yaw, pitch, roll) angles.
NED (TartanGround: x forward/north, y right/east, z down) becomes FLU by conjugating with F = diag(1, -1, -1)
on both sides (T_flu = F T_ned F): y and z of the position flip sign, and so do qy and qz.
"""

from __future__ import annotations

import numpy as np

from dataset_conversion.errors import ConversionError

POSE_DIM = 7  # x y z qx qy qz qw
ACTION_NAMES = ["v_forward", "v_left", "yaw_rate"]
DELTA_POSE_NAMES = ["dx", "dy", "dz", "droll", "dpitch", "dyaw"]
STATE_NAMES = ["x", "y", "z", "qx", "qy", "qz", "qw"]


# ----------------------------------------------------------------------------------------------- quaternions
def quat_normalize(q: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw -> unit quaternions with qw >= 0 (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b for (..., 4) xyzw quaternions (rotation b first, then a)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    return np.einsum("...ij,...j->...i", quat_to_matrix(q), v)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw unit quaternions -> (..., 3, 3) rotation matrices."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def quat_from_euler(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Intrinsic Z-Y-X (yaw, then pitch, then roll) angles -> xyzw quaternions."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    q = np.stack(
        [sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy],
        axis=-1,
    )
    return quat_normalize(q)


def euler_from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) intrinsic Z-Y-X angles `roll pitch yaw`."""
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Heading (rotation about world z) of xyzw quaternions, in (-pi, pi]."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation between (N, 4) q0 and q1 at fractions t (N,), along the shorter arc."""
    q0, q1 = quat_normalize(q0), quat_normalize(q1)
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)  # (N,)
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9  # nearly identical: linear blend is exact enough
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1 - t, np.sin((1 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    return quat_normalize(w0[:, None] * q0 + w1[:, None] * q1)


# ----------------------------------------------------------------------------------------------- poses
def check_poses(poses: np.ndarray, where: str) -> np.ndarray:
    """Validate an (N, 7) pose array; return it normalised. `where` names the file for the error."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != POSE_DIM:
        raise ConversionError(f"{where}: expected poses `x y z qx qy qz qw` (N, 7), got shape {poses.shape}.")
    bad = ~np.isfinite(poses).all(axis=1)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise ConversionError(
            f"{where}: pose {row} is not finite ({poses[row].tolist()}). Remove or repair the NaN/inf rows."
        )
    norms = np.linalg.norm(poses[:, 3:], axis=1)
    if (norms < 1e-6).any():
        row = int(np.flatnonzero(norms < 1e-6)[0])
        raise ConversionError(f"{where}: pose {row} has a zero quaternion; expected a unit `qx qy qz qw`.")
    return np.concatenate([poses[:, :3], quat_normalize(poses[:, 3:])], axis=1)


def ned_to_flu(poses_ned: np.ndarray) -> np.ndarray:
    """(N, 7) poses of NED bodies in a NED world -> FLU bodies in a FLU (z-up) world: T_flu = F T_ned F."""
    p = np.asarray(poses_ned, dtype=np.float64)
    out = p * np.array([1, -1, -1, 1, -1, -1, 1], dtype=np.float64)
    return np.concatenate([out[:, :3], quat_normalize(out[:, 3:])], axis=1)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """T_a * T_b for (N, 7) or (7,) poses (broadcasting)."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    t = a[..., :3] + quat_rotate(a[..., 3:], b[..., :3])
    return np.concatenate([t, quat_normalize(quat_multiply(a[..., 3:], b[..., 3:]))], axis=-1)


def invert(a: np.ndarray) -> np.ndarray:
    """T^-1 for (..., 7) poses."""
    qi = quat_conjugate(np.asarray(a, np.float64)[..., 3:])
    return np.concatenate([-quat_rotate(qi, a[..., :3]), quat_normalize(qi)], axis=-1)


def relative_to_first(poses: np.ndarray) -> np.ndarray:
    """(N, 7) -> T_0^-1 T_t (the episode-start-relative state), float32."""
    return compose(invert(poses[0]), poses).astype(np.float32)


def interpolate_poses(src_ns: np.ndarray, src_poses: np.ndarray, query_ns: np.ndarray, where: str):
    """Poses at query stamps: linear position, slerp orientation between the bracketing samples.

    Returns (poses (Q, 7), inside (Q,) bool): queries outside [src_ns[0], src_ns[-1]] are not extrapolated
    (their rows hold the nearest end sample and `inside` is False).
    """
    src_ns = np.asarray(src_ns, dtype=np.int64)
    if len(src_ns) == 0:
        raise ConversionError(f"{where}: no odometry samples.")
    if (np.diff(src_ns) <= 0).any():
        row = int(np.flatnonzero(np.diff(src_ns) <= 0)[0]) + 1
        raise ConversionError(
            f"{where}: odometry stamps are not strictly increasing at row {row} "
            f"({src_ns[row - 1]} then {src_ns[row]} ns). Sort the table and drop duplicate stamps."
        )
    query_ns = np.asarray(query_ns, dtype=np.int64)
    inside = (query_ns >= src_ns[0]) & (query_ns <= src_ns[-1])
    if len(src_ns) == 1:
        return np.repeat(src_poses[:1], len(query_ns), axis=0), inside
    hi = np.clip(np.searchsorted(src_ns, query_ns, side="right"), 1, len(src_ns) - 1)
    lo = hi - 1
    span = (src_ns[hi] - src_ns[lo]).astype(np.float64)
    t = np.clip((query_ns - src_ns[lo]).astype(np.float64) / span, 0.0, 1.0)
    pos = src_poses[lo, :3] + t[:, None] * (src_poses[hi, :3] - src_poses[lo, :3])
    quat = quat_slerp(src_poses[lo, 3:], src_poses[hi, 3:], t)
    return np.concatenate([pos, quat], axis=1), inside


# ----------------------------------------------------------------------------------------------- targets
def planar_actions(poses: np.ndarray, dt: float) -> np.ndarray:
    """(N, 7) FLU poses at a uniform period dt -> (N-1, 3) `v_forward v_left yaw_rate` for t -> t+1."""
    yaw = yaw_of(poses[:, 3:])  # (N,)
    d = poses[1:, :2] - poses[:-1, :2]  # (N-1, 2) world displacement
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    v_forward = (c * d[:, 0] + s * d[:, 1]) / dt
    v_left = (-s * d[:, 0] + c * d[:, 1]) / dt
    yaw_rate = wrap_angle(yaw[1:] - yaw[:-1]) / dt
    return np.stack([v_forward, v_left, yaw_rate], axis=1).astype(np.float32)


def body_motion(poses: np.ndarray) -> np.ndarray:
    """(N, 7) FLU poses -> (N-1, 6) `dx dy dz droll dpitch dyaw` of M = T_t^-1 T_{t+1}."""
    m = compose(invert(poses[:-1]), poses[1:])  # (N-1, 7)
    return np.concatenate([m[:, :3], euler_from_matrix(quat_to_matrix(m[:, 3:]))], axis=1).astype(np.float32)


def hold_commands(cmd_ns: np.ndarray, cmds: np.ndarray, query_ns: np.ndarray, timeout_s: float) -> np.ndarray:
    """Zero-order hold of (K, 3) commands at query stamps; older than `timeout_s` (or none yet) -> zeros."""
    out = np.zeros((len(query_ns), cmds.shape[1] if len(cmds) else 3), dtype=np.float32)
    if len(cmd_ns) == 0:
        return out
    idx = np.searchsorted(cmd_ns, query_ns, side="right") - 1
    valid = idx >= 0
    age = np.where(valid, query_ns - cmd_ns[np.clip(idx, 0, None)], np.iinfo(np.int64).max)
    valid &= age <= int(timeout_s * 1e9)
    out[valid] = cmds[idx[valid]]
    return out
