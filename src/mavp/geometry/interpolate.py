"""Interpolation of rigid transforms and planar poses along time-stamped trajectories.

Rotations move along the geodesic (slerp, via so3 log/exp), translations linearly, yaw by the
short way round across +-pi. Times are seconds; query times outside the samples are an error
unless `extrapolate="clamp"` holds the end poses.
"""

from __future__ import annotations

import numpy as np

from mavp.geometry._checks import as_float_array
from mavp.geometry.angles import wrap_angle
from mavp.geometry.se3 import check_transform, so3_exp, so3_log

EXTRAPOLATE_MODES = ("error", "clamp")


def _check_alpha(alpha):
    alpha = as_float_array(alpha, "alpha")
    if np.any((alpha < 0.0) | (alpha > 1.0)):
        raise ValueError(f"alpha must lie in [0, 1] (0 gives T0, 1 gives T1), got {alpha}")
    return alpha


def interpolate_transform(T0, T1, alpha):
    """Pose a fraction alpha in [0, 1] of the way from T0 to T1 (both a_from_b, (..., 4, 4)).

    Rotation: R0 exp(alpha log(R0^T R1)); translation: (1 - alpha) t0 + alpha t1. alpha may be
    an array (...) broadcast against the leading dimensions; returns (..., 4, 4). At exactly
    180 degrees of relative rotation either way round is a geodesic; one is picked.
    """
    T0 = check_transform(T0, "T0")
    T1 = check_transform(T1, "T1")
    alpha = _check_alpha(alpha)
    R0 = T0[..., :3, :3]
    delta = so3_log(np.swapaxes(R0, -1, -2) @ T1[..., :3, :3])
    R = R0 @ so3_exp(alpha[..., None] * delta)
    a = alpha[..., None]
    t = (1.0 - a) * T0[..., :3, 3] + a * T1[..., :3, 3]
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    out = np.zeros(shape + (4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def check_times(times, name: str = "times") -> np.ndarray:
    """Return times (N,) s as float64; ValueError unless finite and strictly increasing."""
    times = as_float_array(times, name)
    if times.ndim != 1 or times.size == 0:
        raise ValueError(
            f"{name} must be a non-empty 1-D array of seconds, got shape {times.shape}"
        )
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0))
        raise ValueError(
            f"{name} must be strictly increasing: {name}[{i}] = {times[i]!r} is followed by "
            f"{name}[{i + 1}] = {times[i + 1]!r}; sort the samples and drop duplicate stamps"
        )
    return times


def _bracket(times, query, extrapolate):
    """Indices i (M,) and fractions (M,) with query = times[i] + frac * (times[i+1] - times[i])."""
    if extrapolate not in EXTRAPOLATE_MODES:
        raise ValueError(f"extrapolate must be one of {EXTRAPOLATE_MODES}, got {extrapolate!r}")
    q = as_float_array(query, "query_times")
    scalar = q.ndim == 0
    q = np.atleast_1d(q)
    if q.ndim != 1:
        raise ValueError(f"query_times must be a scalar or 1-D array of seconds, got {q.shape}")
    outside = (q < times[0]) | (q > times[-1])
    if np.any(outside):
        if extrapolate == "error":
            bad = q[np.argmax(outside)]
            raise ValueError(
                f"query time {bad!r} s is outside the trajectory [{times[0]!r}, {times[-1]!r}] s; "
                "pass extrapolate='clamp' to hold the end poses"
            )
        q = np.clip(q, times[0], times[-1])
    if times.size == 1:
        return np.zeros(q.shape, dtype=int), np.zeros(q.shape), scalar
    i = np.clip(np.searchsorted(times, q, side="right") - 1, 0, times.size - 2)
    frac = (q - times[i]) / (times[i + 1] - times[i])
    return i, np.clip(frac, 0.0, 1.0), scalar


def interpolate_trajectory(times, transforms, query_times, extrapolate: str = "error"):
    """Transforms (N, 4, 4) stamped at times (N,) s, sampled at query_times (M,) -> (M, 4, 4).

    A scalar query gives one (4, 4). Raises ValueError naming the time for a query outside
    [times[0], times[-1]] unless extrapolate="clamp", and for non-increasing times or NaN.
    """
    times = check_times(times)
    transforms = check_transform(transforms, "transforms")
    if transforms.shape != (times.size, 4, 4):
        raise ValueError(
            f"transforms must have shape ({times.size}, 4, 4) to match times, "
            f"got {transforms.shape}"
        )
    i, frac, scalar = _bracket(times, query_times, extrapolate)
    j = np.minimum(i + 1, times.size - 1)
    out = interpolate_transform(transforms[i], transforms[j], frac)
    return out[0] if scalar else out


def interpolate_pose2d(times, poses, query_times, extrapolate: str = "error"):
    """Planar poses (N, 3) = (x, y, yaw) at times (N,) s, sampled at query_times (M,) -> (M, 3).

    x, y are linear; yaw moves the short way between neighbouring samples (179 deg to -179 deg
    passes through 180 deg) and is returned wrapped to (-pi, pi]. Errors as interpolate_trajectory.
    """
    times = check_times(times)
    poses = as_float_array(poses, "poses", (3,))
    if poses.shape != (times.size, 3):
        raise ValueError(
            f"poses must have shape ({times.size}, 3) to match times, got {poses.shape}"
        )
    i, frac, scalar = _bracket(times, query_times, extrapolate)
    j = np.minimum(i + 1, times.size - 1)
    p0, p1 = poses[i], poses[j]
    xy = p0[:, :2] + frac[:, None] * (p1[:, :2] - p0[:, :2])
    yaw = wrap_angle(p0[:, 2] + frac * wrap_angle(p1[:, 2] - p0[:, 2]))
    out = np.concatenate([xy, np.asarray(yaw)[:, None]], axis=1)
    return out[0] if scalar else out
