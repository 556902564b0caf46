"""The calibration file: the example loads and matches the simulator's calibration; bad files
fail naming the file and the field; undistortion and stereo rectification give pinhole images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from mavp.robot.calibration import CalibrationError, Rectifier, load_calibration
from mavp.sim.description import RobotDescription

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "robot"


def test_example_matches_the_simulator():
    calib = load_calibration(EXAMPLE / "calibration.yaml")
    cams = RobotDescription().cameras()
    d = calib.dataset_dict()
    for name, spec in cams.items():
        fx, fy, cx, cy = spec.intrinsics()
        c = d["cameras"][name]
        assert (c["width"], c["height"], c["parent_link"]) == (spec.width, spec.height, spec.link)
        np.testing.assert_allclose([c["fx"], c["fy"], c["cx"], c["cy"]], [fx, fy, cx, cy], atol=1e-9)
        np.testing.assert_allclose(c["link_from_cam"], spec.link_from_cam(), atol=1e-9)
    assert (EXAMPLE / "robot.urdf").read_text() == RobotDescription().to_urdf()  # regenerate if this fails


def _write(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load((EXAMPLE / "calibration.yaml").read_text())
    edit(data)
    (tmp_path / "robot.urdf").write_text((EXAMPLE / "robot.urdf").read_text())
    path = tmp_path / "calib.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["cameras"]["head_left"].pop("fx"), r"cameras.head_left.fx must be a number"),
    (lambda d: d["cameras"]["head_left"].update(parent_link="nose"), r"cameras.head_left.parent_link link 'nose'"),
    (lambda d: d["stereo"].update(baseline_m=0.12), r"stereo.baseline_m is 0.1200 m but the extrinsics"),
    (lambda d: d["stereo"].update(right="head_middle"), r"stereo.right camera 'head_middle' is not under cameras"),
    (lambda d: d["cameras"]["head_left"].update(model="OPENCV"), r"cameras.head_left.distortion is required"),
    (lambda d: d["cameras"]["wrist_left"].update(link_from_cam=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                                                 [0, 0, 0, 1]]), r"is not a rigid transform"),
    (lambda d: d["robot"]["state_joints"].update(torso=["torso_lift", "neck"]), r"joints \['neck'\] are not"),
    (lambda d: d["robot"].update(urdf="missing.urdf"), r"robot.urdf .*missing.urdf does not exist"),
])
def test_bad_files_name_the_file_and_field(tmp_path, edit, message):
    path = _write(tmp_path, edit)
    with pytest.raises(CalibrationError, match=message) as e:
        load_calibration(path)
    assert str(path) in str(e.value)


def test_unparseable_and_missing_files(tmp_path):
    (tmp_path / "c.yaml").write_text("cameras: [unclosed")
    with pytest.raises(CalibrationError, match="c.yaml: not valid YAML"):
        load_calibration(tmp_path / "c.yaml")
    with pytest.raises(CalibrationError, match="does not exist"):
        load_calibration(tmp_path / "none.yaml")


def _project(K, D, points_cam):
    uv, _ = cv2.projectPoints(points_cam, np.zeros(3), np.zeros(3), K, D)
    return uv.reshape(-1, 2)


def test_undistortion_maps_distorted_points_to_pinhole_points(tmp_path):
    D = [-0.25, 0.08, 0.001, -0.0005, 0.0]
    path = _write(tmp_path, lambda d: d["cameras"]["head_left"].update(model="OPENCV", distortion=D))
    calib = load_calibration(path)
    rect = Rectifier(calib)
    raw, cam = calib.cameras["head_left"], rect.cameras["head_left"]
    assert rect.needed("head_left") and not rect.needed("head_right") and cam.model == "PINHOLE"
    # A bright dot drawn where the distorted lens images a 3-D point lands where the pinhole
    # camera images it after undistortion.
    point = np.array([[0.25, -0.15, 1.0]])
    uv_raw = _project(raw.K(), np.asarray(D), point)[0]
    img = np.zeros((raw.height, raw.width, 3), np.uint8)
    cv2.circle(img, tuple(np.round(uv_raw).astype(int)), 3, (255, 255, 255), -1)
    out = rect.apply("head_left", img)[..., 0].astype(float)
    ys, xs = np.nonzero(out > 60)
    found = np.array([np.average(xs, weights=out[ys, xs]), np.average(ys, weights=out[ys, xs])])
    expected = _project(cam.K(), np.zeros(5), point)[0]
    assert np.linalg.norm(found - expected) < 1.0


def test_stereo_rectification_makes_the_pair_parallel(tmp_path):
    def edit(d):
        d["stereo"]["rectify"] = True
        d["cameras"]["head_right"]["link_from_cam"]["rpy"][2] += 0.03  # a slightly toed-in right camera

    calib = load_calibration(_write(tmp_path, edit))
    rect = Rectifier(calib)
    left, right = rect.cameras["head_left"], rect.cameras["head_right"]
    left_from_right = np.linalg.inv(left.link_from_cam) @ right.link_from_cam
    np.testing.assert_allclose(left_from_right[:3, :3], np.eye(3), atol=1e-9)
    np.testing.assert_allclose(left_from_right[:3, 3], [calib.baseline_m, 0, 0], atol=1e-6)
    assert (left.fx, left.cx, left.cy) == (right.fx, right.cx, right.cy)
