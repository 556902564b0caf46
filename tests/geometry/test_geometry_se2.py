import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mavp.geometry import (
    body_to_world_velocity,
    invert,
    make_transform,
    pose2d_from_transform,
    se2_compose,
    se2_difference,
    se2_from_matrix,
    se2_inverse,
    se2_relative,
    se2_to_matrix,
    transform_from_pose2d,
    world_to_body_velocity,
)


def random_poses(rng, n):
    return np.column_stack(
        [rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-np.pi, np.pi, n)]
    )


def test_compose_matches_matrix_product():
    rng = np.random.default_rng(10)
    a, b = random_poses(rng, 100), random_poses(rng, 100)
    expected = se2_from_matrix(se2_to_matrix(a) @ se2_to_matrix(b))
    np.testing.assert_allclose(se2_compose(a, b), expected, atol=1e-12)


def test_compose_hand_case_and_yaw_wrap():
    a_from_b = np.array([1.0, 0.0, np.pi / 2])
    b_from_c = np.array([1.0, 0.0, np.pi / 2 + 0.1])
    out = se2_compose(a_from_b, b_from_c)
    np.testing.assert_allclose(out, [1.0, 1.0, -np.pi + 0.1], atol=1e-12)


def test_inverse_and_relative_round_trips():
    rng = np.random.default_rng(11)
    a, b = random_poses(rng, 100), random_poses(rng, 100)
    np.testing.assert_allclose(se2_compose(a, se2_inverse(a)), np.zeros((100, 3)), atol=1e-12)
    np.testing.assert_allclose(se2_compose(se2_inverse(a), a), np.zeros((100, 3)), atol=1e-12)
    a_from_b = se2_relative(a, b)
    np.testing.assert_allclose(se2_compose(a, a_from_b), b, atol=1e-12)
    np.testing.assert_allclose(
        se2_to_matrix(se2_inverse(a)), np.linalg.inv(se2_to_matrix(a)), atol=1e-12
    )


def test_relative_hand_case():
    # b is 1 m ahead of a, which faces +y: seen from a, b is straight ahead.
    a = np.array([2.0, 3.0, np.pi / 2])
    b = np.array([2.0, 4.0, np.pi / 2])
    np.testing.assert_allclose(se2_relative(a, b), [1.0, 0.0, 0.0], atol=1e-12)


def test_difference_wraps_yaw():
    target = np.array([1.0, 2.0, np.deg2rad(-179.0)])
    current = np.array([0.5, 2.5, np.deg2rad(179.0)])
    np.testing.assert_allclose(se2_difference(target, current), [0.5, -0.5, np.deg2rad(2.0)])


def test_velocity_frames():
    # A base facing +y moving forward (body +x) moves along world +y.
    facing_y = np.pi / 2
    np.testing.assert_allclose(body_to_world_velocity([1, 0], facing_y), [0, 1], atol=1e-15)
    np.testing.assert_allclose(world_to_body_velocity([0, 1], facing_y), [1, 0], atol=1e-15)
    rng = np.random.default_rng(12)
    v = rng.normal(size=(30, 3))
    yaw = rng.uniform(-np.pi, np.pi, 30)
    body = world_to_body_velocity(v, yaw)
    np.testing.assert_allclose(body[:, 2], v[:, 2])
    np.testing.assert_allclose(body_to_world_velocity(body, yaw), v, atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        world_to_body_velocity([1.0], 0.0)


def test_pose2d_round_trip_batch():
    rng = np.random.default_rng(13)
    poses = random_poses(rng, 50)
    T = transform_from_pose2d(poses, z=0.3)
    assert T.shape == (50, 4, 4)
    np.testing.assert_allclose(T[:, 2, 3], 0.3)
    np.testing.assert_allclose(pose2d_from_transform(T), poses, atol=1e-12)
    np.testing.assert_allclose(pose2d_from_transform(T[0]), poses[0], atol=1e-12)


def test_pose2d_yaw_robust_to_pitch_and_roll():
    # yaw then pitch then roll (intrinsic z-y-x): heading of the body x axis stays yaw.
    for yaw in (0.3, -2.5, np.pi):
        for pitch, roll in ((0.2, 0.0), (-0.4, 0.3), (1.2, -0.7)):
            R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
            T = make_transform(R, [1.0, -2.0, 0.5])
            out = pose2d_from_transform(T)
            np.testing.assert_allclose(out[:2], [1.0, -2.0])
            assert out[2] == pytest.approx(yaw if yaw != -np.pi else np.pi, abs=1e-12)


def test_pose2d_errors():
    straight_up = make_transform(Rotation.from_euler("y", -np.pi / 2).as_matrix(), np.zeros(3))
    with pytest.raises(ValueError, match="vertical"):
        pose2d_from_transform(straight_up)
    T = np.eye(4)
    T[0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        pose2d_from_transform(T)
    with pytest.raises(ValueError, match="NaN"):
        transform_from_pose2d([0.0, np.nan, 0.0])


def test_planar_and_se2_agree_with_se3():
    rng = np.random.default_rng(14)
    a, b = random_poses(rng, 20), random_poses(rng, 20)
    Ta, Tb = transform_from_pose2d(a), transform_from_pose2d(b)
    np.testing.assert_allclose(pose2d_from_transform(Ta @ Tb), se2_compose(a, b), atol=1e-12)
    np.testing.assert_allclose(pose2d_from_transform(invert(Ta)), se2_inverse(a), atol=1e-12)
