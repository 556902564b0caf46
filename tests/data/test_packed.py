"""Episodes packed several to a file (LeRobot v3's layout): written, read back, reported
healthy, resumed byte for byte after a kill mid-commit; and what every finished dataset holds
now: the `action` feature's names, LeRobot's stats, float32 timestamps, no staging files."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from tests.helpers.dataset import CAMERAS, FPS, T, make_episode, open_writer, psnr
from tests.helpers.safety import one_line_error, run_mavp

from mavp.data import (
    Dataset,
    DatasetError,
    Packing,
    dataset_info,
    derive_dataset,
    format_dataset_info,
    stage_episode,
)
from mavp.data import features as F
from mavp.data.stats import QUANTILE_NAMES, image_stats, sample_indices

# Small limits so that a few 20-frame episodes fill a file: data files hold 3 or so, videos
# a few (the head videos, bigger, fewer).
PACKING = Packing(data_files_size_in_mb=0.015, video_files_size_in_mb=0.015)
N = 7


def _write(root: Path, n: int = N, packing: Packing | None = PACKING) -> list[dict]:
    episodes = [make_episode(seed) for seed in range(n)]
    with open_writer(root, packing=packing) as writer:
        for episode in episodes:
            writer.add_episode(**episode)
    return episodes


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    root = tmp_path_factory.mktemp("packed") / "data"
    return root, _write(root)


def _files(root: Path, top: str) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in (root / top).rglob("*") if p.is_file())


def test_packed_files_hold_several_episodes(packed):
    root, episodes = packed
    rows = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    data_files = {(r["data/chunk_index"], r["data/file_index"]) for r in rows}
    head = "videos/observation.images.head_left"
    head_files = {(r[f"{head}/chunk_index"], r[f"{head}/file_index"]) for r in rows}
    assert 1 < len(data_files) < N and 1 < len(head_files) < N  # packed, and more than one file
    assert len(_files(root, "data")) == len(data_files)
    start = 0
    for prev, row in zip([None, *rows], rows, strict=False):
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (start, start + T)
        start += T
        same = prev is not None and (prev[f"{head}/file_index"] == row[f"{head}/file_index"])
        expected = prev[f"{head}/to_timestamp"] if same else 0.0
        assert row[f"{head}/from_timestamp"] == pytest.approx(expected)
        assert row[f"{head}/to_timestamp"] == pytest.approx(expected + T / FPS)
    info = json.loads((root / "meta/info.json").read_text())
    assert info["data_files_size_in_mb"] == 0.015 and info["video_files_size_in_mb"] == 0.015


def test_packed_episodes_read_back(packed):
    root, episodes = packed
    dataset = Dataset(root)
    assert dataset.episode_indices == list(range(N)) and dataset.unreadable == {}
    assert dataset.packing == PACKING
    for index, given in enumerate(episodes):
        episode = dataset.episode(index)
        for key in F.VECTOR_FEATURES:
            np.testing.assert_array_equal(episode.frames[key], given["frames"][key])
        for camera in CAMERAS:
            images = dataset.images(index, camera)
            assert images.shape == given["images"][camera].shape
            assert psnr(images, given["images"][camera]) > 30
            np.testing.assert_array_equal(dataset.images(index, camera, frames=np.array([T - 1, 3])),
                                          images[[T - 1, 3]])
            np.testing.assert_array_equal(np.stack(list(dataset.iter_images(index, camera))),
                                          images)
        np.testing.assert_array_equal(dataset.ground_truth(index)["sim_qpos"],
                                      given["ground_truth"]["sim_qpos"])


def test_packed_dataset_info_is_healthy(packed):
    root, _ = packed
    info = dataset_info(root)
    assert info["episodes"] == N and info["frames"] == N * T and info["incomplete"] == []


def test_a_packed_data_file_truncated_is_named(packed, tmp_path):
    root = Path(shutil.copytree(packed[0], tmp_path / "data"))
    path = root / "data/chunk-000/file-000.parquet"
    path.write_bytes(path.read_bytes()[:200])
    dataset = Dataset(root)
    assert dataset.episode_indices and 0 not in dataset.episode_indices
    assert str(path) in dataset.unreadable[0] and "truncated" in dataset.unreadable[0]


def test_derive_from_a_packed_dataset_keeps_images_and_packing(packed, tmp_path):
    root, episodes = packed
    source = Dataset(root)
    pose = {i: {F.BASE_POSE_MAP: np.full((T, 3), i, np.float32)} for i in source.episode_indices}
    out = derive_dataset(source, tmp_path / "derived", pose, {F.BASE_POSE_MAP: (3, F.POSE_NAMES)},
                         episodes=[4, 1])
    derived = Dataset(out)
    assert derived.packing == PACKING and derived.episode_indices == [0, 1]
    for new, old in ((0, 4), (1, 1)):
        for camera in CAMERAS:
            np.testing.assert_array_equal(derived.images(new, camera), source.images(old, camera))
        np.testing.assert_array_equal(derived.episode(new).frames[F.BASE_POSE_MAP], np.full((T, 3), old))
    assert derived.episode_stats(0)["observation.images.head_left"] == \
        source.episode_stats(4)["observation.images.head_left"]


def _die_mid_commit(root: str, committed: int) -> None:
    """Run in a spawned process: commit `committed` packed episodes, then put the next one's
    files into place (the shared files grown) and die before its row is written."""
    import signal

    writer = open_writer(Path(root), append=True, packing=PACKING)
    for seed in range(committed):
        writer.add_episode(**make_episode(seed))
    staged = stage_episode(writer.staging_dir, **make_episode(committed))
    assert staged.task in writer._tasks  # commit's first step, tasks.parquet, has nothing to do
    writer._place_files(staged, committed)
    os.kill(os.getpid(), signal.SIGKILL)


def test_killed_mid_commit_then_resumed_is_byte_identical(packed, tmp_path):
    root = tmp_path / "data"
    process = mp.get_context("spawn").Process(target=_die_mid_commit, args=(str(root), 4))
    process.start()
    process.join(timeout=120)
    assert process.exitcode == -9
    # Before resuming: the committed episodes read, the unfinished one is reported.
    dataset = Dataset(root)
    assert dataset.episode_indices == [0, 1, 2, 3] and dataset.grown_files
    _, _, problems = dataset.verify()   # every file hashed now: a grown one has its new sha256
    assert problems == {0: None, 1: None, 2: None, 3: None}
    assert dataset.episode(3).length == T and dataset.images(3, "head_left").shape[0] == T
    info = dataset_info(root)
    assert info["episodes"] == 4
    assert info["incomplete"] == [{"episode": 4, "reason": "recording interrupted"}]
    with open_writer(root, append=True) as writer:
        assert writer.packing == PACKING  # the dataset's own
        assert not Dataset(root).grown_files
        for seed in range(4, N):
            writer.add_episode(**make_episode(seed))
    reference = packed[0]
    for top in ("data", "videos", "meta"):
        names = _files(reference, top)
        assert _files(root, top) == names
        for name in names:
            assert (root / name).read_bytes() == (reference / name).read_bytes(), name
    assert not (root / ".staging").exists()


def test_append_with_other_packing_is_refused(packed, tmp_path):
    root = Path(shutil.copytree(packed[0], tmp_path / "data"))
    with pytest.raises(DatasetError, match="packing differs"):
        open_writer(root, append=True, packing=Packing())


# --- what every dataset holds ---------------------------------------------------------------

@pytest.fixture(scope="module")
def unpacked(tmp_path_factory):
    root = tmp_path_factory.mktemp("unpacked") / "data"
    return root, _write(root, 3, packing=None)


def test_action_feature_has_names_and_parts(unpacked):
    root, episodes = unpacked
    info = json.loads((root / "meta/info.json").read_text())
    assert info["features"]["action"] == {"dtype": "float32", "shape": [21],
                                          "names": F.ACTION_NAMES}
    assert F.ACTION_NAMES[:3] == ["base_vx", "base_vy", "base_wz"]
    assert F.ACTION_NAMES[-2:] == ["torso_lift", "torso_yaw"]
    assert info["features"]["observation.state"]["names"] == F.STATE_NAMES
    assert not any(key.startswith("action.") for key in info["features"])
    action = Dataset(root).episode(0).frames[F.ACTION]
    np.testing.assert_array_equal(F.action_part({F.ACTION: action}, F.ARM), action[:, 3:17])
    parts = {key: F.action_part({F.ACTION: action}, key) for key in F.ACTION_PARTS}
    np.testing.assert_array_equal(F.join_action(parts), action)


def test_info_json_has_only_lerobot_fields_and_float32_timestamps(unpacked):
    root, _ = unpacked
    info = json.loads((root / "meta/info.json").read_text())
    # LeRobot's DatasetInfo fields (lerobot/datasets/utils.py): anything else makes it warn.
    known = {"codebase_version", "fps", "features", "total_episodes", "total_frames",
             "total_tasks", "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb",
             "data_path", "video_path", "robot_type", "splits", "tools"}
    assert set(info) <= known
    assert info["features"]["timestamp"]["dtype"] == "float32"
    fmt = json.loads((root / "meta/mavp/format.json").read_text())
    assert fmt["format_version"] == 2 and fmt["data_files_size_in_mb"] is None
    data = pq.read_table(root / "data/chunk-000/file-000.parquet")
    assert data.schema.field("timestamp").type == pa.float32()


def test_stats_are_lerobots_and_match_numpy(unpacked):
    root, episodes = unpacked
    stats = json.loads((root / "meta/stats.json").read_text())
    keys = {*F.VECTOR_FEATURES, *(F.image_key(c) for c in CAMERAS),
            "timestamp", "frame_index", "episode_index", "index", "task_index"}
    assert set(stats) == keys
    for key in keys:
        assert set(stats[key]) == {"min", "max", "mean", "std", "count", *QUANTILE_NAMES}
    for key in F.VECTOR_FEATURES:
        values = np.concatenate([e["frames"][key] for e in episodes]).astype(np.float64)
        np.testing.assert_allclose(stats[key]["mean"], values.mean(axis=0), rtol=1e-9)
        np.testing.assert_allclose(stats[key]["std"], values.std(axis=0), rtol=1e-9)
        np.testing.assert_array_equal(stats[key]["min"], values.min(axis=0))
        np.testing.assert_array_equal(stats[key]["max"], values.max(axis=0))
        assert stats[key]["count"] == [len(values)]
        # Each episode's quantile is LeRobot's histogram estimate: within a bin of the order
        # statistics around q * N; the dataset's is their envelope.
        dataset = Dataset(root)
        for q, name in zip((0.01, 0.10, 0.50, 0.90, 0.99), QUANTILE_NAMES, strict=True):
            per_episode = []
            for index, e in enumerate(episodes):
                x = np.sort(e["frames"][key].astype(np.float64), axis=0)
                width = (x[-1] - x[0]) / 5000 + 1e-9
                k = q * len(x)
                low = x[max(int(np.ceil(k)) - 1, 0)] - width
                high = x[min(int(np.ceil(k)), len(x) - 1)] + width
                value = np.array(dataset.episode_stats(index)[key][name])
                assert ((low <= value) & (value <= high)).all(), (key, name)
                per_episode.append(value)
            envelope = np.min(per_episode, 0) if q <= 0.5 else np.max(per_episode, 0)
            np.testing.assert_array_equal(stats[key][name], envelope)
    np.testing.assert_array_equal(stats["index"]["min"], [0])
    np.testing.assert_array_equal(stats["index"]["max"], [3 * T - 1])
    np.testing.assert_array_equal(stats["frame_index"]["max"], [T - 1])
    assert stats["timestamp"]["max"] == [pytest.approx((T - 1) / FPS)]
    # Images: per channel in [0, 1], shape (3, 1, 1), over LeRobot's sampled frames.
    key = F.image_key("head_left")
    assert np.array(stats[key]["mean"]).shape == (3, 1, 1)
    pixels = np.concatenate([e["images"]["head_left"][sample_indices(T)].reshape(-1, 3)
                             for e in episodes]).astype(np.float64) / 255
    np.testing.assert_allclose(np.array(stats[key]["mean"]).ravel(), pixels.mean(axis=0), rtol=1e-9)
    np.testing.assert_allclose(np.array(stats[key]["std"]).ravel(), pixels.std(axis=0), rtol=1e-9)
    np.testing.assert_array_equal(np.array(stats[key]["max"]).ravel(), pixels.max(axis=0))
    assert stats[key]["count"] == [3 * len(sample_indices(T))]


def test_image_stats_downsample_as_lerobot_does():
    images = np.zeros((5, 320, 640, 3), np.uint8)
    images[:, ::4, ::4] = 255  # every 4th pixel: LeRobot's step of 4 (640 / 150) sees only them
    stats = image_stats(images)
    assert np.array(stats["min"]).ravel().tolist() == [1.0, 1.0, 1.0]
    assert stats["count"] == [5]


def test_a_finished_recording_leaves_no_staging_files(unpacked, tmp_path):
    root, _ = unpacked
    assert not (root / ".staging").exists()
    other = tmp_path / "other"
    with open_writer(other) as writer:
        writer.add_episode(**make_episode(0))
        assert (other / ".staging" / "writer.lock").exists()
    assert sorted(p.name for p in other.iterdir()) == ["data", "meta", "videos"]
    with open_writer(other, append=True) as writer:  # and it opens again
        assert writer.num_episodes == 1


def test_format_1_datasets_read_with_one_action(unpacked, tmp_path):
    """A dataset as mavp wrote it before format 2: split action columns, a "mavp" section
    in info.json, float64 timestamps, no format.json and no checksums.json (it reads with
    the size check only)."""
    root = Path(shutil.copytree(unpacked[0], tmp_path / "old"))
    info = json.loads((root / "meta/info.json").read_text())
    features = info["features"]
    del features["action"]
    for key, names in F.ACTION_PART_NAMES.items():
        features[key] = {"dtype": "float32", "shape": [len(names)], "names": names}
    features["timestamp"]["dtype"] = "float64"
    info["mavp"] = {"format_version": 1, "one_episode_per_file": True}
    (root / "meta/info.json").write_text(json.dumps(info))
    (root / "meta/mavp/format.json").unlink()
    (root / "meta/mavp/checksums.json").unlink()
    given = {}
    for path in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(path)
        action = np.array(table.column("action").to_pylist(), np.float32)
        given[int(table.column("episode_index")[0].as_py())] = action
        table = table.drop(["action"])
        for key, part in F.ACTION_PARTS.items():
            table = table.append_column(key, pa.FixedSizeListArray.from_arrays(
                pa.array(action[:, part].ravel()), part.stop - part.start))
        table = table.set_column(table.schema.get_field_index("timestamp"), "timestamp",
                                 table.column("timestamp").cast(pa.float64()))
        pq.write_table(table, path)
    rows = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")
    rows = rows.drop([c for c in rows.column_names if c.endswith("size_bytes")])
    pq.write_table(rows, root / "meta/episodes/chunk-000/file-000.parquet")
    dataset = Dataset(root)
    assert dataset.format_version == 1 and dataset.episode_indices == [0, 1, 2]
    assert dataset.vector_features[F.ACTION] == (21, F.ACTION_NAMES)
    assert not any(key.startswith("action.") for key in dataset.vector_features)
    np.testing.assert_array_equal(dataset.episode(1).frames[F.ACTION], given[1])
    with pytest.raises(DatasetError, match="format 1.*record into a new folder"):
        open_writer(root, append=True)


def test_a_newer_format_is_one_clear_error(unpacked, tmp_path):
    root = Path(shutil.copytree(unpacked[0], tmp_path / "new"))
    (root / "meta/mavp/format.json").write_text(json.dumps({"format_version": 99}))
    with pytest.raises(DatasetError, match="format 99.*update mavp"):
        Dataset(root)


def _as_lerobot(source: Path, root: Path) -> Path:
    """A copy of `source` as LeRobot's writer would leave it: no meta/mavp/ and none of
    mavp's columns in the episodes table."""
    root = Path(shutil.copytree(source, root))
    shutil.rmtree(root / "meta/mavp")
    path = root / "meta/episodes/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    table = table.drop([c for c in table.column_names
                        if c.startswith("mavp/") or c.endswith("size_bytes") or c == "success"])
    pq.write_table(table, path)
    return root


