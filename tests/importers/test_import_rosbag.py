"""ROS bags written with the real rosbags writers from a short simulated episode (images,
joint states, odometry, commands at different rates with timestamp jitter), imported, and
compared with the original episode; malformed bags and missing topics give clear errors."""

from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pytest
import yaml
from tests.helpers.importers import EXAMPLES, STEPS, bag_messages, sim_episode, write_bag, write_robot_files

from mavp.data import Dataset, DatasetError, dataset_info
from mavp.data import features as F
from mavp.importers import SyncError, import_dataset


def psnr(a, b) -> float:
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


@pytest.fixture(scope="module")
def episode():
    return sim_episode()


@pytest.fixture(scope="module")
def robot_yaml(episode, tmp_path_factory):
    return write_robot_files(tmp_path_factory.mktemp("robot"), episode)


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3", "ros1"])
def test_bag_import_matches_the_simulated_episode(episode, robot_yaml, tmp_path, fmt):
    rng = np.random.default_rng(1)
    bag = tmp_path / ("demo.bag" if fmt == "ros1" else "demo")
    write_bag(bag, bag_messages(episode, rng, drop={"/head/right/image_raw": [5]}), fmt)
    report = import_dataset(bag, robot_yaml, tmp_path / "out", progress=False)
    ds = Dataset(tmp_path / "out")
    info = dataset_info(tmp_path / "out")
    assert info["episodes"] == 1 and info["frames"] == STEPS and not info["has_ground_truth"]
    ep = ds.episode(0)
    np.testing.assert_allclose(ep.frames["timestamp"], np.arange(STEPS) / episode["control_hz"], atol=1e-6)
    # Joints interpolated from 50 Hz: within the joint speed times the 2 ms stamp jitter.
    np.testing.assert_allclose(ep.frames[F.STATE], episode["state"], atol=1e-2)
    np.testing.assert_allclose(ep.frames[F.ODOM_POSE], episode["odom"], atol=5e-3)
    for key in (F.BASE_VELOCITY, F.ARM, F.GRIPPER, F.TORSO):
        np.testing.assert_allclose(F.action_part(ep.frames, key), episode[key], atol=1e-6)
    for cam in F.CAMERAS:
        imported = ds.images(0, cam)
        frames = [k for k in range(STEPS) if not (cam == F.HEAD_RIGHT and k == 5)]
        assert min(psnr(imported[k], episode["images"][cam][k]) for k in frames) > 28, cam
    right = report["per_episode"][0]["streams"]["cameras.head_right (topic /head/right/image_raw)"]
    assert right["dropped"] == 1 and right["stale_frames"] == 1 and right["samples"] == STEPS - 1
    calib = ds.calibration
    assert calib["cameras"] == episode["calibration"]["cameras"]  # as the simulator writes it
    assert calib["stereo"] == episode["calibration"]["stereo"]
    assert ds.mavp_file_path("robot.urdf").read_text() == episode["urdf"]
    assert ds.episode(0).extra["import"]["frames"] == STEPS


