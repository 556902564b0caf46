"""Projection between 3D base poses and planar (x, y, yaw) poses on the floor plane (z up)."""

from __future__ import annotations

import numpy as np

from mavp.geometry._checks import as_float_array
from mavp.geometry.angles import wrap_angle

# Below this horizontal length of the body x axis the heading is undefined.
_MIN_HEADING_NORM = 1e-6


def pose2d_from_transform(T):
    """Planar pose (..., 3) = (x m, y m, yaw rad) of transforms (..., 4, 4), e.g. map_from_base.

    yaw is the heading of the body x axis projected on the floor, atan2(R[1, 0], R[0, 0]),
    wrapped to (-pi, pi]; it stays correct when the body is pitched or rolled. Raises
    ValueError on NaN input or when the body x axis is (nearly) vertical, where no heading exists.
    """
    T = as_float_array(T, "T", (4, 4))
    hx, hy = T[..., 0, 0], T[..., 1, 0]
    if np.any(np.hypot(hx, hy) < _MIN_HEADING_NORM):
        raise ValueError(
            "the body x axis is vertical, so its heading on the floor is undefined; "
            "pass a base pose (x forward), not a camera pose (z forward)"
        )
    yaw = wrap_angle(np.arctan2(hy, hx))
    return np.stack([T[..., 0, 3], T[..., 1, 3], np.asarray(yaw)], axis=-1)


def transform_from_pose2d(pose, z: float = 0.0):
    """Planar poses (..., 3) = (x, y, yaw) -> transforms (..., 4, 4) at height z (m)."""
    pose = as_float_array(pose, "pose", (3,))
    if not np.isfinite(z):
        raise ValueError(f"z must be finite, got {z}")
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    T = np.zeros(pose.shape[:-1] + (4, 4))
    T[..., 0, 0], T[..., 0, 1] = c, -s
    T[..., 1, 0], T[..., 1, 1] = s, c
    T[..., 2, 2] = 1.0
    T[..., 0, 3], T[..., 1, 3], T[..., 2, 3] = pose[..., 0], pose[..., 1], z
    T[..., 3, 3] = 1.0
    return T