def test_a_lerobot_written_packed_dataset_reads_healthy(packed, tmp_path):
    """What LeRobot's writer or `aggregate_datasets` leaves: several episodes per file, no
    meta/mavp/, none of mavp's columns in the episodes table."""
    root = _as_lerobot(packed[0], tmp_path / "lerobot")
    dataset = Dataset(root)
    assert dataset.format_version is None and dataset.episode_indices == list(range(N))
    assert not dataset.checksummed   # another tool's: no checksums, read with the size check
    info = dataset_info(root)
    assert info["episodes"] == N and info["incomplete"] == [] and info["has_ground_truth"] is False
    assert info["checksums"] is False
    assert "--stamp" in format_dataset_info(info)
    source = Dataset(packed[0])
    for index in (0, 3, N - 1):
        np.testing.assert_array_equal(dataset.images(index, "wrist_left"),
                                      source.images(index, "wrist_left"))
        np.testing.assert_array_equal(dataset.episode(index).frames[F.ACTION],
                                      source.episode(index).frames[F.ACTION])


def test_shared_files_match_their_checksums_before_and_after_every_rename(tmp_path, monkeypatch):
    """A shared file is replaced at each commit that appends to it: a reader that opens the
    dataset just before or just after any such rename finds every committed episode
    matching its checksums, and the finished dataset's checksums are those of its files."""
    from mavp.data.checksums import DatasetChecksums
    from mavp.integrity import sha256_file

    root = tmp_path / "data"
    real_replace, seen = os.replace, []

    def replace(src, dst, *args, **kwargs):
        rel = Path(dst).relative_to(root).as_posix() if root in Path(dst).parents else ""
        shared = rel.startswith(("data/", "videos/")) and Path(dst).exists()
        if shared:
            seen.append((rel, "before", Dataset(root).unreadable))
        real_replace(src, dst, *args, **kwargs)
        if shared:
            seen.append((rel, "after", Dataset(root).unreadable))

    monkeypatch.setattr(os, "replace", replace)
    _write(root, n=5)
    monkeypatch.setattr(os, "replace", real_replace)
    assert any(rel.startswith("videos/") for rel, _, _ in seen)
    assert any(rel.startswith("data/") for rel, _, _ in seen)
    assert all(unreadable == {} for _, _, unreadable in seen), seen
    sums = DatasetChecksums.load(root)
    files = _files(root, "data") + _files(root, "videos") + _files(root, "meta/mavp/ground_truth")
    assert sums.pending == {} and set(sums.files) == set(files)
    assert all(sums.files[rel] == sha256_file(root / rel) for rel in files)


