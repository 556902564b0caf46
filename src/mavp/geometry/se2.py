"""SE(2) on planar poses (..., 3) = (x m, y m, yaw rad), named by frames like SE(3).

`map_from_base` as a pose (x, y, yaw) is the base origin and heading in the map frame.
Every function broadcasts over leading dimensions; returned yaw is wrapped to (-pi, pi].
"""

from __future__ import annotations

import numpy as np

from mavp.geometry._checks import as_float_array
from mavp.geometry.angles import wrap_angle


def se2_compose(a_from_b, b_from_c):
    """a_from_c = a_from_b * b_from_c for poses (..., 3)."""
    ab = as_float_array(a_from_b, "a_from_b", (3,))
    bc = as_float_array(b_from_c, "b_from_c", (3,))
    c, s = np.cos(ab[..., 2]), np.sin(ab[..., 2])
    x = ab[..., 0] + c * bc[..., 0] - s * bc[..., 1]
    y = ab[..., 1] + s * bc[..., 0] + c * bc[..., 1]
    yaw = wrap_angle(ab[..., 2] + bc[..., 2])
    return np.stack(np.broadcast_arrays(x, y, yaw), axis=-1)


def se2_inverse(a_from_b):
    """b_from_a for poses (..., 3)."""
    ab = as_float_array(a_from_b, "a_from_b", (3,))
    c, s = np.cos(ab[..., 2]), np.sin(ab[..., 2])
    x = -(c * ab[..., 0] + s * ab[..., 1])
    y = s * ab[..., 0] - c * ab[..., 1]
    return np.stack([x, y, np.asarray(wrap_angle(-ab[..., 2]))], axis=-1)


def se2_relative(map_from_a, map_from_b):
    """a_from_b = inverse(map_from_a) * map_from_b: pose b seen from pose a's body frame."""
    return se2_compose(se2_inverse(map_from_a), map_from_b)


def se2_difference(target, current):
    """(dx, dy, dyaw) = target - current in the common (world) frame, dyaw wrapped.

    dx, dy are world-frame metres; rotate them with world_to_body_velocity for a body-frame
    error, or use se2_relative for the full relative pose.
    """
    target = as_float_array(target, "target", (3,))
    current = as_float_array(current, "current", (3,))
    d = target - current
    return np.concatenate([d[..., :2], np.asarray(wrap_angle(d[..., 2]))[..., None]], axis=-1)


def se2_to_matrix(pose):
    """Poses (..., 3) -> homogeneous matrices (..., 3, 3)."""
    pose = as_float_array(pose, "pose", (3,))
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    M = np.zeros(pose.shape[:-1] + (3, 3))
    M[..., 0, 0], M[..., 0, 1], M[..., 0, 2] = c, -s, pose[..., 0]
    M[..., 1, 0], M[..., 1, 1], M[..., 1, 2] = s, c, pose[..., 1]
    M[..., 2, 2] = 1.0
    return M


def se2_from_matrix(M):
    """Homogeneous matrices (..., 3, 3) -> poses (..., 3), yaw = atan2(M[1, 0], M[0, 0])."""
    M = as_float_array(M, "M", (3, 3))
    yaw = wrap_angle(np.arctan2(M[..., 1, 0], M[..., 0, 0]))
    return np.stack([M[..., 0, 2], M[..., 1, 2], np.asarray(yaw)], axis=-1)


def _rotate_planar(vec, angle, name):
    v = as_float_array(vec, name)
    if v.ndim == 0 or v.shape[-1] not in (2, 3):
        raise ValueError(
            f"{name} must have shape (..., 2) or (..., 3) (vx, vy[, wz]), got {v.shape}"
        )
    angle = as_float_array(angle, "yaw")
    c, s = np.cos(angle), np.sin(angle)
    out = np.array(np.broadcast_to(v, np.broadcast_shapes(v.shape, angle.shape + (1,))))
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    return out


def world_to_body_velocity(v_world, yaw):
    """World-frame (vx, vy[, wz]) (..., 2|3) -> body frame of a base with heading yaw (rad).

    The yaw rate wz, if given, is the same in both frames and passes through.
    """
    return _rotate_planar(v_world, -np.asarray(yaw, dtype=np.float64), "v_world")


def body_to_world_velocity(v_body, yaw):
    """Body-frame (vx, vy[, wz]) (..., 2|3) -> world frame for a base with heading yaw (rad)."""
    return _rotate_planar(v_body, yaw, "v_body")
