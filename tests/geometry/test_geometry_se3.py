import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mavp.geometry import (
    check_transform,
    from_pos_quat,
    invert,
    make_transform,
    matrix_from_quat_wxyz,
    orthonormalize,
    pose_error,
    quat_wxyz_from_matrix,
    rotation_angle_between,
    rotation_z,
    se3_exp,
    se3_log,
    so3_exp,
    so3_log,
    to_pos_quat,
    transform_points,
)


def random_transforms(rng, n):
    R = Rotation.random(n, random_state=rng).as_matrix()
    t = rng.normal(scale=3.0, size=(n, 3))
    return make_transform(R, t)


def scipy_wxyz(rot):
    xyzw = rot.as_quat()
    return np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)


def test_make_transform_layout():
    R = rotation_z(0.3)
    T = make_transform(R, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(T[:3, :3], R)
    np.testing.assert_array_equal(T[:3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


def test_make_transform_rejects_non_rotation():
    with pytest.raises(ValueError, match="not a rotation"):
        make_transform(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ValueError, match="not a rotation"):
        make_transform(2 * np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        make_transform(np.eye(3), [0.0, np.nan, 0.0])


def test_invert_round_trip_and_matches_numpy():
    rng = np.random.default_rng(1)
    T = random_transforms(rng, 50)
    Ti = invert(T)
    np.testing.assert_allclose(Ti @ T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    np.testing.assert_allclose(Ti, np.linalg.inv(T), atol=1e-12)
    np.testing.assert_allclose(invert(invert(T)), T, atol=1e-12)


def test_compose_right_to_left_names():
    rng = np.random.default_rng(2)
    map_from_odom, odom_from_cam, base_from_cam = random_transforms(rng, 3)
    map_from_base = map_from_odom @ odom_from_cam @ invert(base_from_cam)
    p_base = rng.normal(size=(7, 3))
    # Same point through the chain one frame at a time.
    p_cam = transform_points(invert(base_from_cam), p_base)
    p_odom = transform_points(odom_from_cam, p_cam)
    p_map = transform_points(map_from_odom, p_odom)
    np.testing.assert_allclose(transform_points(map_from_base, p_base), p_map, atol=1e-12)


def test_transform_points_against_scipy():
    rng = np.random.default_rng(3)
    rot = Rotation.random(random_state=rng)
    t = rng.normal(size=3)
    pts = rng.normal(size=(20, 3))
    T = make_transform(rot.as_matrix(), t)
    np.testing.assert_allclose(transform_points(T, pts), rot.apply(pts) + t, atol=1e-12)
    np.testing.assert_allclose(transform_points(T, pts[0]), rot.apply(pts[0]) + t, atol=1e-12)


def test_rotation_z_hand_case():
    R = rotation_z(np.pi / 2)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    assert rotation_z(np.zeros(4)).shape == (4, 3, 3)


def test_quaternion_wxyz_against_scipy():
    rng = np.random.default_rng(4)
    rot = Rotation.random(500, random_state=rng)
    expected = scipy_wxyz(rot)
    expected *= np.sign(expected[:, :1])
    np.testing.assert_allclose(quat_wxyz_from_matrix(rot.as_matrix()), expected, atol=1e-12)
    np.testing.assert_allclose(matrix_from_quat_wxyz(scipy_wxyz(rot)), rot.as_matrix(), atol=1e-12)


def test_quaternion_near_180_degrees():
    for axis in np.eye(3):
        for angle in (np.pi, np.pi - 1e-9):
            rot = Rotation.from_rotvec(axis * angle)
            q = quat_wxyz_from_matrix(rot.as_matrix())
            np.testing.assert_allclose(matrix_from_quat_wxyz(q), rot.as_matrix(), atol=1e-12)


def test_mujoco_order_is_scalar_first():
    # 90 degrees about z: MuJoCo stores (cos 45, 0, 0, sin 45).
    c = np.sqrt(0.5)
    T = from_pos_quat([1.0, 2.0, 3.0], [c, 0.0, 0.0, c])
    np.testing.assert_allclose(T[:3, :3], rotation_z(np.pi / 2), atol=1e-12)
    pos, quat = to_pos_quat(T)
    np.testing.assert_allclose(pos, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(quat, [c, 0.0, 0.0, c], atol=1e-12)


def test_from_pos_quat_normalises_and_rejects_zero():
    T = from_pos_quat(np.zeros(3), [2.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(T, np.eye(4))
    with pytest.raises(ValueError, match="zero norm"):
        from_pos_quat(np.zeros(3), np.zeros(4))


def test_pos_quat_round_trip_batch():
    rng = np.random.default_rng(5)
    T = random_transforms(rng, 30)
    pos, quat = to_pos_quat(T)
    assert pos.shape == (30, 3) and quat.shape == (30, 4)
    np.testing.assert_allclose(from_pos_quat(pos, quat), T, atol=1e-12)


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-3, 1.0, 3.0, np.pi - 1e-7, np.pi])
def test_so3_exp_log_against_scipy(scale):
    rng = np.random.default_rng(6)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    rotvec = axes * scale
    R = so3_exp(rotvec)
    np.testing.assert_allclose(R, Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-12)
    back = so3_log(R)
    if scale < np.pi - 1e-6:
        np.testing.assert_allclose(back, rotvec, atol=1e-9)
    else:
        # At 180 degrees +axis and -axis are the same rotation.
        np.testing.assert_allclose(so3_exp(back), R, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(back, axis=1), scale, atol=1e-6)


def test_rotation_angle_between_against_scipy():
    rng = np.random.default_rng(7)
    r1 = Rotation.random(200, random_state=rng)
    r2 = Rotation.random(200, random_state=rng)
    expected = (r1.inv() * r2).magnitude()
    got = rotation_angle_between(r1.as_matrix(), r2.as_matrix())
    np.testing.assert_allclose(got, expected, atol=1e-10)
    assert rotation_angle_between(np.eye(3), rotation_z(np.pi)) == pytest.approx(np.pi)
    assert rotation_angle_between(np.eye(3), rotation_z(1e-9)) == pytest.approx(1e-9, rel=1e-6)


def test_pose_error_hand_case():
    T_a = make_transform(np.eye(3), [0.0, 0.0, 0.0])
    T_b = make_transform(rotation_z(np.deg2rad(10.0)), [0.03, 0.04, 0.0])
    trans, rot = pose_error(T_a, T_b)
    assert trans == pytest.approx(0.05)
    assert rot == pytest.approx(np.deg2rad(10.0))
    trans_b, rot_b = pose_error(np.stack([T_a, T_b]), np.stack([T_b, T_b]))
    np.testing.assert_allclose(trans_b, [0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(rot_b, [np.deg2rad(10.0), 0.0], atol=1e-7)


def test_se3_exp_log_round_trip():
    rng = np.random.default_rng(8)
    T = random_transforms(rng, 100)
    np.testing.assert_allclose(se3_exp(se3_log(T)), T, atol=1e-9)
    # Pure translation: the twist is the translation.
    np.testing.assert_allclose(se3_log(make_transform(np.eye(3), [1.0, 2.0, 3.0]))[:3], [1, 2, 3])
    # A screw motion: rotation by theta about z with velocity v along x moves along an arc.
    theta = 0.5
    T_screw = se3_exp([1.0, 0.0, 0.0, 0.0, 0.0, theta])
    np.testing.assert_allclose(
        T_screw[:3, 3], [np.sin(theta) / theta, (1 - np.cos(theta)) / theta, 0.0], atol=1e-12
    )


def test_orthonormalize_and_check_transform():
    rng = np.random.default_rng(9)
    R = Rotation.random(random_state=rng).as_matrix()
    noisy = R + 1e-4 * rng.normal(size=(3, 3))
    fixed = orthonormalize(noisy)
    np.testing.assert_allclose(fixed.T @ fixed, np.eye(3), atol=1e-12)
    assert np.linalg.det(fixed) == pytest.approx(1.0)
    assert rotation_angle_between(fixed, R) < 1e-3
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        check_transform(bad)
    with pytest.raises(ValueError, match="shape"):
        invert(np.eye(3))
