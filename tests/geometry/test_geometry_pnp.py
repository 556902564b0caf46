"""PnP + RANSAC on synthetic 2D-3D correspondences with a known pose and outliers."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.geometry import make_transform, pose_error, so3_exp
from mavp.geometry.pnp import solve_pnp

K = np.array([[200.0, 0.0, 160.0], [0.0, 200.0, 120.0], [0.0, 0.0, 1.0]])


def _scene(rng, n=200, outlier_fraction=0.3, noise_px=0.3):
    cam_from_world = make_transform(so3_exp([0.1, -0.3, 0.05]), [0.2, -0.1, 1.5])
    # points in front of the camera: sample in the camera frame, map to the world
    pc = np.c_[rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(2, 6, n)]
    R, t = cam_from_world[:3, :3], cam_from_world[:3, 3]
    pw = (pc - t) @ R  # R^T (pc - t)
    uv = pc[:, :2] / pc[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    uv += rng.normal(0, noise_px, uv.shape)
    bad = rng.random(n) < outlier_fraction
    uv[bad] = rng.uniform([0, 0], [320, 240], (bad.sum(), 2))
    return cam_from_world, uv, pw, bad


def test_pnp_recovers_a_known_pose_despite_outliers():
    rng = np.random.default_rng(0)
    truth, uv, pw, bad = _scene(rng)
    res = solve_pnp(uv, pw, K, threshold_px=2.0, min_inliers=30, seed=1)
    assert res is not None
    d_m, d_rad = pose_error(res.cam_from_world, truth)
    assert d_m < 0.005 and np.degrees(d_rad) < 0.1
    # the outliers are found (a random outlier can land within 2 px by chance: allow a few)
    assert (res.inliers & bad).sum() <= 3
    assert res.inliers[~bad].mean() > 0.95
    assert res.reprojection_error_px < 1.0
    assert res.covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(res.covariance) > 0)


def test_pnp_is_deterministic_for_a_seed():
    rng = np.random.default_rng(3)
    _, uv, pw, _ = _scene(rng, outlier_fraction=0.5)
    a = solve_pnp(uv, pw, K, seed=7)
    b = solve_pnp(uv, pw, K, seed=7)
    np.testing.assert_array_equal(a.cam_from_world, b.cam_from_world)


def test_pnp_without_a_consistent_pose_returns_none():
    rng = np.random.default_rng(1)
    uv = rng.uniform([0, 0], [320, 240], (100, 2))
    pw = rng.uniform(-3, 3, (100, 3)) + [0, 0, 5]
    assert solve_pnp(uv, pw, K, threshold_px=1.0, min_inliers=30) is None
    assert solve_pnp(uv[:3], pw[:3], K) is None  # too few correspondences


def test_pnp_rejects_bad_input():
    with pytest.raises(ValueError, match="finite"):
        solve_pnp(np.full((10, 2), np.nan), np.zeros((10, 3)), K)
    with pytest.raises(ValueError, match="points3d"):
        solve_pnp(np.zeros((10, 2)), np.zeros((9, 3)), K)
    with pytest.raises(ValueError, match="points2d"):
        solve_pnp(np.zeros((10, 3)), np.zeros((10, 3)), K)
