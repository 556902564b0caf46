"""A recorder killed mid-episode leaves its finished episodes readable; append resumes."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest
from tests.helpers.dataset import CAMERAS, make_episode, open_writer, record_then_die, stage_in_worker

from mavp.data import Dataset, DatasetError, dataset_info
from mavp.data.features import image_key
from mavp.data.layout import data_relpath, find_leftovers, staged_dirs, video_relpath


def _killed_recording(root, committed=2):
    process = mp.get_context("spawn").Process(target=record_then_die, args=(str(root), committed))
    process.start()
    process.join(timeout=120)
    assert process.exitcode == -9  # SIGKILL: no cleanup ran
    return root


def test_killed_recorder_leaves_finished_episodes_readable(tmp_path):
    root = _killed_recording(tmp_path / "data")
    dataset = Dataset(root)
    assert dataset.episode_indices == [0, 1]
    np.testing.assert_array_equal(dataset.episode(1).frames["observation.state"],
                                  make_episode(1)["frames"]["observation.state"])
    assert dataset.images(1, "head_right").shape == (20, 48, 64, 3)
    info = dataset_info(root)
    assert info["episodes"] == 2 and info["frames"] == 40
    assert info["incomplete"] == [{"episode": 2, "reason": "recording interrupted"}]


def _files_of(episodes):
    return {data_relpath(i) for i in episodes} | {
        video_relpath(i, image_key(camera)) for i in episodes for camera in CAMERAS}


def test_append_deletes_leftovers_and_continues(tmp_path):
    root = _killed_recording(tmp_path / "data")
    assert staged_dirs(root) and find_leftovers(root, _files_of([0, 1]), {0, 1})
    with open_writer(root, append=True) as writer:
        assert writer.num_episodes == 2
        assert not staged_dirs(root) and not find_leftovers(root, _files_of([0, 1]), {0, 1})
        assert writer.add_episode(**make_episode(7)) == 2
    dataset = Dataset(root)
    assert dataset.episode_indices == [0, 1, 2]
    assert dataset.episode(2).extra == {"seed": 7}
    assert dataset.info["total_episodes"] == 3 and dataset.info["total_frames"] == 60
    assert dataset_info(root)["incomplete"] == []


def test_non_empty_folder_needs_append(tmp_path):
    root = tmp_path / "data"
    with open_writer(root) as writer:
        writer.add_episode(**make_episode(0))
    with pytest.raises(DatasetError, match="append=True"):
        open_writer(root)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(DatasetError, match="not a dataset"):
        open_writer(tmp_path / "other", append=True)


def test_append_with_a_different_spec_is_refused(tmp_path):
    from mavp.data import DatasetWriter
    from mavp.data.features import VECTOR_FEATURES

    root = tmp_path / "data"
    open_writer(root).close()
    with pytest.raises(DatasetError, match="fps differ"):
        DatasetWriter(root, 20.0, {"head_left": (48, 64)}, VECTOR_FEATURES, append=True)


def test_one_writer_at_a_time(tmp_path):
    root = tmp_path / "data"
    with open_writer(root):
        with pytest.raises(DatasetError, match="another DatasetWriter"):
            open_writer(root, append=True)
        info = dataset_info(root)
        assert info["incomplete"] == []


def test_readers_see_only_committed_episodes_while_recording(tmp_path):
    root = tmp_path / "data"
    with open_writer(root) as writer:
        writer.add_episode(**make_episode(0))
        staged = stage_in_worker(str(writer.staging_dir), 1)
        dataset = Dataset(root)
        assert dataset.episode_indices == [0]
        assert dataset_info(root)["incomplete"] == [
            {"episode": 1, "reason": "recording in progress"}]
        writer.commit(staged)
        assert Dataset(root).episode_indices == [0, 1]
        dataset.refresh()
        assert dataset.episode_indices == [0, 1]
        with pytest.raises(DatasetError, match="staged file is missing"):
            writer.commit(staged)


def test_staging_in_spawned_processes_then_commit(tmp_path):
    root = tmp_path / "data"
    with open_writer(root) as writer:
        with mp.get_context("spawn").Pool(2) as pool:
            staged = pool.starmap(stage_in_worker, [(str(writer.staging_dir), s) for s in (4, 5)])
        assert [writer.commit(s) for s in reversed(staged)] == [0, 1]
    dataset = Dataset(root)
    for index, seed in ((0, 5), (1, 4)):
        given = make_episode(seed)
        episode = dataset.episode(index)
        assert episode.extra == {"seed": seed} and episode.task == given["task"]
        np.testing.assert_array_equal(episode.frames["action"], given["frames"]["action"])
        np.testing.assert_array_equal(dataset.ground_truth(index)["sim_qpos"],
                                      given["ground_truth"]["sim_qpos"])
        assert dataset.images(index, "wrist_left").shape == (20, 24, 32, 3)
    assert not staged_dirs(root)
