"""Angle wrapping. Yaw is always wrapped to (-pi, pi] (docs/architecture.md, "Frames and conventions")."""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(angle):
    """Wrap angles in radians to (-pi, pi]; +pi stays +pi and -pi maps to +pi.

    Works elementwise on a scalar (returns a float) or an array of any shape (returns a
    float64 array). Like np.sin, NaN passes through; the pose-level functions reject it.
    """
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.pi - np.remainder(np.pi - a, TWO_PI)
    # np.remainder may round a tiny negative argument up to exactly 2*pi, which lands on -pi.
    wrapped = np.where(wrapped <= -np.pi, wrapped + TWO_PI, wrapped)
    if wrapped.ndim == 0:
        return float(wrapped)
    return wrapped


def angle_difference(a, b):
    """Shortest signed rotation from `b` to `a` in radians, wrapped to (-pi, pi]: wrap(a - b)."""
    return wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def unwrap_angles(angles, axis: int = -1):
    """Unwrap a sequence of angles (rad) so that consecutive samples differ by at most pi."""
    return np.unwrap(np.asarray(angles, dtype=np.float64), axis=axis)
