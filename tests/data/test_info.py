"""`dataset_info` matches docs/contract.md's mavp.dataset_info/1, also mid-recording."""

from __future__ import annotations

import json

from tests.helpers.dataset import CAMERAS, T, make_episode, open_writer, write_dataset

from mavp.data import dataset_info, format_dataset_info, stage_episode
from mavp.data.layout import video_relpath

CONTRACT_KEYS = {"schema", "path", "format", "episodes", "frames", "fps", "duration_s", "tasks",
                 "cameras", "camera_info", "successes", "success_rate", "incomplete",
                 "per_episode", "has_ground_truth", "map", "localisation_noise"}


def test_summary_of_a_finished_dataset(tmp_path):
    root = tmp_path / "data"
    episodes = write_dataset(root, 3)
    info = dataset_info(root)
    assert CONTRACT_KEYS <= set(info)
    json.dumps(info, allow_nan=False)
    assert info["schema"] == "mavp.dataset_info/1" and info["format"] == "lerobot-v3"
    assert info["path"] == str(root)
    assert info["episodes"] == 3 and isinstance(info["episodes"], int)
    assert info["frames"] == 3 * T and info["fps"] == 10.0 and info["duration_s"] == 6.0
    assert info["tasks"] == ["drawer_packing", "bag_packing"]
    assert info["cameras"] == list(CAMERAS)
    assert info["camera_info"]["head_left"] == {"width": 64, "height": 48}
    successes = sum(e["success"] for e in episodes)
    assert info["successes"] == successes and info["success_rate"] == successes / 3
    assert info["incomplete"] == []
    assert info["per_episode"][1] == {"index": 1, "frames": T, "success": False,
                                      "duration_s": 2.0, "task": "bag_packing"}
    assert info["has_ground_truth"] is True
    assert info["map"] is None and info["localisation_noise"] is None
    text = format_dataset_info(info)
    assert "episodes  3" in text and "head_left 64x48" in text


def test_summary_with_a_half_written_episode(tmp_path):
    root = tmp_path / "data"
    with open_writer(root) as writer:
        writer.add_episode(**make_episode(0))
        writer.add_episode(**{**make_episode(1), "ground_truth": None})
        staged = stage_episode(writer.staging_dir, **make_episode(2))
        # a commit cut short: one video renamed into place, the episode row never written
        half = root / video_relpath(2, "observation.images.head_left")
        half.parent.mkdir(parents=True, exist_ok=True)
        half.write_bytes(open(staged.video_files["head_left"], "rb").read())
    info = dataset_info(root)
    assert info["episodes"] == 2 and info["frames"] == 2 * T
    assert info["incomplete"] == [{"episode": 2, "reason": "recording interrupted"}]
    assert [e["index"] for e in info["per_episode"]] == [0, 1]
    assert info["has_ground_truth"] is False  # episode 1 was recorded without it
    assert "episode 2: recording interrupted" in format_dataset_info(info)


def test_empty_dataset_and_relabel_metadata(tmp_path):
    root = tmp_path / "data"
    with open_writer(root) as writer:
        writer.set_mavp_meta("map", {"path": "/maps/a", "sha256": "ab"})
        writer.set_mavp_meta("localisation_noise", {"sigma_x_m": 0.01, "sigma_y_m": 0.01,
                                                    "sigma_yaw_rad": 0.002, "samples": 40})
    info = dataset_info(root)
    assert info["episodes"] == 0 and info["frames"] == 0 and info["success_rate"] == 0.0
    assert info["has_ground_truth"] is False and info["tasks"] == []
    assert info["map"] == {"path": "/maps/a", "sha256": "ab"}
    assert info["localisation_noise"]["samples"] == 40
    assert "loc noise" in format_dataset_info(info)
