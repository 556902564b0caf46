"""Least-squares similarity and rigid alignment of point sets and trajectories (Umeyama 1991)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mavp.geometry._checks import as_float_array
from mavp.geometry.se3 import check_transform

# Relative size of the second singular value below which the points are taken as collinear.
_DEGENERATE_RTOL = 1e-9


def umeyama(src, dst, with_scale: bool):
    """Fit dst ~= s R src + t to corresponding points src, dst (N, 3) in metres.

    Returns (R (3, 3) rotation, t (3,) metres, s float; s == 1.0 unless with_scale), the
    least-squares solution of Umeyama (1991). Raises ValueError for N < 3, NaN, or points
    that are coincident or collinear, where the rotation is not determined.
    """
    src = as_float_array(src, "src", (3,))
    dst = as_float_array(dst, "dst", (3,))
    if src.ndim != 2 or src.shape != dst.shape:
        raise ValueError(
            f"src and dst must both have shape (N, 3), got {src.shape} and {dst.shape}"
        )
    n = src.shape[0]
    if n < 3:
        raise ValueError(f"umeyama needs at least 3 point pairs, got {n}")
    mu_src, mu_dst = src.mean(axis=0), dst.mean(axis=0)
    src_c, dst_c = src - mu_src, dst - mu_dst
    var_src = float(np.mean(np.sum(src_c**2, axis=1)))
    cov = dst_c.T @ src_c / n  # Umeyama's Sigma_xy, (3, 3)
    u, sv, vt = np.linalg.svd(cov)
    scale_ref = max(var_src, float(np.mean(np.sum(dst_c**2, axis=1))))
    if scale_ref <= 1e-24 or sv[1] <= _DEGENERATE_RTOL * max(sv[0], 1e-300):
        raise ValueError(
            "degenerate point sets: the points are coincident or collinear, so the rotation "
            "about their line is undetermined; use points that span a plane"
        )
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        d[2] = -1.0  # Umeyama's S: pick a rotation, not a reflection
    R = u @ np.diag(d) @ vt
    s = float(np.sum(sv * d) / var_src) if with_scale else 1.0
    t = mu_dst - s * R @ mu_src
    return R, t, s


class TrajectoryAlignment(NamedTuple):
    """Result of align_trajectories: dst ~= scale * R src + t on positions.

    dst_from_src: (4, 4) [[scale * R, t], [0, 0, 0, 1]]; a rigid transform when scale == 1.
    scale: dimensionless. rmse_m: root-mean-square position residual after alignment.
    """

    dst_from_src: np.ndarray
    scale: float
    rmse_m: float

    def transform_poses(self, src_from_body):
        """Poses (N, 4, 4) in the src frame -> the same poses in dst, rotations kept unit."""
        T = check_transform(src_from_body, "src_from_body")
        R = self.dst_from_src[:3, :3] / self.scale
        out = np.array(T, copy=True)
        out[..., :3, :3] = R @ T[..., :3, :3]
        out[..., :3, 3] = T[..., :3, 3] @ self.dst_from_src[:3, :3].T + self.dst_from_src[:3, 3]
        return out


def align_trajectories(src_T, dst_T, with_scale: bool) -> TrajectoryAlignment:
    """Fit dst_from_src on the positions of corresponding poses src_T, dst_T (N, 4, 4).

    Only the translations enter the fit (rotations are ignored). Returns TrajectoryAlignment
    (dst_from_src (4, 4) with the scale folded into its rotation block, scale, rmse_m).
    """
    src_T = check_transform(src_T, "src_T")
    dst_T = check_transform(dst_T, "dst_T")
    if src_T.ndim != 3 or src_T.shape != dst_T.shape:
        raise ValueError(
            f"src_T and dst_T must both have shape (N, 4, 4), got {src_T.shape} and {dst_T.shape}"
        )
    src_p, dst_p = src_T[:, :3, 3], dst_T[:, :3, 3]
    R, t, s = umeyama(src_p, dst_p, with_scale)
    dst_from_src = np.eye(4)
    dst_from_src[:3, :3] = s * R
    dst_from_src[:3, 3] = t
    residual = dst_p - (s * src_p @ R.T + t)
    rmse = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return TrajectoryAlignment(dst_from_src, s, rmse)
