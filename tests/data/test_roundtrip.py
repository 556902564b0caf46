"""Write a small dataset, read it back: vectors exact, images close, meta in LeRobot v3 form."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from tests.helpers.dataset import CALIBRATION, CAMERAS, FPS, T, psnr, write_dataset

from mavp.data import Dataset, compute_stats, merge_stats
from mavp.data.features import VECTOR_FEATURES

# The head default (libx264 yuv444p crf 15) gives 42 dB on this pattern at 64x48 and the
# wrist default (crf 18) 38 dB at 32x24 (benchmarks/bench_dataset.py: ~38 dB on heavily
# textured 320x240 frames). A slip to yuv420p chroma (36 dB here, 27 dB in the benchmark)
# or a colour-conversion bug falls below these thresholds.
HEAD_MIN_PSNR_DB = 38.0
WRIST_MIN_PSNR_DB = 35.0


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "data"
    episodes = write_dataset(root, 3)
    return root, episodes


def test_vectors_round_trip_exactly(written):
    root, episodes = written
    dataset = Dataset(root)
    assert dataset.episode_indices == [0, 1, 2]
    for index, given in enumerate(episodes):
        episode = dataset.episode(index)
        assert (episode.index, episode.length, episode.fps) == (index, T, FPS)
        assert episode.task == given["task"] and episode.success == given["success"]
        assert episode.extra == {"seed": index}
        assert set(episode.frames) == {*VECTOR_FEATURES, "timestamp"}
        for key in VECTOR_FEATURES:
            assert episode.frames[key].dtype == np.float32
            np.testing.assert_array_equal(episode.frames[key], given["frames"][key])
        assert episode.frames["timestamp"].dtype == np.float64
        # stored as float32, as LeRobot stores it
        np.testing.assert_array_equal(episode.frames["timestamp"],
                                      given["timestamps"].astype(np.float32))


def test_images_round_trip_within_psnr(written):
    root, episodes = written
    dataset = Dataset(root)
    for index, given in enumerate(episodes):
        for camera, (height, width) in CAMERAS.items():
            images = dataset.images(index, camera)
            assert images.shape == (T, height, width, 3) and images.dtype == np.uint8
            threshold = HEAD_MIN_PSNR_DB if camera.startswith("head") else WRIST_MIN_PSNR_DB
            worst = min(psnr(a, b) for a, b in zip(images, given["images"][camera], strict=True))
            assert worst > threshold, (index, camera, worst)


def test_image_subsets_resizing_and_iteration_agree_with_full_decode(written):
    root, _ = written
    dataset = Dataset(root)
    full = dataset.images(1, "head_left")
    picks = np.array([17, 3, 3, 0, 19, 11])
    np.testing.assert_array_equal(dataset.images(1, "head_left", frames=picks), full[picks])
    assert dataset.images(1, "head_left", frames=np.array([], int)).shape == (0, 48, 64, 3)
    np.testing.assert_array_equal(np.stack(list(dataset.iter_images(1, "head_left"))), full)
    small = dataset.images(1, "head_left", size=(32, 24))
    assert small.shape == (T, 24, 32, 3)
    assert dataset.images(1, "head_left", size=(32, 24), frames=np.array([2])).shape == (
        1, 24, 32, 3)
    with pytest.raises(ValueError, match="frame indices"):
        dataset.images(1, "head_left", frames=np.array([T]))


def test_ground_truth_keeps_dtype_and_shape(written):
    root, episodes = written
    ground_truth = Dataset(root).ground_truth(2)
    for key, values in episodes[2]["ground_truth"].items():
        assert ground_truth[key].dtype == values.dtype
        np.testing.assert_array_equal(ground_truth[key], values)


def test_mavp_meta_and_files(written):
    root, _ = written
    dataset = Dataset(root)
    assert dataset.calibration == CALIBRATION
    assert dataset.mavp_meta("sim") == {"task": "test"}
    assert dataset.mavp_meta("map") is None
    assert dataset.mavp_file_path("robot.urdf").read_text() == "<robot name='mavp'/>"
    assert dataset.mavp_file_path("missing.urdf") is None
    assert dataset.camera_shapes == CAMERAS and dataset.cameras == list(CAMERAS)
    assert dataset.tasks == ["drawer_packing", "bag_packing"]


def test_layout_is_lerobot_v3(written):
    root, episodes = written
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 3 * T, 2)
    assert info["chunks_size"] == 1000 and info["splits"] == {"train": "0:3"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == (
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4")
    head = info["features"]["observation.images.head_left"]
    assert head["dtype"] == "video" and head["shape"] == [48, 64, 3]
    assert head["info"]["video.codec"] == "h264" and head["info"]["video.pix_fmt"] == "yuv444p"
    assert head["info"]["video.fps"] == FPS
    assert info["features"]["observation.state"]["shape"] == [18]
    for index in range(3):
        video = info["video_path"].format(video_key="observation.images.wrist_right",
                                          chunk_index=0, file_index=index)
        assert (root / video).is_file()
    data = pq.read_table(root / info["data_path"].format(chunk_index=0, file_index=2))
    assert data.column("episode_index").to_pylist() == [2] * T
    assert data.column("index").to_pylist() == list(range(2 * T, 3 * T))
    assert data.column("frame_index").to_pylist() == list(range(T))
    assert data.column("task_index").to_pylist() == [0] * T
    state_type = data.schema.field("observation.state").type
    assert pa.types.is_fixed_size_list(state_type) and state_type.list_size == 18
    assert state_type.value_type == pa.float32()

    table = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [row["episode_index"] for row in table] == [0, 1, 2]
    row = table[1]
    assert row["tasks"] == ["bag_packing"] and row["length"] == T and row["success"] is False
    assert (row["data/chunk_index"], row["data/file_index"]) == (0, 1)
    assert (row["dataset_from_index"], row["dataset_to_index"]) == (T, 2 * T)
    assert row["videos/observation.images.head_left/to_timestamp"] == pytest.approx(T / FPS)
    tasks = pq.read_table(root / "meta/tasks.parquet").to_pylist()
    assert tasks == [{"task_index": 0, "task": "drawer_packing"},
                     {"task_index": 1, "task": "bag_packing"}]


def test_stats_match_all_frames(written):
    root, episodes = written
    stats = json.loads((root / "meta/stats.json").read_text())
    for key in VECTOR_FEATURES:
        values = np.concatenate([e["frames"][key] for e in episodes]).astype(np.float64)
        np.testing.assert_allclose(stats[key]["mean"], values.mean(axis=0), rtol=1e-9)
        np.testing.assert_allclose(stats[key]["std"], values.std(axis=0), rtol=1e-9)
        np.testing.assert_array_equal(stats[key]["min"], values.min(axis=0))
        np.testing.assert_array_equal(stats[key]["max"], values.max(axis=0))
        assert stats[key]["count"] == [3 * T]


def test_merge_stats_equals_stats_of_concatenation():
    rng = np.random.default_rng(0)
    parts = [rng.normal(loc=k, size=(n, 4)) for k, n in enumerate((1, 7, 30))]
    merged = merge_stats(compute_stats({"x": p}) for p in parts)["x"]
    whole = compute_stats({"x": np.concatenate(parts)})["x"]
    for name in ("mean", "std", "min", "max", "count"):
        np.testing.assert_allclose(merged[name], whole[name], rtol=1e-12)
