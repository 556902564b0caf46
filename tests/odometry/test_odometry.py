"""Stereo visual odometry on a short rendered sequence: drift bound, loss and recovery, and
the cuVSLAM adapter's probe."""

from __future__ import annotations

import numpy as np
import pytest
from tests.helpers.localisation import QUERY_EPISODE

from mavp.odometry import OdometryUnavailable, evaluate_odometry, make_odometry
from mavp.odometry.stereo_vo import StereoVOConfig


def test_vo_drift_on_a_rendered_sequence(loc_dataset):
    r = evaluate_odometry(loc_dataset, QUERY_EPISODE, frames=80)
    assert r["lost_frames"] == 0 and r["vetoed_frames"] == 0
    assert r["distance_m"] > 0.2
    # a bound, not the figure: the benchmark measures drift on whole episodes
    assert r["final_position_error_cm"] < max(3.0, 0.05 * 100 * r["distance_m"]), r
    assert r["final_rotation_error_deg"] < 2.0, r


def test_tracking_loss_is_reported_and_recovers(loc_dataset, robot):
    cl, cr = robot.camera("head_left"), robot.camera("head_right")
    vo = make_odometry("stereo-klt", cl.K(), np.linalg.inv(cr.link_from_cam) @ cl.link_from_cam,
                       (cl.width, cl.height), K_right=cr.K())
    idx = np.arange(6)
    L = loc_dataset.images(QUERY_EPISODE, "head_left", frames=idx)
    R = loc_dataset.images(QUERY_EPISODE, "head_right", frames=idx)
    assert not vo.track(0.0, L[0], R[0]).tracking_lost
    held = vo.track(0.1, L[1], R[1]).odom_from_cam
    black = np.zeros_like(L[0])
    lost = vo.track(0.2, black, black)
    assert lost.tracking_lost
    np.testing.assert_array_equal(lost.odom_from_cam, held)  # held, not invented
    assert vo.track(0.3, black, black).tracking_lost  # still nothing to track
    back = vo.track(0.4, L[2], R[2])
    assert not back.tracking_lost and back.recovered and back.keyframe
    assert not vo.track(0.5, L[3], R[3]).tracking_lost
    with pytest.raises(ValueError, match="does not follow"):
        vo.track(0.5, L[4], R[4])


def test_cuvslam_adapter_is_probed():
    try:
        import cuvslam  # noqa: F401
    except ImportError:
        with pytest.raises(OdometryUnavailable, match="PyCuVSLAM"):
            make_odometry("cuvslam", np.eye(3), np.eye(4), (320, 240))
    with pytest.raises(ValueError, match="unknown odometry"):
        make_odometry("orb", np.eye(3), np.eye(4), (320, 240))


def _rig(robot):
    cl, cr = robot.camera("head_left"), robot.camera("head_right")
    return cl, cr, np.linalg.inv(cr.link_from_cam) @ cl.link_from_cam


