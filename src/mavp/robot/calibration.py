"""A robot's camera calibration in one YAML file, its validation, and undistortion/rectification.

The file (see ``examples/robot/calibration.yaml``, every field documented there) holds, per
camera: image size, intrinsics (pixels), lens distortion, the URDF link that carries it and
``link_from_cam`` (OpenCV camera axes: x right, y down, z forward); the head stereo pair and
its baseline; the URDF (a path relative to the file), its base and head links and which URDF
joints the dataset's ``observation.state`` holds.

Pixel convention: ``pixel_convention: opencv`` (the default, as OpenCV, ROS ``camera_info`` and
Kalibr report it) puts the centre of the top-left pixel at (0, 0); ``colmap`` at (0.5, 0.5). The
dataset's ``meta/mavp/calibration.json`` always stores COLMAP's convention, as the simulator
writes it (``mavp.sim.record.calibration_dict``), so ``Calibration.dataset_dict`` adds 0.5 px
to an OpenCV principal point.

The mapping and localisation stages need PINHOLE images: ``Rectifier`` undistorts each camera
(and, with ``stereo.rectify: true``, rectifies the head pair so that the right camera sits at
``(baseline, 0, 0)`` in the left one's frame with no rotation) and reports the resulting pinhole
cameras, whose intrinsics and ``link_from_cam`` are what the dataset stores.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

SCHEMA = "mavp.calibration/1"
MODELS = ("PINHOLE", "OPENCV", "FISHEYE")
_DISTORTION_LENGTHS = {"PINHOLE": (0,), "OPENCV": (4, 5, 8, 12, 14), "FISHEYE": (4,)}
BASELINE_TOLERANCE_M = 0.002
STATE_GROUPS = {"left_arm": 7, "right_arm": 7, "torso": 2}


class CalibrationError(ValueError):
    """A calibration file is missing, unreadable or inconsistent; the message names the file
    and the field."""


@dataclass(frozen=True)
class CameraCalibration:
    """One camera. Intrinsics in pixels in the COLMAP convention (top-left pixel centre at
    (0.5, 0.5)); ``distortion``: OpenCV coefficients (k1, k2, p1, p2[, k3, ...]) for OPENCV,
    (k1, k2, k3, k4) for FISHEYE, () for PINHOLE; ``link_from_cam``: (4, 4), OpenCV axes."""

    name: str
    width: int
    height: int
    model: str
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...]
    parent_link: str
    link_from_cam: np.ndarray

    def K(self, opencv: bool = True) -> np.ndarray:
        """3x3 intrinsics; opencv=True: OpenCV's pixel-centre convention (cx - 0.5)."""
        off = 0.5 if opencv else 0.0
        return np.array([[self.fx, 0.0, self.cx - off], [0.0, self.fy, self.cy - off], [0.0, 0.0, 1.0]])

    @property
    def is_pinhole(self) -> bool:
        return self.model == "PINHOLE" or not any(self.distortion)

    def dataset_dict(self) -> dict[str, Any]:
        """The entry of ``calibration.json["cameras"]`` (PINHOLE only: undistort first)."""
        if not self.is_pinhole:
            raise CalibrationError(f"camera {self.name!r}: the dataset stores PINHOLE cameras; "
                                   "undistort the images first (Rectifier)")
        return {"width": self.width, "height": self.height, "model": "PINHOLE", "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy, "parent_link": self.parent_link,
                "link_from_cam": np.asarray(self.link_from_cam, float).tolist()}


