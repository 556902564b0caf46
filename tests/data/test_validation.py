"""What the writer refuses, with errors that name the feature."""

from __future__ import annotations

import numpy as np
import pytest
from tests.helpers.dataset import make_episode, open_writer

from mavp.data import DatasetWriter, InvalidEpisodeError, VideoConfig
from mavp.data.layout import staged_dirs


@pytest.fixture
def writer(tmp_path):
    with open_writer(tmp_path / "data") as writer:
        yield writer


def _changed(path, value):
    episode = make_episode(0)
    target = episode
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return episode


@pytest.mark.parametrize("path, value, message", [
    (("frames", "observation.state"), np.zeros((20, 17)),
     r"observation.state: expected shape \(20, 18\)"),
    (("frames", "action"), np.zeros((19, 21)), r"action: expected shape \(20, 21\)"),
    (("frames", "observation.odom_pose"), np.array([["a"] * 3] * 20),
     "observation.odom_pose: expected numbers"),
    (("timestamps",), np.arange(20)[::-1] / 10.0, "timestamps: must increase strictly"),
    (("timestamps",), np.zeros((20, 1)), r"timestamps: expected shape \(T,\)"),
    (("images", "head_left"), np.zeros((20, 48, 64, 3), np.float32),
     "observation.images.head_left: images must be a uint8"),
    (("images", "wrist_right"), np.zeros((20, 24, 32), np.uint8),
     r"observation.images.wrist_right: expected shape \(20, 24, 32, 3\)"),
    (("ground_truth", "sim_qpos"), np.zeros((21, 25)),
     r"ground_truth\['sim_qpos'\]: expected shape \(20, ...\)"),
    (("task",), "", "task must be a non-empty string"),
    (("success",), "yes", "success must be a bool"),
    (("extra",), {"seed": object()}, "extra: must be a JSON-serialisable dict"),
    (("extra",), {"mean": np.float32("nan")}, "extra: must be a JSON-serialisable dict"),
])
def test_shape_dtype_and_length_errors_name_the_feature(writer, path, value, message):
    with pytest.raises(InvalidEpisodeError, match=message):
        writer.add_episode(**_changed(path, value))
    assert writer.num_episodes == 0 and not staged_dirs(writer.root)


def test_non_finite_values_are_located(writer):
    episode = make_episode(0)
    episode["frames"]["observation.state"][3, 15] = np.nan
    with pytest.raises(InvalidEpisodeError,
                       match=r"observation.state: non-finite value nan at frame 3, "
                             r"component 15 \('right_gripper'\)"):
        writer.add_episode(**episode)
    episode = make_episode(0)
    episode["ground_truth"]["base_pose_world"][0, 0] = np.inf
    with pytest.raises(InvalidEpisodeError, match=r"ground_truth\['base_pose_world'\]: non-finite"):
        writer.add_episode(**episode)
    episode = make_episode(0)
    episode["frames"]["action"] = np.full((20, 21), 1e39)  # overflows float32
    with pytest.raises(InvalidEpisodeError,
                       match=r"action: non-finite value inf at frame 0, component 0 \('base_vx'\)"):
        writer.add_episode(**episode)


def test_missing_and_unknown_features(writer):
    episode = make_episode(0)
    episode["frames"]["observation.extra"] = episode["frames"].pop("action")
    missing = r"frames: missing \['action'\], unknown \['observation.extra'\]"
    with pytest.raises(InvalidEpisodeError, match=missing):
        writer.add_episode(**episode)
    episode = make_episode(0)
    del episode["images"]["wrist_left"]
    with pytest.raises(InvalidEpisodeError, match=r"images: missing \['wrist_left'\]"):
        writer.add_episode(**episode)


def test_video_configs_fail_early():
    with pytest.raises(ValueError, match="codec 'mjpeg'"):
        VideoConfig(codec="mjpeg")
    with pytest.raises(ValueError, match="pix_fmt 'rgb24' is not supported by libx264"):
        VideoConfig(pix_fmt="rgb24")
    with pytest.raises(ValueError, match="lossless and takes no crf"):
        VideoConfig(codec="ffv1", pix_fmt="bgr0", preset=None)
    with pytest.raises(ValueError, match=r"crf for libx264 must be an int in \[0, 51\]"):
        VideoConfig(crf=60)
    with pytest.raises(ValueError, match="gop"):
        VideoConfig(gop=0)


def test_writer_arguments_fail_early(tmp_path):
    from mavp.data.features import VECTOR_FEATURES

    with pytest.raises(ValueError, match="needs an even height and width"):
        DatasetWriter(tmp_path / "a", 10, {"head_left": (47, 64)}, VECTOR_FEATURES,
                      video=VideoConfig(pix_fmt="yuv420p"))
    with pytest.raises(ValueError, match="not a camera"):
        DatasetWriter(tmp_path / "b", 10, {"head_left": (48, 64)}, VECTOR_FEATURES,
                      video={"torso": VideoConfig()})
    with pytest.raises(ValueError, match="reserved"):
        DatasetWriter(tmp_path / "c", 10, {"head_left": (48, 64)}, {"index": (1, ["i"])})
    with pytest.raises(ValueError, match="fps"):
        DatasetWriter(tmp_path / "d", 0, {"head_left": (48, 64)}, VECTOR_FEATURES)


def test_extra_takes_numpy_values(writer):
    episode = make_episode(0)
    episode["extra"] = {"seed": np.int64(3), "steps_done": np.array([1, 0, 1], np.uint8)}
    writer.add_episode(**episode)
    from mavp.data import Dataset

    assert Dataset(writer.root).episode(0).extra == {"seed": 3, "steps_done": [1, 0, 1]}
