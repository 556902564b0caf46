"""Input checks shared by the geometry functions: shape and finiteness at public boundaries."""

from __future__ import annotations

import numpy as np


def as_float_array(value, name: str, tail: tuple[int, ...] = (), allow_nan: bool = False):
    """Return `value` as a float64 array whose trailing dimensions are `tail`.

    Raises ValueError naming `name` when the shape is wrong or (unless `allow_nan`) when an
    element is NaN or infinite, so that a bad pose fails where it enters, not three stages later.
    """
    arr = np.asarray(value, dtype=np.float64)
    if tail and (arr.ndim < len(tail) or arr.shape[arr.ndim - len(tail):] != tail):
        want = "(..., " + ", ".join(str(d) for d in tail) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not allow_nan:
        check_finite(arr, name)
    return arr


def check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        where = f" at index {tuple(int(i) for i in bad)}" if arr.ndim else ""
        raise ValueError(
            f"{name} contains NaN or inf{where}; check the upstream estimate "
            "(a lost track or failed localisation) before passing it on"
        )
