"""Rigid transforms in 3D as 4x4 float64 matrices, named by their frames.

`map_from_cam` maps camera coordinates into the map frame; products compose right to left,
e.g. `map_from_base = map_from_odom @ odom_from_cam @ invert(base_from_cam)` (paper Eq. 3).
Every function accepts a single transform (4, 4) or a batch (..., 4, 4) unless it says
otherwise. Quaternions are (w, x, y, z), scalar first, as MuJoCo stores them.
"""

from __future__ import annotations

import numpy as np

from mavp.geometry._checks import as_float_array

# Below this rotation angle (rad) the closed forms switch to Taylor series.
_SMALL_ANGLE = 1e-6
_ORTHONORMAL_TOL = 1e-6


def skew(v):
    """(..., 3) vectors -> (..., 3, 3) matrices K with K @ u == cross(v, u)."""
    v = np.asarray(v, dtype=np.float64)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def _vee_antisymmetric(m):
    """Twice the axis part of a (..., 3, 3) matrix: vee(M - M^T)."""
    return np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        -1,
    )


def check_rotation(R, name: str = "R", tol: float = _ORTHONORMAL_TOL) -> np.ndarray:
    """Return R (..., 3, 3) as float64, or raise ValueError if it is not a proper rotation."""
    R = as_float_array(R, name, (3, 3))
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(initial=0.0)
    if err > tol or np.any(np.linalg.det(R) <= 0.0):
        raise ValueError(
            f"{name} is not a rotation matrix (|R^T R - I| = {err:.2e}, det must be +1); "
            "re-orthonormalise it with mavp.geometry.orthonormalize"
        )
    return R


def orthonormalize(R):
    """Nearest rotation matrix (Frobenius norm) to each (..., 3, 3) matrix, via SVD."""
    R = as_float_array(R, "R", (3, 3))
    u, _, vt = np.linalg.svd(R)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def make_transform(R, t):
    """Rotation (..., 3, 3) and translation (..., 3) in metres -> (..., 4, 4) transform."""
    R = check_rotation(R)
    t = as_float_array(t, "t", (3,))
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def check_transform(T, name: str = "T") -> np.ndarray:
    """Return T (..., 4, 4) as float64, or raise ValueError if it is not a rigid transform."""
    T = as_float_array(T, name, (4, 4))
    check_rotation(T[..., :3, :3], f"{name}[:3, :3]")
    if np.any(np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])) > 1e-9):
        raise ValueError(f"{name} must have last row [0, 0, 0, 1]")
    return T


def invert(T):
    """Closed-form inverse of rigid transforms (..., 4, 4): b_from_a = invert(a_from_b)."""
    T = as_float_array(T, "T", (4, 4))
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def transform_points(T, points):
    """Map points (N, 3) or (3,) in metres from frame B to frame A with T = a_from_b (4, 4)."""
    T = as_float_array(T, "T", (4, 4))
    if T.ndim != 2:
        raise ValueError(f"transform_points takes one (4, 4) transform, got {T.shape}")
    p = as_float_array(points, "points", (3,))
    return p @ T[:3, :3].T + T[:3, 3]


def rotation_z(yaw):
    """Rotation about +z by yaw (rad); a scalar gives (3, 3), an array (...) gives (..., 3, 3)."""
    yaw = as_float_array(yaw, "yaw")
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


def so3_exp(rotvec):
    """Rotation vectors (..., 3) in rad (axis * angle) -> rotation matrices (..., 3, 3)."""
    w = as_float_array(rotvec, "rotvec", (3,))
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    K = skew(w)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def quat_wxyz_from_matrix(R):
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), (w, x, y, z) with w >= 0."""
    R = as_float_array(R, "R", (3, 3))
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = r00 + r11 + r22
    # Shepperd's method: divide by the largest of |w|, |x|, |y|, |z| to stay well conditioned.
    pivots = np.stack([trace, r00, r11, r22], -1)
    choice = np.argmax(pivots, axis=-1)
    d21, d02, d10 = np.moveaxis(_vee_antisymmetric(R), -1, 0)
    sym = R + np.swapaxes(R, -1, -2)
    s12, s02, s01 = sym[..., 1, 2], sym[..., 0, 2], sym[..., 0, 1]
    big = 0.5 * np.sqrt(np.maximum(1.0 + 2.0 * pivots - trace[..., None], 1e-300))
    inv4 = 0.25 / big
    candidates = np.stack(
        [
            np.stack([big[..., 0], d21 * inv4[..., 0], d02 * inv4[..., 0], d10 * inv4[..., 0]], -1),
            np.stack([d21 * inv4[..., 1], big[..., 1], s01 * inv4[..., 1], s02 * inv4[..., 1]], -1),
            np.stack([d02 * inv4[..., 2], s01 * inv4[..., 2], big[..., 2], s12 * inv4[..., 2]], -1),
            np.stack([d10 * inv4[..., 3], s02 * inv4[..., 3], s12 * inv4[..., 3], big[..., 3]], -1),
        ],
        -2,
    )
    q = np.take_along_axis(candidates, choice[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def matrix_from_quat_wxyz(quat_wxyz):
    """Quaternions (..., 4), (w, x, y, z) scalar first, normalised here -> (..., 3, 3)."""
    q = as_float_array(quat_wxyz, "quat_wxyz", (4,))
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("quat_wxyz has zero norm; a rotation quaternion needs |q| > 0")
    w, x, y, z = np.moveaxis(q / norm, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def so3_log(R):
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3), angle in [0, pi] rad."""
    q = quat_wxyz_from_matrix(R)
    w, v = q[..., 0], q[..., 1:]
    n = np.linalg.norm(v, axis=-1)
    theta = 2.0 * np.arctan2(n, w)
    # theta / n -> 2 / w as n -> 0 (w -> 1); w >= 0 so the series is safe there.
    ratio = np.where(n > 1e-12, theta / np.maximum(n, 1e-300), 2.0 / np.maximum(w, 1e-300))
    return v * ratio[..., None]


