"""Relabelling a small dataset into the map frame with map localisation and aligned odometry."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.data import Dataset
from mavp.data import features as F
from mavp.geometry import pose2d_from_transform, transform_from_pose2d, wrap_angle
from mavp.localisation.evaluate import fit_world_from_map
from mavp.localisation.relabel import RelabelConfig, relabel_with_map
from mavp.mapping import load_map


@pytest.fixture(scope="session")
def relabelled(loc_dataset, loc_map, tmp_path_factory):
    out = tmp_path_factory.mktemp("relabel") / "data_map"
    return Dataset(relabel_with_map(loc_dataset, loc_map, out, RelabelConfig(every_n_frames=8)))


def test_every_frame_gets_a_map_pose_near_the_truth(relabelled, loc_dataset, loc_map):
    m = load_map(loc_map)
    world_from_map, R_rot = fit_world_from_map(m)  # SIMULATION ONLY: the map to the sim world
    fit = np.eye(4)
    fit[:3, :3], fit[:3, 3] = R_rot, world_from_map[:3, 3]
    for i in relabelled.episode_indices:
        ep, src = relabelled.episode(i), loc_dataset.episode(i)
        assert ep.frames[F.BASE_POSE_MAP].shape == (ep.length, 3)
        np.testing.assert_array_equal(ep.frames[F.ODOM_POSE], src.frames[F.ODOM_POSE])  # kept
        gt = loc_dataset.ground_truth(i)[F.GT_BASE_POSE].astype(float)
        world = pose2d_from_transform(fit @ transform_from_pose2d(ep.frames[F.BASE_POSE_MAP].astype(float)))
        err = np.hypot(*(world[:, :2] - gt[:, :2]).T)
        assert np.median(err) < 0.02 and err.max() < 0.06, (i, np.median(err), err.max())
        yaw = np.abs(wrap_angle(world[:, 2] - gt[:, 2]))
        # fixes every 8 frames and a smoothed alignment: it lags a little in quick turns
        assert np.median(yaw) < np.radians(0.3) and yaw.max() < np.radians(2.0), (i, np.degrees(yaw.max()))


def test_meta_records_the_map_and_the_noise(relabelled, loc_map):
    m = relabelled.mavp_meta("map")
    assert m["source"] == "map-localisation"
    assert m["path"] == str(loc_map.resolve()) and m["sha256"].startswith("sha256:")
    noise = relabelled.mavp_meta("localisation_noise")
    assert noise["samples"] >= 10
    for k in ("sigma_x_m", "sigma_y_m", "sigma_yaw_rad"):
        assert 0 <= noise[k] < 0.02
    report = relabelled.mavp_meta("relabel_report")
    assert all(e["localisations_accepted"] > 0 for e in report["episodes"])


def test_two_worker_processes_give_the_same_labels(relabelled, loc_dataset, loc_map, tmp_path):
    two = Dataset(relabel_with_map(loc_dataset, loc_map, tmp_path / "two", RelabelConfig(every_n_frames=8),
                                   workers=2))
    assert two.episode_indices == relabelled.episode_indices
    for i in two.episode_indices:
        np.testing.assert_array_equal(two.episode(i).frames[F.BASE_POSE_MAP],
                                      relabelled.episode(i).frames[F.BASE_POSE_MAP])
    assert two.mavp_meta("relabel_report") == relabelled.mavp_meta("relabel_report")
    assert two.mavp_meta("localisation_noise") == relabelled.mavp_meta("localisation_noise")
    with pytest.raises(ValueError, match="workers"):
        relabel_with_map(loc_dataset, loc_map, tmp_path / "bad", workers=0)
