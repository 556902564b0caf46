"""derive_dataset adds vector columns and keeps the source's videos and ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.helpers.dataset import CAMERAS, T, write_dataset

from mavp.data import Dataset, InvalidEpisodeError, dataset_info, derive_dataset
from mavp.data.features import BASE_POSE_MAP, POSE_NAMES, VECTOR_FEATURES

NEW = {BASE_POSE_MAP: (3, POSE_NAMES)}


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    root = tmp_path_factory.mktemp("src") / "data"
    write_dataset(root, 3)
    return Dataset(root)


def _poses(index):
    return np.random.default_rng(100 + index).normal(size=(T, 3)).astype(np.float32)


def test_derive_adds_columns_and_keeps_videos(source, tmp_path):
    out = derive_dataset(source, tmp_path / "relabelled",
                         {i: {BASE_POSE_MAP: _poses(i)} for i in range(3)}, NEW,
                         mavp_meta={"map": {"path": "/maps/m", "sha256": "cd"}},
                         episodes=[2, 0])
    derived = Dataset(out)
    assert derived.episode_indices == [0, 1]
    assert derived.vector_features[BASE_POSE_MAP] == (3, POSE_NAMES)
    info = json.loads((out / "meta/info.json").read_text())
    assert info["features"][BASE_POSE_MAP] == {"dtype": "float32", "shape": [3],
                                               "names": POSE_NAMES}
    for new_index, src_index in ((0, 2), (1, 0)):
        episode, original = derived.episode(new_index), source.episode(src_index)
        np.testing.assert_array_equal(episode.frames[BASE_POSE_MAP], _poses(src_index))
        for key in VECTOR_FEATURES:
            np.testing.assert_array_equal(episode.frames[key], original.frames[key])
        assert (episode.task, episode.success, episode.extra) == (
            original.task, original.success, original.extra)
        for camera in CAMERAS:
            new_file = derived.file_path(new_index, camera)
            old_file = source.file_path(src_index, camera)
            assert new_file.read_bytes() == old_file.read_bytes()
            assert new_file.stat().st_ino == old_file.stat().st_ino  # hard link, same fs
        np.testing.assert_array_equal(derived.ground_truth(new_index)["sim_qpos"],
                                      source.ground_truth(src_index)["sim_qpos"])
    stats = json.loads((out / "meta/stats.json").read_text())
    expected = np.concatenate([_poses(2), _poses(0)]).astype(np.float64)
    np.testing.assert_allclose(stats[BASE_POSE_MAP]["mean"], expected.mean(axis=0), rtol=1e-9)
    assert derived.calibration == source.calibration
    assert derived.mavp_file_path("robot.urdf").read_text() == "<robot name='mavp'/>"
    assert derived.mavp_meta("derived_from")["episodes"] == [2, 0]
    summary = dataset_info(out)
    assert summary["map"] == {"path": "/maps/m", "sha256": "cd"} and summary["episodes"] == 2


def test_derive_checks_the_new_vectors(source, tmp_path):
    with pytest.raises(InvalidEpisodeError, match="no entry for source episode 1"):
        derive_dataset(source, tmp_path / "a", {0: {BASE_POSE_MAP: _poses(0)}}, NEW,
                       episodes=[0, 1])
    bad = _poses(0)[:-1]
    with pytest.raises(InvalidEpisodeError, match=r"new_vectors\[0\]\['observation.base_pose_map'\]"
                                                  r": expected shape \(20, 3\)"):
        derive_dataset(source, tmp_path / "b", {0: {BASE_POSE_MAP: bad}}, NEW, episodes=[0])
    nan = _poses(0)
    nan[4, 2] = np.nan
    with pytest.raises(InvalidEpisodeError, match=r"frame 4, component 2 \('yaw'\)"):
        derive_dataset(source, tmp_path / "c", {0: {BASE_POSE_MAP: nan}}, NEW, episodes=[0])
