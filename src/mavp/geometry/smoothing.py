"""Rate-limited smoothing of a transform, for the local-to-map alignment (paper Sec. III).

Each accepted map localisation gives a fresh `map_from_odom` (paper Eq. 2). Jumping to it
would make the base pose jump; `smooth_transform` instead moves the held alignment part of
the way towards it and caps the step, so one bad fix moves the base pose by a bounded amount.
"""

from __future__ import annotations

import numpy as np

from mavp.geometry._checks import as_float_array
from mavp.geometry.interpolate import interpolate_transform
from mavp.geometry.se3 import check_transform, so3_exp, so3_log


def _check_limit(value, name):
    if value is None:
        return None
    value = float(value)
    if not np.isfinite(value) or value < 0.0:
        raise ValueError(f"{name} must be None (no limit) or a finite value >= 0, got {value}")
    return value


def smooth_transform(
    T_prev,
    T_new,
    alpha: float,
    max_step_m: float | None = None,
    max_step_rad: float | None = None,
    pivot=None,
):
    """Blend T_prev (4, 4) towards T_new (4, 4) by alpha in [0, 1], then cap the step.

    Both are a_from_b (e.g. map_from_odom). The blend is interpolate_transform(T_prev, T_new,
    alpha): alpha = 1 takes T_new, alpha = 0 keeps T_prev. The step from T_prev is then
    limited separately in translation (to max_step_m, metres, keeping its direction) and in
    rotation (to max_step_rad along the same geodesic); None means no limit.

    `pivot` (3,), a point in frame b, chooses where the translation step is measured: the
    blend and the cap apply to where the pivot lands in frame a, and the rotation turns about
    it. Pass the current base position in the odom frame, so that max_step_m bounds how far
    the base pose itself can jump; the default, b's origin, bounds the transform's translation
    column, and then a rotation step delta also moves a point at distance r by up to r * delta.
    """
    T_prev = check_transform(T_prev, "T_prev")
    T_new = check_transform(T_new, "T_new")
    if T_prev.shape != (4, 4) or T_new.shape != (4, 4):
        raise ValueError("smooth_transform takes single (4, 4) transforms")
    max_step_m = _check_limit(max_step_m, "max_step_m")
    max_step_rad = _check_limit(max_step_rad, "max_step_rad")
    p = np.zeros(3) if pivot is None else as_float_array(pivot, "pivot", (3,))
    if p.shape != (3,):
        raise ValueError(f"pivot must have shape (3,), got {p.shape}")

    # Re-express both transforms about the pivot: x_a = R (x_b - p) + q, with q = T p.
    q_prev = T_prev[:3, :3] @ p + T_prev[:3, 3]
    q_new = T_new[:3, :3] @ p + T_new[:3, 3]
    blend = interpolate_transform(T_prev, T_new, alpha)
    R_prev = T_prev[:3, :3]

    step_q = float(alpha) * (q_new - q_prev)
    dist = float(np.linalg.norm(step_q))
    if max_step_m is not None and dist > max_step_m:
        step_q *= max_step_m / dist

    step_rot = so3_log(R_prev.T @ blend[:3, :3])
    angle = float(np.linalg.norm(step_rot))
    if max_step_rad is not None and angle > max_step_rad:
        step_rot *= max_step_rad / angle

    R = R_prev @ so3_exp(step_rot)
    q = q_prev + step_q
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = q - R @ p
    return out
