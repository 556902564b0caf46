"""The visual-odometry interface that the runtime and the evaluation use.

An odometry tracks the head (left) camera in its own continuous ``odom`` frame:
``track(t, left, right, keep=None, motion_prior=None) -> OdometryResult``. ``odom_from_cam``
starts at the pose given to ``reset`` (identity by default) and may drift. A frame it cannot
track is reported (``tracking_lost``), never hidden: the pose then holds its last value, and tracking restarts
from there on the next frame that gives enough stereo points (``recovered``). A backend that
takes a motion prior (the camera's motion since the previous frame, from the base odometry and
the joint state) follows the prior across the frames it cannot track instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class OdometryUnavailable(RuntimeError):
    """An odometry backend that was asked for cannot run here (missing package or GPU)."""


@dataclass(frozen=True)
class OdometryResult:
    """odom_from_cam: (4, 4) head (left) camera in the odom frame, metres; tracking_lost:
    this frame was not tracked (the pose is the last tracked one); recovered: tracking
    restarted at this frame after a loss (the pose across the gap is a guess: constant pose);
    keyframe: a new keyframe was made; tracks / inliers: points tracked and PnP inliers."""

    time: float
    odom_from_cam: np.ndarray
    tracking_lost: bool
    recovered: bool
    keyframe: bool
    tracks: int
    inliers: int


class StereoOdometry(Protocol):
    name: str

    def reset(self, odom_from_cam: np.ndarray | None = None) -> None: ...

    def track(self, t: float, left: np.ndarray, right: np.ndarray, keep: np.ndarray | None = None,
              motion_prior: np.ndarray | None = None) -> OdometryResult:
        """left, right: (H, W, 3) uint8 RGB; keep: (H, W) bool pixels usable for features
        (the robot masked out) or None; t: seconds, increasing; motion_prior: (4, 4) previous
        camera from this camera, predicted without the images (None: none; a backend may ignore
        it)."""
        ...
