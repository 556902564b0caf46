"""Run a visual odometry over a recorded episode's head stereo pair.

The robot is masked out of the left image from the joint state (the projected robot model), and
by default the VO gets the camera's motion between frames from the recorded base odometry
(``observation.odom_pose``) and the joint state as its motion prior, as at run time. Used by the
odometry evaluation and by the mapping stage's dynamic masks (the camera's own motion between
nearby frames).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mavp.data import Dataset
from mavp.data import features as F
from mavp.geometry import invert, transform_from_pose2d


@dataclass
class EpisodeTrack:
    """odom_from_cam (T, 4, 4): the left head camera's pose in the VO's frame per frame;
    lost (T,) bool: tracking was lost at that frame (its pose is dead-reckoned on the motion
    prior, or held); keyframes: how many frames became keyframes; seconds: time in tracking."""

    odom_from_cam: np.ndarray
    lost: np.ndarray
    keyframes: int
    seconds: float
    vetoed_frames: int | None = None

    def segments(self) -> np.ndarray:
        """(T,) int: frames with the same number were tracked one from the other without a loss
        between them, so the VO's motion between them is its own measurement."""
        return np.cumsum(self.lost.astype(int))


def track_episode(dataset: Dataset, episode: int, frames: int | None = None, backend: str = "stereo-klt",
                  config=None, mask_robot: bool = True, motion_prior: bool = True,
                  start: np.ndarray | None = None) -> EpisodeTrack:
    """Track the first ``frames`` frames (None: all) of ``episode``, starting at ``start``
    (odom_from_cam (4, 4) of frame 0; default: the base odometry's pose of the camera)."""
    from mavp.odometry import make_odometry
    from mavp.robot.cameras import stereo_cameras
    from mavp.robot.kinematics import RobotModel
    from mavp.robot.projection import ArmMaskProjector

    robot = RobotModel.from_dataset(dataset)
    left, right = stereo_cameras(dataset.calibration)
    cl, cr = robot.camera(left), robot.camera(right)
    right_from_left = np.linalg.inv(cr.link_from_cam) @ cl.link_from_cam
    ep = dataset.episode(episode)
    n = ep.length if frames is None else min(frames, ep.length)
    idx = np.arange(n)
    L, R = dataset.images(episode, left, frames=idx), dataset.images(episode, right, frames=idx)
    states = ep.frames[F.STATE][:n].astype(float)
    wheelodom_from_cam = [transform_from_pose2d(ep.frames[F.ODOM_POSE][k].astype(float))
                          @ robot.base_from_cam(states[k], left) for k in range(n)]
    priors: list[np.ndarray | None] = [None] * n
    if motion_prior:  # the base odometry's motion of the camera between frames (never the truth)
        priors[1:] = [invert(wheelodom_from_cam[k - 1]) @ wheelodom_from_cam[k] for k in range(1, n)]
    vo = make_odometry(backend, cl.K(), right_from_left, (cl.width, cl.height), config, cr.K())
    vo.reset(wheelodom_from_cam[0] if start is None else start)
    proj = ArmMaskProjector(robot) if mask_robot else None
    poses, lost, keyframes, spent = [], [], 0, 0.0
    for k in range(n):
        keep = None if proj is None else ~proj.project(states[k], left, 3)
        t0 = time.perf_counter()
        r = vo.track(float(ep.frames["timestamp"][k]), L[k], R[k], keep, motion_prior=priors[k])
        spent += time.perf_counter() - t0
        poses.append(r.odom_from_cam)
        lost.append(bool(r.tracking_lost))
        keyframes += bool(r.keyframe)
    return EpisodeTrack(np.stack(poses), np.asarray(lost, bool), keyframes, spent,
                        getattr(vo, "vetoed_frames", None))
