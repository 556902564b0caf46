"""A LeRobot v3 dataset written in the real aggregated layout (two episodes in one data file
and one video file per camera, other feature names and component orders), imported through the
robot config and compared with the original episodes."""

from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml
from tests.helpers.importers import sim_episode, write_robot_files

from mavp.data import Dataset, DatasetError, dataset_info
from mavp.data import features as F
from mavp.importers import import_dataset

FPS = 10
CAMS = {F.HEAD_LEFT: "observation.images.cam_head_l", F.HEAD_RIGHT: "observation.images.cam_head_r",
        F.WRIST_LEFT: "observation.images.wrist_l", F.WRIST_RIGHT: "observation.images.wrist_r"}
ARM = [f"{s}_j{i}" for s in ("left", "right") for i in range(1, 8)]
# The robot's own state order: torso, right arm, left arm, grippers (in metres of finger travel).
STATE_NAMES = ["torso_lift", "torso_yaw"] + ARM[7:] + ARM[:7] + ["gripper_l_m", "gripper_r_m"]
ODOM_NAMES = ["yaw", "x", "y"]
ACTION_NAMES = ["base_wz", "base_vx", "base_vy"] + [f"{n}.target" for n in ARM] + ["grip_l", "grip_r"]


def _robot_state(ep, k):
    s = ep["state"]
    return np.r_[s[k, 16:18], s[k, 7:14], s[k, :7], 0.04 * s[k, 14:16]]


def write_lerobot_v3(root: Path, episodes: list[dict], images_in_parquet: bool = False) -> None:
    """The v3 layout: info.json, tasks and episodes parquet, data/chunk-000/file-000.parquet with
    every episode's rows, videos/<key>/chunk-000/file-000.mp4 with every episode's frames; or
    with images_in_parquet (LeRobot's use_videos=False) each frame's PNG in the data file, in
    LeRobot's image struct {bytes, path}."""
    lengths = [len(e["times"]) for e in episodes]
    rows: dict[str, list] = {k: [] for k in ("observation.state", "observation.base_odom", "action", "timestamp",
                                             "frame_index", "episode_index", "index", "task_index")}
    for e, ep in enumerate(episodes):
        for k in range(lengths[e]):
            rows["observation.state"].append(_robot_state(ep, k).astype(np.float32))
            rows["observation.base_odom"].append(ep["odom"][k][[2, 0, 1]].astype(np.float32))
            bv = ep[F.BASE_VELOCITY][k]
            rows["action"].append(np.r_[bv[2], bv[0], bv[1], ep[F.ARM][k], ep[F.GRIPPER][k]].astype(np.float32))
            rows["timestamp"].append(np.float32(k / FPS))
            rows["frame_index"].append(k)
            rows["episode_index"].append(e)
            rows["index"].append(sum(lengths[:e]) + k)
            rows["task_index"].append(0)
    data = root / "data" / "chunk-000" / "file-000.parquet"
    data.parent.mkdir(parents=True)
    table = {k: pa.array([list(map(float, v)) for v in rows[k]], pa.list_(pa.float32()))
             for k in ("observation.state", "observation.base_odom", "action")}
    table.update({"timestamp": pa.array(rows["timestamp"], pa.float32())})
    table.update({k: pa.array(rows[k], pa.int64()) for k in ("frame_index", "episode_index", "index", "task_index")})
    if images_in_parquet:
        import cv2

        for cam, key in CAMS.items():
            pngs = [cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))[1].tobytes()
                    for ep in episodes for img in ep["images"][cam]]
            table[key] = pa.array([{"bytes": b, "path": f"frame_{i:06d}.png"} for i, b in enumerate(pngs)],
                                  pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
    pq.write_table(pa.table(table), data)
    features = {"observation.state": {"dtype": "float32", "shape": [len(STATE_NAMES)], "names": STATE_NAMES},
                "observation.base_odom": {"dtype": "float32", "shape": [3], "names": ODOM_NAMES},
                "action": {"dtype": "float32", "shape": [len(ACTION_NAMES)], "names": ACTION_NAMES}}
    for cam, key in CAMS.items():
        h, w = episodes[0]["images"][cam].shape[1:3]
        if images_in_parquet:
            features[key] = {"dtype": "image", "shape": [h, w, 3], "names": ["height", "width", "channels"]}
            continue
        path = root / "videos" / key / "chunk-000" / "file-000.mp4"
        path.parent.mkdir(parents=True)
        with av.open(str(path), "w", format="mp4") as container:
            stream = container.add_stream("libx264", rate=FPS, options={"crf": "12", "g": "5", "bf": "0"})
            stream.width, stream.height, stream.pix_fmt = w, h, "yuv444p"
            i = 0
            for ep in episodes:
                for img in ep["images"][cam]:
                    frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
                    frame.pts = i
                    i += 1
                    container.mux(stream.encode(frame))
            container.mux(stream.encode(None))
        features[key] = {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                         "info": {"video.fps": FPS, "video.codec": "h264", "video.pix_fmt": "yuv444p"}}
    for k in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        features[k] = {"dtype": "float32" if k == "timestamp" else "int64", "shape": [1], "names": None}
    ep_rows = []
    for e, n in enumerate(lengths):
        row = {"episode_index": e, "tasks": ["pick the red block"], "length": n, "data/chunk_index": 0,
               "data/file_index": 0, "dataset_from_index": sum(lengths[:e]), "dataset_to_index": sum(lengths[:e + 1]),
               "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        for key in CAMS.values() if not images_in_parquet else ():
            row.update({f"videos/{key}/chunk_index": 0, f"videos/{key}/file_index": 0,
                        f"videos/{key}/from_timestamp": sum(lengths[:e]) / FPS,
                        f"videos/{key}/to_timestamp": sum(lengths[:e + 1]) / FPS})
        ep_rows.append(row)
    episodes_path = root / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    episodes_path.parent.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(ep_rows), episodes_path)
    pq.write_table(pa.table({"task_index": [0], "task": ["pick the red block"]}), root / "meta" / "tasks.parquet")
    info = {"codebase_version": "v3.0", "robot_type": "my_mobile_manipulator", "total_episodes": len(lengths),
            "total_frames": sum(lengths), "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500, "fps": FPS, "splits": {"train": f"0:{len(lengths)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
            "features": features}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2))