def test_a_flipped_shared_video_makes_each_episode_in_it_unreadable(packed, tmp_path):
    root = Path(shutil.copytree(packed[0], tmp_path / "flipped"))
    source = Dataset(root)
    path = source.file_path(0, "wrist_left")
    sharing = [i for i in source.episode_indices if source.file_path(i, "wrist_left") == path]
    assert len(sharing) > 1
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    unreadable = Dataset(root).unreadable
    assert sorted(unreadable) == sharing
    assert all(f"{path}: checksum mismatch" in why for why in unreadable.values())


def test_a_foreign_dataset_is_stamped_on_request_then_checked(packed, tmp_path, monkeypatch,
                                                            capsys):
    root = _as_lerobot(packed[0], tmp_path / "lerobot")
    code, _, err = run_mavp(monkeypatch, capsys, "dataset", "verify", root)
    one_line_error(code, err, "checksums.json", "--stamp")
    code, out, err = run_mavp(monkeypatch, capsys, "dataset", "verify", root, "--stamp")
    assert code == 0, err
    assert "checksums recorded" in out and out.count(": ok (") == N and "meta/: ok" in out
    dataset = Dataset(root)
    assert dataset.checksummed and dataset.episode_indices == list(range(N))
    path = dataset.file_path(N - 1, "data")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF          # same size: only the checksum can tell
    path.write_bytes(bytes(data))
    assert f"{path}: checksum mismatch" in Dataset(root).unreadable.get(N - 1, "")


