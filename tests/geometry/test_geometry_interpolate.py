import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from mavp.geometry import (
    interpolate_pose2d,
    interpolate_trajectory,
    interpolate_transform,
    make_transform,
    pose2d_from_transform,
    rotation_angle_between,
    rotation_z,
    smooth_transform,
    transform_from_pose2d,
    transform_points,
)


def random_transforms(rng, n):
    return make_transform(
        Rotation.random(n, random_state=rng).as_matrix(), rng.normal(scale=2.0, size=(n, 3))
    )


def test_interpolate_transform_against_scipy_slerp():
    rng = np.random.default_rng(20)
    T0, T1 = random_transforms(rng, 2)
    alphas = np.array([0.0, 0.1, 0.5, 0.9, 1.0])
    out = interpolate_transform(T0, T1, alphas)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    np.testing.assert_allclose(out[:, :3, :3], slerp(alphas).as_matrix(), atol=1e-10)
    expected_t = (1 - alphas[:, None]) * T0[:3, 3] + alphas[:, None] * T1[:3, 3]
    np.testing.assert_allclose(out[:, :3, 3], expected_t, atol=1e-12)
    np.testing.assert_allclose(interpolate_transform(T0, T1, 0.0), T0, atol=1e-12)
    np.testing.assert_allclose(interpolate_transform(T0, T1, 1.0), T1, atol=1e-10)


def test_interpolate_transform_rejects_alpha_outside_unit_interval():
    with pytest.raises(ValueError, match="alpha"):
        interpolate_transform(np.eye(4), np.eye(4), 1.5)


def test_interpolate_trajectory_against_scipy():
    rng = np.random.default_rng(21)
    times = np.cumsum(rng.uniform(0.05, 0.3, size=12))
    T = random_transforms(rng, 12)
    query = np.sort(rng.uniform(times[0], times[-1], size=40))
    query[0], query[-1] = times[0], times[-1]
    out = interpolate_trajectory(times, T, query)
    slerp = Slerp(times, Rotation.from_matrix(T[:, :3, :3]))
    np.testing.assert_allclose(out[:, :3, :3], slerp(query).as_matrix(), atol=1e-9)
    for k in range(3):
        np.testing.assert_allclose(out[:, k, 3], np.interp(query, times, T[:, k, 3]), atol=1e-12)
    # Sample times give the samples back; a scalar query gives one (4, 4).
    np.testing.assert_allclose(interpolate_trajectory(times, T, times), T, atol=1e-9)
    assert interpolate_trajectory(times, T, float(times[3])).shape == (4, 4)


def test_interpolate_trajectory_yaw_across_pi_goes_through_180():
    times = np.array([0.0, 1.0])
    yaw = np.deg2rad([179.0, -179.0])
    T = transform_from_pose2d(np.column_stack([np.zeros(2), np.zeros(2), yaw]))
    mid = interpolate_trajectory(times, T, 0.5)
    assert abs(pose2d_from_transform(mid)[2]) == pytest.approx(np.pi, abs=1e-9)