def lerobot_config(folder: Path, episode: dict) -> Path:
    feature = {
        "cameras": {cam: {"feature": key} for cam, key in CAMS.items()},
        "state": {"left_arm": {"feature": "observation.state", "names": ARM[:7]},
                  "right_arm": {"feature": "observation.state", "names": ARM[7:]},
                  "gripper": {"feature": "observation.state", "names": ["gripper_l_m", "gripper_r_m"],
                              "open": [0.0, 0.0], "closed": [0.04, 0.04]},
                  "torso": {"feature": "observation.state", "names": ["torso_lift", "torso_yaw"]}},
        "odometry": {"feature": "observation.base_odom"},  # x, y, yaw by name
        "base_velocity": {"feature": "action", "names": ["base_vx", "base_vy", "base_wz"]},
        "action": {"arm": {"feature": "action", "names": [f"{n}.target" for n in ARM]},
                   "gripper": {"feature": "action", "names": ["grip_l", "grip_r"]}},
    }
    path = write_robot_files(folder, episode, robot_overrides=feature)
    robot = yaml.safe_load(path.read_text())
    del robot["task"]  # the dataset's own task names are kept
    path.write_text(yaml.safe_dump(robot, sort_keys=False))
    return path


def _shorter(ep: dict, n: int) -> dict:
    return {k: (v[:n] if isinstance(v, np.ndarray) and v.shape[:1] == ep["times"].shape else
                {c: im[:n] for c, im in v.items()} if k == "images" else v) for k, v in ep.items()}


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    ep = sim_episode()
    root = tmp_path_factory.mktemp("lerobot") / "real_demos"
    episodes = [ep, _shorter(ep, 11)]
    write_lerobot_v3(root, episodes)
    return root, episodes, lerobot_config(root.parent / "robot", ep)


def test_lerobot_v3_round_trip(source, tmp_path):
    root, episodes, config = source
    report = import_dataset(root, config, tmp_path / "out", progress=False)
    assert report["source_format"] == "lerobot" and report["episodes"] == 2
    ds = Dataset(tmp_path / "out")
    info = dataset_info(tmp_path / "out")
    assert info["episodes"] == 2 and info["tasks"] == ["pick the red block"] and not info["has_ground_truth"]
    for e, orig in enumerate(episodes):
        ep = ds.episode(e)
        assert ep.length == len(orig["times"])
        np.testing.assert_allclose(ep.frames[F.STATE], orig["state"], atol=1e-5)
        np.testing.assert_allclose(ep.frames[F.ODOM_POSE], orig["odom"], atol=1e-5)
        for key in (F.BASE_VELOCITY, F.ARM, F.GRIPPER):
            np.testing.assert_allclose(F.action_part(ep.frames, key), orig[key], atol=1e-5)
        # No torso targets recorded: the state one control period later.
        np.testing.assert_allclose(F.action_part(ep.frames, F.TORSO)[:-1], orig["state"][1:, 16:18], atol=1e-5)
        for cam in F.CAMERAS:
            imported = ds.images(e, cam).astype(float)
            err = np.abs(imported - orig["images"][cam]).mean()
            assert err < 6, (e, cam, err)
    assert ds.calibration["cameras"] == episodes[0]["calibration"]["cameras"]