def _as_lerobot_aggregated(source: Path, root: Path) -> Path:
    """A copy of `source` (one episode per file) as LeRobot's `aggregate_datasets` leaves it:
    every episode's data in one parquet file and every camera's frames in one video (packets
    remuxed), the episodes table's chunk/file indices and from/to timestamps updated, the
    other columns kept as they were, mavp's `*/size_bytes` included (they now describe files
    that are gone), and no meta/mavp/ (aggregate_datasets copies only LeRobot's meta files)."""
    from mavp.data.video import concat_videos

    root = Path(shutil.copytree(source, root))
    shutil.rmtree(root / "meta/mavp")
    path = root / "meta/episodes/chunk-000/file-000.parquet"
    rows = pq.read_table(path).to_pylist()
    data = [root / f"data/chunk-000/file-{r['data/file_index']:03d}.parquet" for r in rows]
    merged = pa.concat_tables([pq.read_table(p) for p in data])
    # LeRobot writes vectors as variable-size lists (list<float>), mavp as fixed-size ones.
    merged = merged.cast(pa.schema([pa.field(f.name, pa.list_(f.type.value_type))
                                    if pa.types.is_fixed_size_list(f.type) else f for f in merged.schema]))
    for p in data:
        p.unlink()
    pq.write_table(merged, root / "data/chunk-000/file-000.parquet")
    for camera in CAMERAS:
        prefix = f"videos/{F.image_key(camera)}"
        parts = [root / prefix / f"chunk-000/file-{r[f'{prefix}/file_index']:03d}.mp4" for r in rows]
        out = root / prefix / "chunk-000/aggregated.mp4"
        concat_videos([(p, None) for p in parts], out)
        for p in parts:
            p.unlink()
        out.rename(root / prefix / "chunk-000/file-000.mp4")
        start = 0.0
        for r in rows:
            r[f"{prefix}/chunk_index"], r[f"{prefix}/file_index"] = 0, 0
            r[f"{prefix}/from_timestamp"], r[f"{prefix}/to_timestamp"] = start, start + r["length"] / FPS
            start += r["length"] / FPS
    for r in rows:
        r["data/chunk_index"], r["data/file_index"] = 0, 0
    pq.write_table(pa.Table.from_pylist(rows, schema=pq.read_schema(path)), path)
    return root