def test_interpolate_trajectory_errors():
    times = np.array([0.0, 0.1, 0.2])
    T = np.stack([np.eye(4)] * 3)
    with pytest.raises(ValueError, match=r"0\.25"):
        interpolate_trajectory(times, T, [0.1, 0.25])
    with pytest.raises(ValueError, match="-0.01"):
        interpolate_trajectory(times, T, -0.01)
    clamped = interpolate_trajectory(times, T, [-1.0, 5.0], extrapolate="clamp")
    np.testing.assert_allclose(clamped, T[[0, 2]])
    with pytest.raises(ValueError, match="strictly increasing"):
        interpolate_trajectory(np.array([0.0, 0.1, 0.1]), T, 0.05)
    with pytest.raises(ValueError, match="strictly increasing"):
        interpolate_trajectory(np.array([0.0, 0.2, 0.1]), T, 0.05)
    with pytest.raises(ValueError, match="shape"):
        interpolate_trajectory(times, T[:2], 0.05)
    with pytest.raises(ValueError, match="NaN"):
        interpolate_trajectory(times, T, np.nan)
    bad = T.copy()
    bad[1, 0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        interpolate_trajectory(times, bad, 0.05)
    with pytest.raises(ValueError, match="extrapolate"):
        interpolate_trajectory(times, T, 0.05, extrapolate="linear")


def test_interpolate_single_sample():
    T = np.eye(4)[None]
    np.testing.assert_allclose(interpolate_trajectory([1.0], T, 1.0), np.eye(4))
    with pytest.raises(ValueError, match="outside"):
        interpolate_trajectory([1.0], T, 1.1)


def test_interpolate_pose2d_yaw_short_way():
    times = np.array([0.0, 1.0])
    poses = np.array([[0.0, 0.0, np.deg2rad(179.0)], [2.0, -1.0, np.deg2rad(-179.0)]])
    out = interpolate_pose2d(times, poses, [0.25, 0.5, 0.75])
    np.testing.assert_allclose(out[:, 0], [0.5, 1.0, 1.5])
    np.testing.assert_allclose(out[:, 1], [-0.25, -0.5, -0.75])
    np.testing.assert_allclose(out[:, 2], np.deg2rad([179.5, 180.0, -179.5]), atol=1e-12)
    # Through 180 degrees, never near 0.
    dense = interpolate_pose2d(times, poses, np.linspace(0.0, 1.0, 101))
    assert np.all(np.abs(dense[:, 2]) > np.deg2rad(178.9))


def test_interpolate_pose2d_matches_unwrapped_reference():
    rng = np.random.default_rng(22)
    times = np.arange(30) * 0.1
    yaw_true = np.cumsum(rng.uniform(-0.8, 0.8, size=30)) + 3.0
    xy = rng.normal(size=(30, 2))
    poses = np.column_stack([xy, np.angle(np.exp(1j * yaw_true))])
    query = rng.uniform(0.0, 2.9, size=50)
    out = interpolate_pose2d(times, poses, query)
    ref_yaw = np.interp(query, times, yaw_true)
    np.testing.assert_allclose(np.cos(out[:, 2] - ref_yaw), 1.0, atol=1e-12)
    assert np.all((out[:, 2] > -np.pi) & (out[:, 2] <= np.pi))
    with pytest.raises(ValueError, match="outside"):
        interpolate_pose2d(times, poses, 3.0)
    poses[4, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        interpolate_pose2d(times, poses, 1.0)


def test_smooth_transform_endpoints_and_midpoint():
    T_prev = make_transform(rotation_z(0.0), [0.0, 0.0, 0.0])
    T_new = make_transform(rotation_z(0.4), [1.0, 2.0, 0.0])
    np.testing.assert_allclose(smooth_transform(T_prev, T_new, 1.0), T_new, atol=1e-12)
    np.testing.assert_allclose(smooth_transform(T_prev, T_new, 0.0), T_prev, atol=1e-12)
    mid = smooth_transform(T_prev, T_new, 0.5)
    np.testing.assert_allclose(mid[:3, 3], [0.5, 1.0, 0.0])
    np.testing.assert_allclose(mid[:3, :3], rotation_z(0.2), atol=1e-12)


def test_smooth_transform_step_limits():
    T_prev = np.eye(4)
    T_new = make_transform(rotation_z(0.5), [3.0, 4.0, 0.0])
    out = smooth_transform(T_prev, T_new, 1.0, max_step_m=0.1, max_step_rad=0.05)
    np.testing.assert_allclose(out[:3, 3], [0.06, 0.08, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[:3, :3], rotation_z(0.05), atol=1e-12)
    # Limits that do not bind change nothing.
    loose = smooth_transform(T_prev, T_new, 0.2, max_step_m=10.0, max_step_rad=1.0)
    np.testing.assert_allclose(loose, smooth_transform(T_prev, T_new, 0.2), atol=1e-12)
    # Repeated updates converge to the new transform.
    T = T_prev
    for _ in range(200):
        T = smooth_transform(T, T_new, 0.3, max_step_m=0.1, max_step_rad=0.05)
    np.testing.assert_allclose(T, T_new, atol=1e-9)


def test_smooth_transform_pivot_bounds_the_point_motion():
    pivot = np.array([5.0, 0.0, 0.0])
    T_prev = np.eye(4)
    # A pure rotation about the pivot: the pivot itself does not move.
    about_pivot = np.eye(4)
    about_pivot[:3, :3] = rotation_z(0.2)
    about_pivot[:3, 3] = pivot - rotation_z(0.2) @ pivot
    out = smooth_transform(T_prev, about_pivot, 1.0, max_step_m=0.0, pivot=pivot)
    np.testing.assert_allclose(out, about_pivot, atol=1e-12)
    # Without the pivot the same call freezes the origin and cannot follow.
    no_pivot = smooth_transform(T_prev, about_pivot, 1.0, max_step_m=0.0)
    np.testing.assert_allclose(no_pivot[:3, 3], 0.0, atol=1e-12)
    # A large jump moves the pivot by at most max_step_m.
    far = make_transform(rotation_z(-0.3), [1.0, -2.0, 0.5])
    step = smooth_transform(T_prev, far, 0.8, max_step_m=0.02, max_step_rad=0.01, pivot=pivot)
    moved = np.linalg.norm(transform_points(step, pivot) - pivot)
    assert moved == pytest.approx(0.02)
    assert rotation_angle_between(np.eye(3), step[:3, :3]) == pytest.approx(0.01)


def test_smooth_transform_rejects_bad_input():
    with pytest.raises(ValueError, match="max_step_m"):
        smooth_transform(np.eye(4), np.eye(4), 0.5, max_step_m=-1.0)
    with pytest.raises(ValueError, match="alpha"):
        smooth_transform(np.eye(4), np.eye(4), 2.0)
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        smooth_transform(np.eye(4), bad, 0.5)