def test_a_gap_refuses_the_episode_naming_it_and_the_stream(episode, robot_yaml, tmp_path):
    bag = write_bag(tmp_path / "gappy", bag_messages(episode, np.random.default_rng(2),
                                                     cut=("/joint_states", 0.5, 1.1)))
    with pytest.raises(SyncError, match=r"episode .*gappy: stream state.left_arm \(topic /joint_states\) has a gap"):
        import_dataset(bag, robot_yaml, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["gappy"]  # nothing half-written


def test_a_refused_episode_can_be_skipped(episode, robot_yaml, tmp_path):
    src = tmp_path / "bags"
    src.mkdir()
    write_bag(src / "a_good", bag_messages(episode, np.random.default_rng(3)))
    write_bag(src / "b_gappy", bag_messages(episode, np.random.default_rng(4), cut=("/odom", 0.2, 1.0)))
    with pytest.raises(SyncError, match="b_gappy: stream odometry"):
        import_dataset(src, robot_yaml, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    report = import_dataset(src, robot_yaml, tmp_path / "out", skip_refused=True, progress=False)
    assert report["episodes"] == 1 and len(report["refused"]) == 1 and "b_gappy" in report["refused"][0]["episode"]
    assert Dataset(tmp_path / "out").mavp_meta("import")["refused"][0]["reason"].startswith("episode ")


def test_missing_topic_and_malformed_bags(episode, robot_yaml, tmp_path):
    msgs = [m for m in bag_messages(episode, np.random.default_rng(5)) if m[0] != "/odom"]
    bag = write_bag(tmp_path / "no_odom", msgs)
    with pytest.raises(DatasetError, match=r"no_odom: topic /odom \(odometry\) is not in the bag; it has"):
        import_dataset(bag, robot_yaml, tmp_path / "out", progress=False)
    # A truncated MCAP file and a bag folder with a broken metadata.yaml.
    good = write_bag(tmp_path / "good", bag_messages(episode, np.random.default_rng(6)))
    trunc = tmp_path / "truncated"
    shutil.copytree(good, trunc)
    mcap = next(trunc.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 3])
    with pytest.raises(DatasetError, match="truncated"):
        import_dataset(trunc, robot_yaml, tmp_path / "out", progress=False)
    broken = tmp_path / "broken"
    shutil.copytree(good, broken)
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: [not, a, mapping")
    with pytest.raises(DatasetError, match="broken: not a readable ROS bag"):
        import_dataset(broken, robot_yaml, tmp_path / "out", progress=False)
    with pytest.raises(DatasetError, match="neither a LeRobot dataset"):
        import_dataset(tmp_path / "good" / "metadata.yaml", robot_yaml, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_joint_errors_name_the_episode_topic_and_joints(episode, tmp_path):
    """A mistyped joint name, or gripper joints published on another topic than the config
    says, is one error naming the episode, the signal, its topic and the joints it lacks (it
    was a numpy reshape error)."""
    robot = yaml.safe_load((EXAMPLES / "robot.yaml").read_text())
    typo = write_robot_files(tmp_path / "typo", episode, {"state": {
        **robot["state"], "torso": {"topic": "/joint_states", "names": ["torso_lift", "torso_yw"]}}})
    bag = write_bag(tmp_path / "demo", bag_messages(episode, np.random.default_rng(7)))
    with pytest.raises(DatasetError, match=r"episode .*demo: state.torso \(topic /joint_states\): joint\(s\) "
                                           r"\['torso_yw'\] are in none of its \d+ messages; the topic carries \["):
        import_dataset(bag, typo, tmp_path / "out", progress=False)
    # The grippers' finger joints on their own topic, while the config expects /joint_states.
    fingers = ("left_finger_a_joint", "left_finger_b_joint", "right_finger_a_joint", "right_finger_b_joint")
    msgs = []
    for topic, msgtype, stamp, rec, fields in bag_messages(episode, np.random.default_rng(8)):
        if topic == "/joint_states":
            keep = [i for i, n in enumerate(fields["name"]) if n not in fingers]
            grip = [i for i, n in enumerate(fields["name"]) if n in fingers]
            msgs.append((topic, msgtype, stamp, rec, {"name": [fields["name"][i] for i in keep],
                                                      "position": np.asarray(fields["position"])[keep]}))
            msgs.append(("/gripper_states", msgtype, stamp, rec, {"name": [fields["name"][i] for i in grip],
                                                                  "position": np.asarray(fields["position"])[grip]}))
        else:
            msgs.append((topic, msgtype, stamp, rec, fields))
    bag = write_bag(tmp_path / "split", msgs)
    default = write_robot_files(tmp_path / "default", episode)
    with pytest.raises(DatasetError, match=r"split: state.gripper \(topic /joint_states\): joint\(s\) "
                                           r"\['left_finger_a_joint', 'right_finger_a_joint'\] are in none"):
        import_dataset(bag, default, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def test_pose_with_covariance_odometry_is_accepted(episode, tmp_path):
    """geometry_msgs/PoseWithCovarianceStamped (robot_localization's output) as the odometry."""
    msgs = [(t, "geometry_msgs/msg/PoseWithCovarianceStamped", *rest) if t == "/odom" else (t, m, *rest)
            for t, m, *rest in bag_messages(episode, np.random.default_rng(9))]
    bag = write_bag(tmp_path / "pwc", msgs)
    import_dataset(bag, write_robot_files(tmp_path / "robot", episode), tmp_path / "out", progress=False)
    np.testing.assert_allclose(Dataset(tmp_path / "out").episode(0).frames[F.ODOM_POSE], episode["odom"], atol=5e-3)


def _mavp(monkeypatch, capsys, *args) -> tuple[int, str, str]:
    """Run the mavp command in this process (as the console script does); (code, stdout, stderr)."""
    from mavp.cli.main import main

    monkeypatch.setattr(sys, "argv", ["mavp", *args])
    with pytest.raises(SystemExit) as exit_:
        main()
    captured = capsys.readouterr()
    return exit_.value.code or 0, captured.out, captured.err


def test_cli_import_then_info(episode, robot_yaml, tmp_path, monkeypatch, capsys):
    bag = write_bag(tmp_path / "demo", bag_messages(episode, np.random.default_rng(7)))
    out = tmp_path / "data"
    code, stdout, err = _mavp(monkeypatch, capsys, "dataset", "import", str(bag), "--config", str(robot_yaml),
                              "--out", str(out), "--json")
    assert code == 0, err
    assert json.loads(stdout)["episodes"] == 1
    code, stdout, _ = _mavp(monkeypatch, capsys, "dataset", "info", str(out), "--json")
    assert json.loads(stdout)["frames"] == STEPS
    code, _, err = _mavp(monkeypatch, capsys, "dataset", "import", str(tmp_path / "nope"), "--config",
                         str(robot_yaml), "--out", str(tmp_path / "x"))
    assert code == 2 and "Traceback" not in err and "nope: no such file" in err
