"""Truncated or corrupt files raise DatasetError naming the file, with no raw traceback."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from tests.helpers.dataset import write_dataset

from mavp.data import Dataset, DatasetError, dataset_info
from mavp.data.layout import read_parquet
from mavp.data.video import VideoReader


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    root = tmp_path_factory.mktemp("template") / "data"
    write_dataset(root, 3)
    return root


@pytest.fixture
def root(template, tmp_path):
    """A fresh copy of a 3-episode dataset, for one test to damage."""
    return Path(shutil.copytree(template, tmp_path / "data"))


def _truncate(path, keep=0.5):
    size = path.stat().st_size
    with open(path, "r+b") as f:
        f.truncate(int(size * keep))


def _raises_naming(path, call):
    with pytest.raises(DatasetError) as err:
        call()
    assert str(path) in str(err.value)
    error = err.value
    assert error.__cause__ is None and (error.__context__ is None or error.__suppress_context__)
    return error


def test_truncated_parquet(root):
    path = Dataset(root).file_path(1, "data")
    _truncate(path)
    dataset = Dataset(root)
    assert dataset.episode_indices == [0, 2]
    _raises_naming(path, lambda: dataset.episode(1))
    _raises_naming(path, lambda: read_parquet(path))  # the parquet reader itself
    info = dataset_info(root)
    assert info["episodes"] == 2
    assert info["incomplete"][0]["episode"] == 1 and str(path) in info["incomplete"][0]["reason"]


def test_truncated_mp4(root):
    path = Dataset(root).file_path(2, "head_right")
    _truncate(path)
    dataset = Dataset(root)
    _raises_naming(path, lambda: dataset.images(2, "head_right"))
    _raises_naming(path, lambda: list(dataset.iter_images(2, "head_right")))
    _raises_naming(path, lambda: VideoReader(path).read())  # the video reader itself
    assert dataset.images(2, "head_left").shape[0] == 20
    assert [item["episode"] for item in dataset_info(root)["incomplete"]] == [2]


def test_missing_video(root):
    path = Dataset(root).file_path(0, "wrist_left")
    os.unlink(path)
    _raises_naming(path, lambda: Dataset(root).images(0, "wrist_left"))


def test_garbage_mp4_of_the_recorded_size(root):
    path = Dataset(root).file_path(0, "head_left")
    path.write_bytes(os.urandom(path.stat().st_size))
    dataset = Dataset(root)
    assert dataset.episode_indices == [1, 2]  # sizes match: found by its checksum at open
    assert "checksum mismatch" in dataset.unreadable[0]
    _raises_naming(path, lambda: dataset.images(0, "head_left"))
    assert dataset_info(root)["episodes"] == 2


@pytest.mark.parametrize("content", ['{"codebase_version": "v3.0", "fps"', "", "[1, 2]",
                                     '{"codebase_version": "v3.0"}'])
def test_corrupt_info_json(root, content):
    path = root / "meta" / "info.json"
    path.write_text(content)
    _raises_naming(path, lambda: Dataset(root))
    _raises_naming(path, lambda: dataset_info(root))


def test_corrupt_episodes_table_and_mavp_json(root):
    (root / "meta/mavp/calibration.json").write_text("{not json")
    _raises_naming(root / "meta/mavp/calibration.json", lambda: Dataset(root).calibration)
    episodes = root / "meta/episodes/chunk-000/file-000.parquet"
    _truncate(episodes)
    _raises_naming(episodes, lambda: Dataset(root))
