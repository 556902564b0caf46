"""Video files: exactly T frames in order, lossless where asked, configs per camera group."""

from __future__ import annotations

import multiprocessing as mp
import os

import numpy as np
import pytest
from tests.helpers.dataset import make_episode, psnr, textured_images

from mavp.data import Dataset, DatasetWriter, VideoConfig
from mavp.data.features import VECTOR_FEATURES
from mavp.data.video import HEAD_VIDEO, WRIST_VIDEO, VideoReader, encode_video

LOSSLESS = VideoConfig(codec="ffv1", pix_fmt="bgr0", crf=None, preset=None)


@pytest.mark.parametrize("t, fps", [(1, 10.0), (7, 15.0), (23, 29.97)])
def test_exactly_t_frames_in_order(tmp_path, t, fps):
    images = textured_images(t, 24, 32, seed=t)
    path = tmp_path / "v.mp4"
    encode_video(path, images, fps, LOSSLESS)
    with VideoReader(path, expected_frames=t) as reader:
        np.testing.assert_array_equal(reader.read(), images)  # lossless: exact, in order
    with VideoReader(path, expected_frames=t) as reader:
        picks = np.array([t - 1, 0, t // 2])
        np.testing.assert_array_equal(reader.read(picks, seek_gap=1), images[picks])


def test_frame_count_mismatch_is_an_error(tmp_path):
    from mavp.data import DatasetError

    path = tmp_path / "v.mp4"
    encode_video(path, textured_images(5, 24, 32, seed=0), 10.0, HEAD_VIDEO)
    with pytest.raises(DatasetError, match="holds 5 frames, the episode has 6"):
        VideoReader(path, expected_frames=6)


def test_seeking_reads_the_same_frames_as_decoding_through(tmp_path):
    images = textured_images(40, 48, 64, seed=1)
    path = tmp_path / "v.mp4"
    config = VideoConfig(gop=4)
    encode_video(path, images, 10.0, config)
    with VideoReader(path) as reader:
        full = reader.read()
    assert min(psnr(a, b) for a, b in zip(full, images, strict=True)) > 38.0
    picks = np.array([39, 1, 22, 5, 5, 30, 0])
    for gap in (0, 4, 100):  # always seek, seek past a gop, never seek
        with VideoReader(path) as reader:
            np.testing.assert_array_equal(reader.read(picks, seek_gap=gap), full[picks])


def test_video_configs_per_camera_group_are_recorded(tmp_path):
    cameras = {"head_left": (24, 32), "wrist_left": (24, 32), "wrist_right": (24, 32)}
    video = {"head": LOSSLESS, "wrist_right": VideoConfig(crf=30)}
    with DatasetWriter(tmp_path / "d", 10, cameras, VECTOR_FEATURES, video=video) as writer:
        assert writer.spec.video == {"head_left": LOSSLESS, "wrist_left": WRIST_VIDEO,
                                     "wrist_right": VideoConfig(crf=30)}
        images = {cam: textured_images(6, 24, 32, seed=k) for k, cam in enumerate(cameras)}
        frames = {k: np.zeros((6, d), np.float32) for k, (d, _) in VECTOR_FEATURES.items()}
        writer.add_episode(frames, np.arange(6) / 10, images, "t", True)
    dataset = Dataset(tmp_path / "d")
    assert dataset.video_configs == writer.spec.video
    np.testing.assert_array_equal(dataset.images(0, "head_left"), images["head_left"])
    assert dataset.info["features"]["observation.images.head_left"]["info"]["video.codec"] == "ffv1"


def _encoded_hashes(directory: str, simulator: bool) -> list[str]:
    """sha256 of each camera's clip of the dataset tests' episodes 0-6, encoded here, in a
    process that has loaded the simulator and torch (as a recording's) or not."""
    import hashlib
    from pathlib import Path

    if simulator:
        import mujoco  # noqa: F401
        import torch  # noqa: F401

    hashes = []
    for seed in range(7):
        for camera, images in make_episode(seed)["images"].items():
            path = Path(directory) / f"{os.getpid()}_{seed}_{camera}.mp4"
            encode_video(path, images, 10.0, VideoConfig())
            hashes.append(hashlib.sha256(path.read_bytes()).hexdigest())
    return hashes


def test_the_same_frames_encode_to_the_same_bytes_in_every_process(tmp_path):
    # A resumed recording writes what an uninterrupted one does only if they do; on AVX-512
    # CPUs x264's own assembly gave other bytes in about one process of five.
    context = mp.get_context("spawn")
    with context.Pool(2, maxtasksperchild=1) as pool:
        runs = pool.starmap(_encoded_hashes, [(str(tmp_path), i % 2 == 1) for i in range(8)])
    assert all(run == runs[0] for run in runs), [sum(a != b for a, b in zip(run, runs[0],
                                                                           strict=True))
                                                  for run in runs]