@dataclass(frozen=True)
class Calibration:
    """The whole file. ``robot``: urdf path (absolute), base_link, head_link, state_joints,
    gripper_travel_m; ``stereo``: left, right camera names, baseline_m, rectify."""

    path: Path
    cameras: dict[str, CameraCalibration]
    stereo_left: str
    stereo_right: str
    baseline_m: float
    rectify_stereo: bool
    urdf_path: Path
    base_link: str
    head_link: str
    state_joints: dict[str, Any]
    gripper_travel_m: float
    sha256: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def dataset_dict(self, cameras: dict[str, CameraCalibration] | None = None,
                     control_hz: float | None = None) -> dict[str, Any]:
        """``meta/mavp/calibration.json`` for a dataset whose images were made by ``cameras``
        (default: this calibration's own cameras, which must then be PINHOLE). The same keys as
        the simulator's ``calibration_dict``; the URDF is stored beside it as ``robot.urdf``."""
        cams = cameras if cameras is not None else self.cameras
        out = {"schema": SCHEMA, "cameras": {name: c.dataset_dict() for name, c in cams.items()},
               "stereo": {"left": self.stereo_left, "right": self.stereo_right, "baseline_m": self.baseline_m},
               "robot": {"urdf": "robot.urdf", "base_link": self.base_link, "head_link": self.head_link,
                         "state_joints": self.state_joints, "gripper_travel_m": self.gripper_travel_m},
               "source": {"calibration_file": str(self.path), "sha256": self.sha256}}
        if control_hz is not None:
            out["control_hz"] = float(control_hz)
        return out


# ---------------------------------------------------------------------------------- loading

def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration YAML file; CalibrationError names the file and field."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file does not exist")
    raw = path.read_bytes()
    try:
        data = yaml.safe_load(raw)
    except yaml.YAMLError as e:
        raise CalibrationError(f"{path}: not valid YAML ({e})") from None
    return calibration_from_dict(data, path, sha256=hashlib.sha256(raw).hexdigest())


def calibration_from_dict(data: Any, path: str | Path, sha256: str = "") -> Calibration:
    """Validate the parsed content of a calibration file (``path`` names it in errors and
    anchors the relative URDF path)."""
    path = Path(path)
    f = _Fields(path)
    if not isinstance(data, dict):
        raise f.error("", "the file must hold a mapping (see examples/robot/calibration.yaml)")
    schema = data.get("schema", SCHEMA)
    if schema != SCHEMA:
        raise f.error("schema", f"is {schema!r}; this mavp reads {SCHEMA!r}")
    convention = data.get("pixel_convention", "opencv")
    if convention not in ("opencv", "colmap"):
        raise f.error("pixel_convention", f"is {convention!r}; use 'opencv' or 'colmap'")
    offset = 0.5 if convention == "opencv" else 0.0

    robot = f.mapping(data, "robot")
    urdf_rel = f.string(robot, "urdf", "robot.urdf")
    urdf_path = (path.parent / urdf_rel).resolve()
    if not urdf_path.is_file():
        raise f.error("robot.urdf", f"{urdf_path} does not exist (the path is relative to the calibration file)")
    links, joints = _urdf_links_and_joints(urdf_path)
    base_link = f.string(robot, "base_link", "base_link", prefix="robot.")
    head_link = f.string(robot, "head_link", "head_link", prefix="robot.")
    for key, link in (("robot.base_link", base_link), ("robot.head_link", head_link)):
        if link not in links:
            raise f.error(key, f"link {link!r} is not in {urdf_path.name} (links: {sorted(links)[:12]}...)")
    state_joints = _state_joints(f, robot, joints, urdf_path)
    travel = f.number(robot, "gripper_travel_m", 0.04, prefix="robot.", positive=True)

    cams_raw = f.mapping(data, "cameras")
    if not cams_raw:
        raise f.error("cameras", "lists no camera")
    cameras = {str(name): _camera(f, str(name), c, offset, links, urdf_path) for name, c in cams_raw.items()}

    stereo = f.mapping(data, "stereo")
    left = f.string(stereo, "left", None, prefix="stereo.")
    right = f.string(stereo, "right", None, prefix="stereo.")
    for key, cam in (("stereo.left", left), ("stereo.right", right)):
        if cam not in cameras:
            raise f.error(key, f"camera {cam!r} is not under cameras (has {sorted(cameras)})")
    if left == right:
        raise f.error("stereo", "left and right name the same camera")
    baseline = f.number(stereo, "baseline_m", None, prefix="stereo.", positive=True)
    rectify = stereo.get("rectify", False)
    if not isinstance(rectify, bool):
        raise f.error("stereo.rectify", f"must be true or false, got {rectify!r}")
    cl, cr = cameras[left], cameras[right]
    if cl.parent_link == cr.parent_link:
        measured = float(np.linalg.norm(cl.link_from_cam[:3, 3] - cr.link_from_cam[:3, 3]))
        if abs(measured - baseline) > BASELINE_TOLERANCE_M:
            raise f.error("stereo.baseline_m", f"is {baseline:.4f} m but the extrinsics of {left!r} and "
                          f"{right!r} put them {measured:.4f} m apart; fix one of them")
    if (cl.width, cl.height) != (cr.width, cr.height):
        raise f.error("stereo", f"{left!r} is {cl.width}x{cl.height} but {right!r} is {cr.width}x{cr.height}")
    known = {"schema", "pixel_convention", "robot", "cameras", "stereo"}
    return Calibration(path=path, cameras=cameras, stereo_left=left, stereo_right=right, baseline_m=baseline,
                       rectify_stereo=rectify, urdf_path=urdf_path, base_link=base_link, head_link=head_link,
                       state_joints=state_joints, gripper_travel_m=travel, sha256=sha256,
                       extra={k: v for k, v in data.items() if k not in known})