def _belt_frames(loc_dataset, robot, n: int, px_per_frame: int):
    """The first stereo pair of the query episode, held still, with a textured belt across half
    of the view that slides ``px_per_frame`` to the side each frame (same disparity in both
    images: a rigid plane 1.5 m away, moving)."""
    cl, _, right_from_left = _rig(robot)
    L0 = loc_dataset.images(QUERY_EPISODE, "head_left", frames=np.arange(1))[0]
    R0 = loc_dataset.images(QUERY_EPISODE, "head_right", frames=np.arange(1))[0]
    h, w = L0.shape[:2]
    rng = np.random.default_rng(0)
    tex = np.kron((rng.random((h // 6 + 1, w // 6 + 1)) * 255).astype(np.uint8), np.ones((6, 6), np.uint8))
    pw, ph, x0, y0 = int(w * 0.6), int(h * 0.5), int(w * 0.2), int(h * 0.4)
    disp = int(round(cl.K()[0, 0] * abs(right_from_left[0, 3]) / 1.5))
    for k in range(n):
        belt = np.repeat(np.roll(tex, px_per_frame * k, axis=1)[:ph, :pw, None], 3, axis=2)
        L, R = L0.copy(), R0.copy()
        L[y0:y0 + ph, x0:x0 + pw] = belt
        R[y0:y0 + ph, x0 - disp:x0 - disp + pw] = belt
        yield L, R


def test_motion_prior_keeps_a_moving_belt_from_dragging_a_still_camera(loc_dataset, robot):
    cl, cr, right_from_left = _rig(robot)
    moved = {}
    for prior in (None, np.eye(4)):  # the base odometry says: standing still
        vo = make_odometry("stereo-klt", cl.K(), right_from_left, (cl.width, cl.height), K_right=cr.K())
        for k, (L, R) in enumerate(_belt_frames(loc_dataset, robot, 8, 3)):
            r = vo.track(0.1 * k, L, R, motion_prior=None if k == 0 else prior)
            assert not r.tracking_lost
        moved["visual" if prior is None else "prior"] = float(np.linalg.norm(r.odom_from_cam[:3, 3]))
    assert moved["visual"] > 0.05, moved  # the belt holds most corners and wins RANSAC ...
    assert moved["prior"] < 0.005, moved  # ... unless tracks off the prior's prediction are dropped
    assert vo.gated_tracks > 0


def test_motion_prior_vetoes_a_step_when_a_moving_plane_fills_the_view(loc_dataset, robot):
    """A textured plane 1.5 m away fills both images and slides 3 px a frame: no track passes
    the prior's gate, so all go to PnP, which follows the plane. The prior (standing still)
    vetoes that step: the frame is reported lost and the pose held."""
    cl, cr, right_from_left = _rig(robot)
    h, w = cl.height, cl.width
    rng = np.random.default_rng(1)
    tex = np.kron((rng.random((h // 6 + 1, w // 6 + 1)) * 255).astype(np.uint8), np.ones((6, 6), np.uint8))[:h, :w]
    disp = int(round(cl.K()[0, 0] * abs(right_from_left[0, 3]) / 1.5))
    moved = {}
    no_veto = StereoVOConfig(prior_veto_m=10.0, prior_veto_deg=90.0)
    for name, config in (("veto", StereoVOConfig()), ("no veto", no_veto)):
        vo = make_odometry("stereo-klt", cl.K(), right_from_left, (cl.width, cl.height), config, cr.K())
        lost = 0
        for k in range(8):
            plane = np.roll(tex, 3 * k, axis=1)
            L = np.repeat(plane[:, :, None], 3, axis=2)
            R = np.repeat(np.roll(plane, -disp, axis=1)[:, :, None], 3, axis=2)
            lost += vo.track(0.1 * k, L, R, motion_prior=None if k == 0 else np.eye(4)).tracking_lost
        moved[name] = (float(np.linalg.norm(vo.odom_from_cam[:3, 3])), lost, vo.vetoed_frames)
    assert moved["no veto"][0] > 0.05 and moved["no veto"][2] == 0, moved  # PnP follows the plane ...
    assert moved["veto"][0] < 0.005, moved  # ... unless the prior rules its step out
    assert moved["veto"][1] > 0 and moved["veto"][2] == moved["veto"][1], moved  # and says so


def test_motion_prior_carries_the_pose_across_lost_frames(loc_dataset, robot):
    cl, cr, right_from_left = _rig(robot)
    vo = make_odometry("stereo-klt", cl.K(), right_from_left, (cl.width, cl.height), K_right=cr.K())
    L = loc_dataset.images(QUERY_EPISODE, "head_left", frames=np.arange(3))
    R = loc_dataset.images(QUERY_EPISODE, "head_right", frames=np.arange(3))
    vo.track(0.0, L[0], R[0])
    held = vo.track(0.1, L[1], R[1]).odom_from_cam
    step = np.eye(4)
    step[2, 3] = 0.05  # 5 cm forward per frame, by the base odometry
    black = np.zeros_like(L[0])
    lost = vo.track(0.2, black, black, motion_prior=step)
    assert lost.tracking_lost
    np.testing.assert_allclose(lost.odom_from_cam, held @ step)  # dead-reckoned, and reported lost
    again = vo.track(0.3, black, black, motion_prior=step)
    np.testing.assert_allclose(again.odom_from_cam, held @ step @ step)
    with pytest.raises(ValueError, match="motion_prior"):
        vo.track(0.4, L[2], R[2], motion_prior=np.full((4, 4), np.nan))
