"""Eq. 2 and Eq. 3 against hand-computed transforms; smoothing, jump limits, gating, modes,
timestamp pairing and the offline episode alignment."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.geometry import make_transform, rotation_z, transform_from_pose2d, wrap_angle
from mavp.localisation import AlignmentConfig
from mavp.localisation.alignment import MapOdomAligner, align_episode, alignment_from_fix, base_pose_in_map

# A head camera 1.2 m up, 0.1 m forward, looking along the base's x axis (OpenCV axes).
CAM_R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
BASE_FROM_CAM = make_transform(CAM_R, [0.1, 0.0, 1.2])


def test_eq2_alignment_by_hand():
    map_from_odom = make_transform(rotation_z(np.pi / 2), [1.0, 2.0, 0.0])
    odom_from_cam = transform_from_pose2d([3.0, 0.0, 0.0]) @ BASE_FROM_CAM
    map_from_cam = map_from_odom @ odom_from_cam
    np.testing.assert_allclose(alignment_from_fix(map_from_cam, odom_from_cam), map_from_odom, atol=1e-12)


def test_eq3_base_pose_by_hand():
    # odom rotated 90 deg and shifted (1, 2) from the map; the base at (1, 0) in odom, facing
    # odom x: in the map it is at (1, 2) + R90 (1, 0) = (1, 3), facing map y (yaw 90 deg).
    map_from_odom = make_transform(rotation_z(np.pi / 2), [1.0, 2.0, 0.0])
    odom_from_base = transform_from_pose2d([1.0, 0.0, 0.0])
    # the torso turned the head by 30 deg: base_from_cam changes, the base pose must not
    base_from_cam = make_transform(rotation_z(np.radians(30)), [0.0, 0.0, 0.3]) @ BASE_FROM_CAM
    odom_from_cam = odom_from_base @ base_from_cam
    np.testing.assert_allclose(base_pose_in_map(map_from_odom, odom_from_cam, base_from_cam),
                               [1.0, 3.0, np.pi / 2], atol=1e-12)


def _aligner(**kw) -> MapOdomAligner:
    return MapOdomAligner(AlignmentConfig(**kw))


def test_first_fix_sets_the_alignment_and_step_returns_the_base_pose():
    a = _aligner()
    assert a.step(0.0, BASE_FROM_CAM, BASE_FROM_CAM) is None  # not aligned yet
    truth = make_transform(rotation_z(0.3), [2.0, -1.0, 0.0])
    pose = a.step(0.1, BASE_FROM_CAM, BASE_FROM_CAM, localisation=(0.1, truth @ BASE_FROM_CAM))
    np.testing.assert_allclose(pose, [2.0, -1.0, 0.3], atol=1e-9)


def test_smoothing_moves_part_way_and_the_jump_is_capped():
    a = _aligner(smoothing_alpha=0.5, max_step_m=None, max_step_deg=None)
    a.add_odometry(0.0, BASE_FROM_CAM)
    a.add_localisation(0.0, BASE_FROM_CAM)  # map = odom
    a.add_odometry(1.0, BASE_FROM_CAM)
    a.add_localisation(1.0, make_transform(np.eye(3), [0.1, 0, 0]) @ BASE_FROM_CAM)
    np.testing.assert_allclose(a.map_from_odom[:3, 3], [0.05, 0, 0], atol=1e-9)  # half way
    b = _aligner(smoothing_alpha=1.0, max_step_m=0.02, max_step_deg=0.5)
    b.add_odometry(0.0, BASE_FROM_CAM)
    b.add_localisation(0.0, BASE_FROM_CAM)
    b.add_odometry(1.0, BASE_FROM_CAM)
    b.add_localisation(1.0, make_transform(rotation_z(np.radians(3)), [0.1, 0, 0]) @ BASE_FROM_CAM)
    # the camera (the pivot) moves by exactly the cap; the rotation by the angular cap
    cam = b.map_from_odom @ BASE_FROM_CAM
    assert np.linalg.norm(cam[:3, 3] - BASE_FROM_CAM[:3, 3]) == pytest.approx(0.02, abs=1e-9)
    yaw = np.arctan2(b.map_from_odom[1, 0], b.map_from_odom[0, 0])
    assert np.degrees(yaw) == pytest.approx(0.5, abs=1e-6)


def test_outliers_are_gated_and_persistent_disagreement_reinitialises():
    a = _aligner(gate_m=0.1, reinit_after=3)
    a.add_odometry(0.0, BASE_FROM_CAM)
    assert a.add_localisation(0.0, BASE_FROM_CAM)
    far = make_transform(np.eye(3), [1.0, 0, 0]) @ BASE_FROM_CAM
    held = a.map_from_odom.copy()
    for k in range(1, 3):
        a.add_odometry(float(k), BASE_FROM_CAM)
        assert not a.add_localisation(float(k), far)
        np.testing.assert_array_equal(a.map_from_odom, held)
    a.add_odometry(3.0, BASE_FROM_CAM)
    assert not a.add_localisation(3.0, far)  # third rejection in a row: restart
    assert not a.aligned and a.stats.reinitialised == 1
    a.add_odometry(4.0, BASE_FROM_CAM)
    assert a.add_localisation(4.0, far)
    np.testing.assert_allclose(a.map_from_odom[:3, 3], [1.0, 0, 0], atol=1e-9)


def test_initial_mode_fixes_the_alignment_after_the_first_fix():
    a = _aligner(mode="initial")
    a.add_odometry(0.0, BASE_FROM_CAM)
    assert a.add_localisation(0.0, BASE_FROM_CAM)
    a.add_odometry(1.0, BASE_FROM_CAM)
    assert not a.add_localisation(1.0, make_transform(np.eye(3), [0.05, 0, 0]) @ BASE_FROM_CAM)
    np.testing.assert_allclose(a.map_from_odom, np.eye(4), atol=1e-12)
    assert a.stats.ignored_initial_mode == 1


def test_localisation_pairs_with_interpolated_odometry():
    # the camera moves 1 m along odom x in 1 s; a fix taken at 0.25 s pairs with x = 0.25
    a = _aligner(max_pair_gap_s=0.6)
    a.add_odometry(0.0, BASE_FROM_CAM)
    a.add_odometry(1.0, transform_from_pose2d([1.0, 0.0, 0.0]) @ BASE_FROM_CAM)
    map_from_odom = make_transform(rotation_z(0.2), [0.5, 0.5, 0.0])
    fix = map_from_odom @ transform_from_pose2d([0.25, 0.0, 0.0]) @ BASE_FROM_CAM
    assert a.add_localisation(0.25, fix)
    np.testing.assert_allclose(a.map_from_odom, map_from_odom, atol=1e-9)
    # outside the odometry buffer, or too far from any sample: not paired
    assert not a.add_localisation(1.5, fix)
    b = _aligner(max_pair_gap_s=0.1)
    b.add_odometry(0.0, BASE_FROM_CAM)
    b.add_odometry(1.0, BASE_FROM_CAM)
    assert not b.add_localisation(0.5, fix)
    assert b.stats.rejected_pairing == 1
    with pytest.raises(ValueError, match="before the previous"):
        b.add_odometry(0.5, BASE_FROM_CAM)


def test_offline_alignment_follows_drifting_odometry():
    rng = np.random.default_rng(0)
    T = 100
    times = np.arange(T) * 0.1
    true = np.c_[np.linspace(0, 2, T), np.linspace(0, 1, T), np.linspace(0, 1.0, T)]  # map frame
    map_from_odom0 = transform_from_pose2d([1.0, -2.0, 0.5])
    # odometry drifts: a slowly growing yaw error about the start
    drift = np.linspace(0, np.radians(3), T)
    odom = []
    for k in range(T):
        odom_from_base = np.linalg.inv(map_from_odom0) @ transform_from_pose2d(true[k])
        odom.append(transform_from_pose2d([0, 0, drift[k]]) @ odom_from_base @ BASE_FROM_CAM)
    odom = np.stack(odom)
    bfc = np.repeat(BASE_FROM_CAM[None], T, 0)
    fixes = {k: transform_from_pose2d(true[k] + rng.normal(0, [0.002, 0.002, 0.001])) @ BASE_FROM_CAM
             for k in range(0, T, 5)}
    out = align_episode(times, odom, bfc, fixes, AlignmentConfig(smoothing_alpha=0.5))
    err = np.hypot(*(out.base_pose_map[:, :2] - true[:, :2]).T)
    assert out.aligned_from == 0
    assert np.median(err) < 0.02 and err.max() < 0.06
    assert np.abs(wrap_angle(out.base_pose_map[:, 2] - true[:, 2])).max() < np.radians(1.5)
    with pytest.raises(ValueError, match="no usable localisation"):
        align_episode(times, odom, bfc, {})


def test_config_errors_say_what_to_fix():
    with pytest.raises(ValueError, match="mode"):
        AlignmentConfig(mode="sometimes")
    with pytest.raises(ValueError, match="smoothing_alpha"):
        AlignmentConfig(smoothing_alpha=0.0)
    with pytest.raises(ValueError, match="NaN"):
        MapOdomAligner().add_odometry(0.0, np.full((4, 4), np.nan))