class _Fields:
    """Typed field access that raises CalibrationError naming the file and the field."""

    def __init__(self, path: Path):
        self.path = path

    def error(self, key: str, message: str) -> CalibrationError:
        where = f"{self.path}: {key} " if key else f"{self.path}: "
        return CalibrationError(where + message)

    def mapping(self, data: dict, key: str, prefix: str = "") -> dict:
        value = data.get(key)
        if not isinstance(value, dict):
            raise self.error(prefix + key, "is missing or not a mapping")
        return value

    def string(self, data: dict, key: str, default: str | None, prefix: str = "") -> str:
        value = data.get(key, default)
        if not isinstance(value, str) or not value:
            raise self.error(prefix + key, f"must be a non-empty string, got {value!r}")
        return value

    def number(self, data: dict, key: str, default: float | None, prefix: str = "",
               positive: bool = False) -> float:
        value = data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.error(prefix + key, f"must be a number, got {value!r}")
        if positive and value <= 0:
            raise self.error(prefix + key, f"must be positive, got {value!r}")
        return float(value)

    def vector(self, data: dict, key: str, lengths: tuple[int, ...], prefix: str = "") -> np.ndarray:
        value = data.get(key)
        try:
            arr = np.asarray(value, float)
        except (TypeError, ValueError):
            raise self.error(prefix + key, f"must be a list of numbers, got {value!r}") from None
        if arr.ndim != 1 or arr.size not in lengths or not np.all(np.isfinite(arr)):
            raise self.error(prefix + key, f"must be {' or '.join(map(str, lengths))} finite numbers, got {value!r}")
        return arr


def _camera(f: _Fields, name: str, c: Any, offset: float, links: set[str], urdf_path: Path) -> CameraCalibration:
    p = f"cameras.{name}."
    if not isinstance(c, dict):
        raise f.error(p[:-1], "must be a mapping")
    width = c.get("width")
    height = c.get("height")
    for key, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise f.error(p + key, f"must be a positive integer (pixels), got {v!r}")
    model = str(c.get("model", "PINHOLE")).upper()
    if model not in MODELS:
        raise f.error(p + "model", f"is {model!r}; use one of {MODELS}")
    fx, fy = (f.number(c, k, None, p, positive=True) for k in ("fx", "fy"))
    cx, cy = (f.number(c, k, None, p) for k in ("cx", "cy"))
    if not (0 <= cx <= width and 0 <= cy <= height):
        raise f.error(p + "cx", f"principal point ({cx}, {cy}) lies outside the {width}x{height} image")
    if "distortion" in c and c["distortion"] is not None:
        dist = f.vector(c, "distortion", _DISTORTION_LENGTHS[model] if model != "PINHOLE" else (0, 4, 5), p)
        if model == "PINHOLE" and np.any(dist):
            raise f.error(p + "distortion", "is non-zero for a PINHOLE camera; set model: OPENCV")
    else:
        if model != "PINHOLE":
            raise f.error(p + "distortion", f"is required for model {model}")
        dist = np.zeros(0)
    parent = f.string(c, "parent_link", None, p)
    if parent not in links:
        raise f.error(p + "parent_link", f"link {parent!r} is not in {urdf_path.name}")
    link_from_cam = _extrinsics(f, c.get("link_from_cam"), p + "link_from_cam")
    return CameraCalibration(name, width, height, model, fx, fy, cx + offset, cy + offset,
                             tuple(float(x) for x in dist), parent, link_from_cam)