@pytest.fixture
def aggregated(unpacked, tmp_path):
    return _as_lerobot_aggregated(unpacked[0], tmp_path / "aggregated")


def test_a_lerobot_aggregated_mavp_dataset_reads_healthy(unpacked, aggregated):
    """mavp's size columns survive LeRobot's aggregation but no longer match the files: a
    dataset without meta/mavp/ is another tool's, read with the structure checks of its files
    (parquet footer, MP4 boxes, rows and frames per episode), and `mavp dataset info` says so."""
    rows = pq.read_table(aggregated / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    size = (aggregated / "data/chunk-000/file-000.parquet").stat().st_size
    assert rows[0]["data/size_bytes"] not in (None, size)   # stale, as LeRobot leaves them
    dataset = Dataset(aggregated)
    assert dataset.format_version is None and dataset.unreadable == {}
    assert dataset.episode_indices == [0, 1, 2] and dataset.file_check == "structure"
    info = dataset_info(aggregated)
    assert info["episodes"] == 3 and info["incomplete"] == [] and info["has_ground_truth"] is False
    assert info["file_check"] == "structure" and info["checksums"] is False
    text = format_dataset_info(info)
    assert "size_bytes" in text and "not used" in text and "--stamp" in text
    source = Dataset(unpacked[0])
    for index in (0, 2):
        assert dataset.shares_files(index)
        np.testing.assert_array_equal(dataset.episode(index).frames[F.ACTION],
                                      source.episode(index).frames[F.ACTION])
        np.testing.assert_array_equal(dataset.images(index, "wrist_left"),
                                      source.images(index, "wrist_left"))
    # Stamped, it is checked by sha256, its stale size columns still unused.
    from mavp.data.checksums import stamp_dataset

    assert stamp_dataset(aggregated, Dataset(aggregated, verify=False).episode_relpaths())
    stamped = Dataset(aggregated)
    assert stamped.file_check == "sha256" and stamped.episode_indices == [0, 1, 2]
    assert dataset_info(aggregated)["incomplete"] == []


@pytest.mark.parametrize("name", ["data", "head_left"])
def test_a_truncated_file_of_an_aggregated_dataset_is_still_caught(aggregated, name):
    dataset = Dataset(aggregated)
    path = dataset.file_path(1, name)
    size = path.stat().st_size
    with open(path, "r+b") as f:
        f.truncate(size - size // 10)
    dataset = Dataset(aggregated)
    assert sorted(dataset.unreadable) == [0, 1, 2]   # all three share the file
    assert all(str(path) in why and "truncated" in why for why in dataset.unreadable.values())
    info = dataset_info(aggregated)
    assert info["episodes"] == 0 and len(info["incomplete"]) == 3


def test_a_cut_faststart_video_is_caught_though_it_still_opens(aggregated):
    """LeRobot writes its videos with the moov box first (faststart): cutting the end of such
    a file leaves one that opens and claims all its frames; the MP4 box check catches it."""
    import av

    from mavp.data.video import VideoReader

    path = Dataset(aggregated).file_path(0, "wrist_left")
    out = path.with_name("faststart.mp4")
    with av.open(str(path)) as src, av.open(str(out), "w", options={"movflags": "faststart"}) as dst:
        stream = dst.add_stream_from_template(src.streams.video[0])
        for packet in src.demux(src.streams.video[0]):
            if packet.dts is not None:
                packet.stream = stream
                dst.mux(packet)
    out.replace(path)
    assert Dataset(aggregated).unreadable == {} and dataset_info(aggregated)["episodes"] == 3
    size = path.stat().st_size
    with open(path, "r+b") as f:
        f.truncate(size - size // 10)
    VideoReader(path, start_s=0.0, length=3 * T).close()   # opening alone does not notice
    unreadable = Dataset(aggregated).unreadable
    assert sorted(unreadable) == [0, 1, 2]
    assert all(f"{path}: {size - size // 10} bytes, its MP4 box 'mdat'" in why for why in unreadable.values())


def test_a_list_column_with_rows_of_different_lengths_is_named(tmp_path):
    from mavp.data.columns import column_array

    table = pa.table({"action": pa.array([[1.0, 2.0], [3.0]], pa.list_(pa.float32()))})
    with pytest.raises(DatasetError, match=r"x.parquet: column 'action' has rows of different lengths"):
        column_array(table, "action", tmp_path / "x.parquet")
    ok = pa.table({"action": pa.array([[1.0, 2.0], [3.0, 4.0]], pa.list_(pa.float32()))})
    np.testing.assert_array_equal(column_array(ok, "action", tmp_path / "x.parquet"), [[1, 2], [3, 4]])
