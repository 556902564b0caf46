"""The robot's cameras as the calibration describes them: PINHOLE intrinsics and where each
camera sits on the robot (``parent_link``, ``link_from_cam``), and which two form the head
stereo pair.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavp.data import features as F


class RobotModelError(ValueError):
    """The dataset's robot model or calibration cannot be used for mapping."""


@dataclass(frozen=True)
class PinholeCamera:
    """PINHOLE intrinsics in pixels, COLMAP convention (the centre of the top-left pixel is at
    (0.5, 0.5)), as the calibration stores them."""

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    parent_link: str
    link_from_cam: np.ndarray  # (4, 4), OpenCV camera axes

    def K(self, opencv: bool = False) -> np.ndarray:
        """3x3 intrinsics; ``opencv=True`` moves the principal point by -0.5 px for OpenCV's
        pixel-centre convention (the centre of the top-left pixel at (0, 0))."""
        off = 0.5 if opencv else 0.0
        return np.array([[self.fx, 0.0, self.cx - off], [0.0, self.fy, self.cy - off],
                         [0.0, 0.0, 1.0]])

    @property
    def params(self) -> list[float]:
        return [self.fx, self.fy, self.cx, self.cy]


def camera_from_calibration(calibration: dict[str, Any], name: str) -> PinholeCamera:
    cams = calibration.get("cameras", {})
    if name not in cams:
        raise RobotModelError(f"calibration has no camera {name!r} (has {sorted(cams)})")
    c = cams[name]
    if c.get("model", "PINHOLE") != "PINHOLE":
        raise RobotModelError(f"camera {name!r}: model {c.get('model')!r}; mapping needs PINHOLE "
                              "(undistort the images first)")
    return PinholeCamera(name, int(c["width"]), int(c["height"]), float(c["fx"]), float(c["fy"]),
                         float(c["cx"]), float(c["cy"]), str(c["parent_link"]),
                         np.asarray(c["link_from_cam"], float))


def stereo_cameras(calibration: dict) -> tuple[str, str]:
    """The head stereo pair's camera names (left, right): the calibration's ``stereo`` entry,
    else ``head_left`` / ``head_right``."""
    stereo = calibration.get("stereo") or {}
    left, right = stereo.get("left", F.HEAD_LEFT), stereo.get("right", F.HEAD_RIGHT)
    return left, right
