"""Stereo visual odometry on a short rendered sequence: drift bound, loss and recovery, and
the cuVSLAM adapter's probe."""

from __future__ import annotations

import numpy as np
import pytest
from loc_data import QUERY_EPISODE

from mavp.odometry import OdometryUnavailable, evaluate_odometry, make_odometry


def test_vo_drift_on_a_rendered_sequence(loc_dataset):
    r = evaluate_odometry(loc_dataset, QUERY_EPISODE, frames=80)
    assert r["lost_frames"] == 0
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
