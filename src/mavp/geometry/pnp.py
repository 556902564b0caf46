"""Absolute camera pose from 2D-3D correspondences: PnP inside RANSAC, then refinement.

OpenCV's ``solvePnPRansac`` (P3P hypotheses, seeded through ``cv2.setRNGSeed``) finds the
inliers, Levenberg-Marquardt on the inliers refines the pose, and the Gauss-Newton
approximation sigma^2 (J^T J)^-1 of the refined reprojection residuals gives the covariance.
Pixels follow COLMAP's convention (the centre of the top-left pixel is (0.5, 0.5)), as
``mavp.mapping.features`` stores keypoints; they are shifted to OpenCV's here.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class PnPResult:
    """cam_from_world: (4, 4) float64 (world = the frame of the 3-D points); inliers: (N,)
    bool over the input correspondences; reprojection_error_px: mean over the inliers after
    refinement; covariance: (6, 6) of the pose perturbation (rotation vector rad, then
    translation m, both of cam_from_world), or None when it could not be formed."""

    cam_from_world: np.ndarray
    inliers: np.ndarray
    num_inliers: int
    reprojection_error_px: float
    covariance: np.ndarray | None

    @property
    def world_from_cam(self) -> np.ndarray:
        from mavp.geometry import invert

        return invert(self.cam_from_world)


def _check_inputs(points2d, points3d, K) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p2 = np.asarray(points2d, np.float64)
    p3 = np.asarray(points3d, np.float64)
    K = np.asarray(K, np.float64)
    if p2.ndim != 2 or p2.shape[1] != 2:
        raise ValueError(f"points2d must have shape (N, 2) pixels, got {p2.shape}")
    if p3.shape != (len(p2), 3):
        raise ValueError(f"points3d must have shape ({len(p2)}, 3) metres to match points2d, got {p3.shape}")
    if K.shape != (3, 3):
        raise ValueError(f"K must be a (3, 3) intrinsics matrix, got {K.shape}")
    if not (np.isfinite(p2).all() and np.isfinite(p3).all() and np.isfinite(K).all()):
        raise ValueError("points2d, points3d and K must be finite (NaN or inf found)")
    return p2, p3, K


def solve_pnp(points2d, points3d, K, threshold_px: float = 4.0, min_inliers: int = 6,
              iterations: int = 1000, confidence: float = 0.9999, seed: int = 0) -> PnPResult | None:
    """Camera pose from N correspondences, or None when RANSAC finds fewer than ``min_inliers``.

    points2d: (N, 2) pixels (COLMAP convention); points3d: (N, 3) metres in the world frame;
    K: (3, 3) PINHOLE intrinsics in the same pixel convention (``PinholeCamera.K()``);
    threshold_px: RANSAC inlier threshold on the reprojection error. ``seed`` fixes OpenCV's
    RANSAC sampling (the call sets OpenCV's global RNG seed)."""
    p2, p3, K = _check_inputs(points2d, points3d, K)
    if len(p2) < max(4, min_inliers):
        return None
    K_cv = K.copy()
    K_cv[0, 2] -= 0.5
    K_cv[1, 2] -= 0.5
    p2_cv = p2 - 0.5
    cv2.setRNGSeed(int(seed))
    ok, rvec, tvec, idx = cv2.solvePnPRansac(p3, p2_cv, K_cv, None, iterationsCount=int(iterations),
                                             reprojectionError=float(threshold_px), confidence=float(confidence),
                                             flags=cv2.SOLVEPNP_P3P)
    if not ok or idx is None or len(idx) < min_inliers:
        return None
    inl = np.zeros(len(p2), bool)
    inl[idx.ravel()] = True
    rvec, tvec = cv2.solvePnPRefineLM(p3[inl], p2_cv[inl], K_cv, None, rvec, tvec)
    # Re-select inliers with the refined pose, refine once more on them.
    proj, _ = cv2.projectPoints(p3, rvec, tvec, K_cv, None)
    err = np.linalg.norm(proj.reshape(-1, 2) - p2_cv, axis=1)
    depth = (p3 @ cv2.Rodrigues(rvec)[0].T + tvec.ravel())[:, 2]
    inl = (err <= threshold_px) & (depth > 0)
    if inl.sum() < min_inliers:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(p3[inl], p2_cv[inl], K_cv, None, rvec, tvec)
    proj, jac = cv2.projectPoints(p3[inl], rvec, tvec, K_cv, None)
    res = (proj.reshape(-1, 2) - p2_cv[inl]).ravel()
    n = int(inl.sum())
    J = jac[:, :6]
    cov = None
    if n > 3:
        sigma2 = float(res @ res) / max(2 * n - 6, 1)
        try:
            cov = sigma2 * np.linalg.inv(J.T @ J)
        except np.linalg.LinAlgError:
            cov = None
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    mean_err = float(np.mean(np.linalg.norm(res.reshape(-1, 2), axis=1)))
    return PnPResult(T, inl, n, mean_err, cov)