def rotation_angle_between(R1, R2):
    """Angle in rad, in [0, pi], of the relative rotation R1^T R2; (..., 3, 3) inputs."""
    R1 = as_float_array(R1, "R1", (3, 3))
    R2 = as_float_array(R2, "R2", (3, 3))
    rel = np.swapaxes(R1, -1, -2) @ R2
    # atan2 of sin and cos stays accurate near 0 and near pi, unlike arccos of the trace.
    sin_theta = 0.5 * np.linalg.norm(_vee_antisymmetric(rel), axis=-1)
    cos_theta = 0.5 * (np.trace(rel, axis1=-2, axis2=-1) - 1.0)
    angle = np.arctan2(sin_theta, cos_theta)
    return float(angle) if angle.ndim == 0 else angle


def pose_error(T_a, T_b):
    """(translation_m, rotation_rad) between poses (..., 4, 4) expressed in the same frame.

    translation_m is the distance between the two origins, rotation_rad the angle of the
    relative rotation. Scalars for single transforms, arrays (...) for batches.
    """
    T_a = as_float_array(T_a, "T_a", (4, 4))
    T_b = as_float_array(T_b, "T_b", (4, 4))
    translation = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    rotation = rotation_angle_between(T_a[..., :3, :3], T_b[..., :3, :3])
    if translation.ndim == 0:
        return float(translation), float(rotation)
    return translation, rotation


def from_pos_quat(pos, quat_wxyz):
    """Position (..., 3) in metres and quaternion (..., 4) (w, x, y, z) -> (..., 4, 4)."""
    pos = as_float_array(pos, "pos", (3,))
    R = matrix_from_quat_wxyz(quat_wxyz)
    return make_transform(R, pos)


def to_pos_quat(T):
    """Transforms (..., 4, 4) -> (pos (..., 3) metres, quat_wxyz (..., 4) with w >= 0)."""
    T = as_float_array(T, "T", (4, 4))
    return T[..., :3, 3].copy(), quat_wxyz_from_matrix(T[..., :3, :3])


def se3_exp(twist):
    """Twists (..., 6) = (v in m, omega in rad) -> transforms (..., 4, 4); inverse of se3_log."""
    xi = as_float_array(twist, "twist", (6,))
    v, w = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    c = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (safe - np.sin(safe)) / safe**3)
    K = skew(w)
    V = np.eye(3) + b[..., None, None] * K + c[..., None, None] * (K @ K)
    T = np.zeros(xi.shape[:-1] + (4, 4))
    T[..., :3, :3] = so3_exp(w)
    T[..., :3, 3] = (V @ v[..., None])[..., 0]
    T[..., 3, 3] = 1.0
    return T


def se3_log(T):
    """Transforms (..., 4, 4) -> twists (..., 6) = (v in m, omega in rad), rotation angle <= pi."""
    T = as_float_array(T, "T", (4, 4))
    w = so3_log(T[..., :3, :3])
    theta = np.linalg.norm(w, axis=-1)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    # V^-1 = I - K/2 + d K^2 with d = (1 - theta sin / (2 (1 - cos))) / theta^2.
    d = np.where(
        small,
        1.0 / 12.0 + theta**2 / 720.0,
        (1.0 - safe * np.sin(safe) / (2.0 * (1.0 - np.cos(safe)))) / safe**2,
    )
    K = skew(w)
    V_inv = np.eye(3) - 0.5 * K + d[..., None, None] * (K @ K)
    v = (V_inv @ T[..., :3, 3, None])[..., 0]
    return np.concatenate([v, w], axis=-1)
