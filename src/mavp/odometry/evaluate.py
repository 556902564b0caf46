"""Drift and speed of a visual odometry on a recorded episode. SIMULATION ONLY (ground truth).

The odometry runs over the episode's head stereo pair (robot masked out from the joint state)
and starts at the true first camera pose, so its trajectory and the true one share the first
frame. Drift: the final position error as a percentage of the distance the camera travelled
(and the largest error along the way); rotation drift in degrees. fps: tracking only (video
decoding and masking excluded). ``motion_prior`` (default): hand the VO the camera's motion
between frames from the recorded base odometry (``observation.odom_pose``) and the joint
state, as the runtime does (the base odometry, never the truth); False: purely visual.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mavp.data import Dataset
from mavp.data import features as F
from mavp.geometry import pose_error, transform_from_pose2d


def evaluate_odometry(dataset, episode: int, frames: int | None = None, backend: str = "stereo-klt",
                      config=None, mask_robot: bool = True, motion_prior: bool = True) -> dict[str, Any]:
    """Run ``backend`` over the first ``frames`` frames (None: all) of ``episode``."""
    from mavp.odometry.episode import track_episode
    from mavp.robot.cameras import stereo_cameras
    from mavp.robot.kinematics import RobotModel

    ds = dataset if isinstance(dataset, Dataset) else Dataset(dataset)
    gt = ds.ground_truth(episode)
    if gt is None:
        raise ValueError(f"{ds.root}: episode {episode} has no simulator ground truth; VO drift needs it")
    robot = RobotModel.from_dataset(ds)
    left, _ = stereo_cameras(ds.calibration)
    ep = ds.episode(episode)
    n = ep.length if frames is None else min(frames, ep.length)
    states = ep.frames[F.STATE][:n].astype(float)
    true = np.stack([transform_from_pose2d(gt[F.GT_BASE_POSE][k].astype(float)) @ robot.base_from_cam(states[k], left)
                     for k in range(n)])
    track = track_episode(ds, episode, n, backend, config, mask_robot, motion_prior, start=true[0])
    est, lost, keyframes, spent = track.odom_from_cam, int(track.lost.sum()), track.keyframes, track.seconds
    pos_err, rot_err = pose_error(est, true)
    dist = float(np.sum(np.linalg.norm(np.diff(true[:, :3, 3], axis=0), axis=1)))
    return {"schema": "mavp.vo_eval/1", "data": str(ds.root), "episode": episode, "frames": n, "backend": backend,
            "motion_prior": bool(motion_prior),
            "distance_m": dist, "final_position_error_cm": float(pos_err[-1] * 100),
            "max_position_error_cm": float(pos_err.max() * 100),
            "drift_pct": float(100 * pos_err[-1] / dist) if dist > 0 else None,
            "max_drift_pct": float(100 * pos_err.max() / dist) if dist > 0 else None,
            "final_rotation_error_deg": float(np.degrees(rot_err[-1])),
            "lost_frames": int(lost), "keyframes": int(keyframes),
            "vetoed_frames": track.vetoed_frames,  # lost frames whose step the prior ruled out
            "fps": float(n / spent) if spent > 0 else None, "ms_per_frame": float(1e3 * spent / n)}