def test_images_stored_in_parquet_are_imported(source, tmp_path):
    _, episodes, config = source
    root = tmp_path / "png_demos"
    write_lerobot_v3(root, episodes, images_in_parquet=True)
    import_dataset(root, config, tmp_path / "out", progress=False)
    ds = Dataset(tmp_path / "out")
    assert ds.episode_indices == [0, 1]
    for e, orig in enumerate(episodes):
        for cam in F.CAMERAS:  # PNG is lossless: what differs is mavp's video encoding
            err = np.abs(ds.images(e, cam).astype(float) - orig["images"][cam]).mean()
            assert err < 6, (e, cam, err)
    data = root / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(data)
    key = CAMS[F.WRIST_LEFT]
    column = table[key].combine_chunks()
    broken = [None if i == 3 else v for i, v in enumerate(column.field("bytes").to_pylist())]
    column = pa.StructArray.from_arrays([pa.array(broken, pa.binary()), column.field("path")], ["bytes", "path"])
    pq.write_table(table.set_column(table.schema.get_field_index(key), key, column), data)
    with pytest.raises(DatasetError, match=rf"episode 0, feature '{key}' has no image bytes at frame 3"):
        import_dataset(root, config, tmp_path / "out2", progress=False)


def test_lerobot_errors_name_the_feature_and_leave_nothing(source, tmp_path):
    root, episodes, config = source
    robot = yaml.safe_load(config.read_text())
    robot["odometry"] = {"feature": "observation.base_pose"}
    bad = config.parent / "bad_feature.yaml"
    bad.write_text(yaml.safe_dump(robot))
    with pytest.raises(DatasetError, match=r"has no feature 'observation.base_pose' \(odometry\)"):
        import_dataset(root, bad, tmp_path / "out", progress=False)
    robot["odometry"] = {"feature": "observation.base_odom", "names": ["x", "y", "heading"]}
    bad.write_text(yaml.safe_dump(robot))
    with pytest.raises(DatasetError, match=r"has no component 'heading'"):
        import_dataset(root, bad, tmp_path / "out", progress=False)
    assert not list(tmp_path.iterdir())
    # a text feature named as a vector signal: refused on opening, naming it and its dtype
    import shutil

    texts = tmp_path.parent / f"{tmp_path.name}_texts"
    shutil.copytree(root, texts)
    info = json.loads((texts / "meta" / "info.json").read_text())
    info["features"]["language_instruction"] = {"dtype": "string", "shape": [1], "names": None}
    (texts / "meta" / "info.json").write_text(json.dumps(info))
    robot["odometry"] = {"feature": "language_instruction"}
    bad.write_text(yaml.safe_dump(robot))
    with pytest.raises(DatasetError, match=r"feature 'language_instruction' \(odometry\) has dtype string; "
                                           r"a vector signal needs a numeric feature"):
        import_dataset(texts, bad, tmp_path / "out", progress=False)
    assert not list(tmp_path.iterdir())


def test_calib_check_draws_the_robot_over_imported_images(source, tmp_path):
    from mavp.robot.calib_check import calib_check

    root, _, config = source
    import_dataset(root, config, tmp_path / "data", progress=False)
    report = calib_check(tmp_path / "data", tmp_path / "check", frames=2)
    assert report["schema"] == "mavp.calib_check/1" and report["mean_iou"] is None  # no simulator truth
    assert [Path(p).name for p in report["images"]] == ["episode_000000.png", "episode_000001.png"]
    import cv2

    png = cv2.imread(report["images"][0])
    assert png.shape[0] == 2 * 5 * 48 and png.shape[1] == 2 * 5 * 64  # 2 cameras x 2 frames, enlarged 5x
    assert all(0.0 < p["robot_fraction"] < 0.9 for p in report["per_image"])  # the arms are in view


def test_pack_mb_packs_the_import_as_lerobot_does(source, tmp_path, monkeypatch, capsys):
    """`mavp dataset import --pack-mb DATA,VIDEO` writes both episodes into one data file and one
    video per camera, recorded in format.json; a bad value is one line before any work."""
    from tests.helpers.safety import one_line_error, run_mavp

    from mavp.data import Packing

    root, episodes, config = source
    code, _, err = run_mavp(monkeypatch, capsys, "dataset", "import", root, "--config", config,
                            "--out", tmp_path / "bad", "--pack-mb", "0,200")
    one_line_error(code, err, "--pack-mb", "'0,200'")
    assert not (tmp_path / "bad").exists()
    out = tmp_path / "packed"
    code, _, err = run_mavp(monkeypatch, capsys, "dataset", "import", root, "--config", config, "--out", out,
                            "--pack-mb", "100,200", "--json")
    assert code == 0, err
    ds = Dataset(out)
    assert ds.packing == Packing(100.0, 200.0)
    assert [p.name for p in (out / "data").rglob("*.parquet")] == ["file-000.parquet"]
    assert len(list((out / "videos").rglob("*.mp4"))) == len(F.CAMERAS)
    info = dataset_info(out)
    assert info["episodes"] == 2 and not info["incomplete"]
    np.testing.assert_allclose(ds.episode(1).frames[F.STATE], episodes[1]["state"], atol=1e-5)
