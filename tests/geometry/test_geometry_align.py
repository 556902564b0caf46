import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mavp.geometry import (
    align_trajectories,
    make_transform,
    pose_error,
    rotation_angle_between,
    umeyama,
)


def known_similarity(rng):
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.normal(scale=2.0, size=3)
    return R, t, 1.7


def test_umeyama_recovers_similarity_with_noise():
    rng = np.random.default_rng(30)
    R, t, s = known_similarity(rng)
    src = rng.uniform(-3.0, 3.0, size=(200, 3))
    dst = s * src @ R.T + t + rng.normal(scale=0.005, size=src.shape)
    R_est, t_est, s_est = umeyama(src, dst, with_scale=True)
    assert rotation_angle_between(R_est, R) < np.deg2rad(0.05)
    np.testing.assert_allclose(t_est, t, atol=5e-3)
    assert s_est == pytest.approx(s, rel=1e-3)


def test_umeyama_rigid_exact_and_matches_scipy_rotation():
    rng = np.random.default_rng(31)
    R, t, _ = known_similarity(rng)
    src = rng.normal(size=(10, 3))
    dst = src @ R.T + t
    R_est, t_est, s_est = umeyama(src, dst, with_scale=False)
    assert s_est == 1.0
    np.testing.assert_allclose(R_est, R, atol=1e-10)
    np.testing.assert_allclose(t_est, t, atol=1e-10)
    # Reference: scipy's Kabsch on the centred noisy points.
    dst_noisy = dst + rng.normal(scale=0.01, size=dst.shape)
    R_est, _, _ = umeyama(src, dst_noisy, with_scale=False)
    ref, _ = Rotation.align_vectors(dst_noisy - dst_noisy.mean(0), src - src.mean(0))
    np.testing.assert_allclose(R_est, ref.as_matrix(), atol=1e-9)


def test_umeyama_never_returns_a_reflection():
    rng = np.random.default_rng(32)
    src = rng.normal(size=(20, 3))
    dst = src * np.array([1.0, 1.0, -1.0])  # a mirror image
    R, _, _ = umeyama(src, dst, with_scale=True)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_umeyama_planar_points_are_enough():
    rng = np.random.default_rng(33)
    R, t, _ = known_similarity(rng)
    src = np.column_stack([rng.normal(size=(3, 2)), np.zeros(3)])
    R_est, t_est, _ = umeyama(src, src @ R.T + t, with_scale=False)
    np.testing.assert_allclose(R_est, R, atol=1e-9)
    np.testing.assert_allclose(t_est, t, atol=1e-9)


def test_umeyama_errors():
    with pytest.raises(ValueError, match="at least 3"):
        umeyama(np.zeros((2, 3)), np.zeros((2, 3)), with_scale=True)
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="collinear"):
        umeyama(line, line + 1.0, with_scale=False)
    with pytest.raises(ValueError, match="collinear"):
        umeyama(np.ones((4, 3)), np.ones((4, 3)), with_scale=True)
    with pytest.raises(ValueError, match="shape"):
        umeyama(np.zeros((4, 3)), np.zeros((5, 3)), with_scale=True)
    pts = np.random.default_rng(34).normal(size=(5, 3))
    bad = pts.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        umeyama(pts, bad, with_scale=True)


def test_align_trajectories_recovers_dst_from_src():
    rng = np.random.default_rng(35)
    R, t, s = known_similarity(rng)
    n = 50
    src_T = make_transform(
        Rotation.random(n, random_state=rng).as_matrix(), rng.uniform(-2, 2, size=(n, 3))
    )
    dst_T = src_T.copy()
    dst_T[:, :3, :3] = R @ src_T[:, :3, :3]
    dst_T[:, :3, 3] = s * src_T[:, :3, 3] @ R.T + t
    result = align_trajectories(src_T, dst_T, with_scale=True)
    expected = np.eye(4)
    expected[:3, :3], expected[:3, 3] = s * R, t
    np.testing.assert_allclose(result.dst_from_src, expected, atol=1e-9)
    assert result.scale == pytest.approx(s)
    assert result.rmse_m < 1e-9
    mapped = result.transform_poses(src_T)
    trans_err, rot_err = pose_error(mapped, dst_T)
    assert trans_err.max() < 1e-9 and rot_err.max() < 1e-7
    # Rigid fit of the same data: scale 1 and a rigid matrix.
    rigid = align_trajectories(src_T, dst_T, with_scale=False)
    assert rigid.scale == 1.0
    R_rigid = rigid.dst_from_src[:3, :3]
    np.testing.assert_allclose(R_rigid @ R_rigid.T, np.eye(3), atol=1e-12)
    assert rigid.rmse_m > 0.1


def test_align_trajectories_shape_error():
    with pytest.raises(ValueError, match="shape"):
        align_trajectories(np.stack([np.eye(4)] * 4), np.stack([np.eye(4)] * 3), with_scale=False)