def _extrinsics(f: _Fields, value: Any, key: str) -> np.ndarray:
    """link_from_cam: a 4x4 matrix, or {xyz: [3], rpy: [3]} (URDF roll-pitch-yaw), or
    {xyz: [3], quat_xyzw: [4]}."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    if isinstance(value, dict):
        xyz = f.vector(value, "xyz", (3,), key + ".")
        if "rpy" in value:
            r, p, y = f.vector(value, "rpy", (3,), key + ".")
            R = Rotation.from_euler("ZYX", [y, p, r]).as_matrix()
        elif "quat_xyzw" in value:
            q = f.vector(value, "quat_xyzw", (4,), key + ".")
            if abs(np.linalg.norm(q) - 1.0) > 1e-3:
                raise f.error(key + ".quat_xyzw", f"is not a unit quaternion (norm {np.linalg.norm(q):.4f})")
            R = Rotation.from_quat(q).as_matrix()
        else:
            raise f.error(key, "needs rpy: [roll, pitch, yaw] or quat_xyzw: [x, y, z, w] beside xyz")
        T[:3, :3], T[:3, 3] = R, xyz
        return T
    try:
        M = np.asarray(value, float)
    except (TypeError, ValueError):
        M = np.zeros(0)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise f.error(key, "must be a 4x4 matrix or {xyz, rpy} or {xyz, quat_xyzw}")
    R = M[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) <= 0 or np.any(M[3] != [0, 0, 0, 1]):
        raise f.error(key, "is not a rigid transform (its rotation is not orthonormal, or the last row "
                      "is not 0 0 0 1)")
    return M


def _state_joints(f: _Fields, robot: dict, joints: set[str], urdf_path: Path) -> dict[str, Any]:
    sj = f.mapping(robot, "state_joints", "robot.")
    out: dict[str, Any] = {}
    for group, n in STATE_GROUPS.items():
        names = sj.get(group)
        if not isinstance(names, list) or len(names) != n or not all(isinstance(x, str) for x in names):
            raise f.error(f"robot.state_joints.{group}", f"must list {n} URDF joint names, got {names!r}")
        out[group] = list(names)
    grippers = sj.get("grippers")
    if not isinstance(grippers, dict) or set(grippers) != {"left", "right"}:
        raise f.error("robot.state_joints.grippers", "must map left and right to their finger joint names")
    out["grippers"] = {}
    for side in ("left", "right"):
        names = grippers[side]
        if not isinstance(names, list) or not names or not all(isinstance(x, str) for x in names):
            raise f.error(f"robot.state_joints.grippers.{side}", f"must list finger joint names, got {names!r}")
        out["grippers"][side] = list(names)
    listed = out["left_arm"] + out["right_arm"] + out["torso"] + [j for s in out["grippers"].values() for j in s]
    missing = [j for j in listed if j not in joints]
    if missing:
        raise f.error("robot.state_joints", f"joints {missing} are not movable joints of {urdf_path.name}")
    return out


def _urdf_links_and_joints(urdf_path: Path) -> tuple[set[str], set[str]]:
    try:
        root = ET.parse(urdf_path).getroot()
    except (ET.ParseError, OSError) as e:
        raise CalibrationError(f"{urdf_path}: not a readable URDF ({e})") from None
    links = {e.get("name") for e in root.iter("link")}
    joints = {e.get("name") for e in root.iter("joint") if e.get("type") not in ("fixed", None)}
    return links, joints


# ------------------------------------------------------------------------ undistortion

class Rectifier:
    """Maps a calibration's raw images to PINHOLE images (undistorted; the head pair also
    rectified when ``stereo.rectify`` is true). ``cameras``: the resulting pinhole cameras,
    same image sizes; ``apply(name, image)`` remaps one (H, W, 3) uint8 image (bilinear)."""

    def __init__(self, calibration: Calibration):
        self.calibration = calibration
        self.cameras: dict[str, CameraCalibration] = {}
        self._maps: dict[str, tuple[np.ndarray, np.ndarray] | None] = {}
        rect: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # name -> (rect_from_cam R, new K opencv)
        if calibration.rectify_stereo:
            rect = _stereo_rectification(calibration)
        for name, cam in calibration.cameras.items():
            if name in rect:
                R, K_new = rect[name]
            elif cam.is_pinhole:
                self.cameras[name], self._maps[name] = cam, None
                continue
            else:
                R, K_new = np.eye(3), _undistorted_K(cam)
            self._maps[name] = _remap_tables(cam, R, K_new)
            link_from_rect = cam.link_from_cam.copy()
            link_from_rect[:3, :3] = cam.link_from_cam[:3, :3] @ R.T  # cam_from_rect = R^T
            self.cameras[name] = replace(cam, model="PINHOLE", distortion=(), fx=float(K_new[0, 0]),
                                         fy=float(K_new[1, 1]), cx=float(K_new[0, 2]) + 0.5,
                                         cy=float(K_new[1, 2]) + 0.5, link_from_cam=link_from_rect)

    def needed(self, name: str) -> bool:
        return self._maps.get(name) is not None

    def apply(self, name: str, image: np.ndarray) -> np.ndarray:
        maps = self._maps[name]
        if maps is None:
            return image
        return cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def _undistorted_K(cam: CameraCalibration) -> np.ndarray:
    """A pinhole K that keeps every output pixel inside the raw image (alpha 0: no black rim)."""
    K, D, size = cam.K(), np.asarray(cam.distortion), (cam.width, cam.height)
    if cam.model == "FISHEYE":
        return cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, D, size, np.eye(3), balance=0.0)
    K_new, _ = cv2.getOptimalNewCameraMatrix(K, D, size, 0.0, size)
    return K_new


def _remap_tables(cam: CameraCalibration, R: np.ndarray, K_new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    K, D, size = cam.K(), np.asarray(cam.distortion), (cam.width, cam.height)
    if cam.model == "FISHEYE":
        return cv2.fisheye.initUndistortRectifyMap(K, D, R, K_new, size, cv2.CV_32FC1)
    return cv2.initUndistortRectifyMap(K, D if D.size else None, R, K_new, size, cv2.CV_32FC1)


def _stereo_rectification(calibration: Calibration) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Rectifying rotations (rect_from_cam) and the shared new K for the head pair."""
    left = calibration.cameras[calibration.stereo_left]
    right = calibration.cameras[calibration.stereo_right]
    if left.parent_link != right.parent_link:
        raise CalibrationError(f"{calibration.path}: stereo.rectify needs both head cameras on one link "
                               f"({left.parent_link!r} vs {right.parent_link!r})")
    right_from_left = np.linalg.inv(right.link_from_cam) @ left.link_from_cam
    R, T = np.ascontiguousarray(right_from_left[:3, :3]), right_from_left[:3, 3].reshape(3, 1).copy()
    size = (left.width, left.height)
    if left.model == "FISHEYE" or right.model == "FISHEYE":
        if left.model != right.model:
            raise CalibrationError(f"{calibration.path}: stereo.rectify needs both head cameras of one model")
        R1, R2, P1, _, _ = cv2.fisheye.stereoRectify(left.K(), np.asarray(left.distortion), right.K(),
                                                     np.asarray(right.distortion), size, R, T,
                                                     cv2.CALIB_ZERO_DISPARITY, balance=0.0)
    else:
        dl = np.asarray(left.distortion) if left.distortion else np.zeros(5)
        dr = np.asarray(right.distortion) if right.distortion else np.zeros(5)
        R1, R2, P1, _, _, _, _ = cv2.stereoRectify(left.K(), dl, right.K(), dr, size, R, T,
                                                   flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
    K_new = P1[:3, :3].copy()
    return {left.name: (R1, K_new), right.name: (R2, K_new)}


__all__ = ["Calibration", "CalibrationError", "CameraCalibration", "Rectifier", "calibration_from_dict",
           "load_calibration"]
