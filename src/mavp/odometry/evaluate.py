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

import time
from typing import Any

import numpy as np

from mavp.data import Dataset
from mavp.data import features as F
from mavp.geometry import invert, pose_error, transform_from_pose2d


def evaluate_odometry(dataset, episode: int, frames: int | None = None, backend: str = "stereo-klt",
                      config=None, mask_robot: bool = True, motion_prior: bool = True) -> dict[str, Any]:
    """Run ``backend`` over the first ``frames`` frames (None: all) of ``episode``."""
    from mavp.mapping.arm_masks import ArmMaskProjector
    from mavp.mapping.kinematics import RobotModel
    from mavp.mapping.sampling import stereo_cameras
    from mavp.odometry import make_odometry

    ds = dataset if isinstance(dataset, Dataset) else Dataset(dataset)
    gt = ds.ground_truth(episode)
    if gt is None:
        raise ValueError(f"{ds.root}: episode {episode} has no simulator ground truth; VO drift needs it")
    robot = RobotModel.from_dataset(ds)
    left, right = stereo_cameras(ds.calibration)
    cl, cr = robot.camera(left), robot.camera(right)
    right_from_left = np.linalg.inv(cr.link_from_cam) @ cl.link_from_cam
    ep = ds.episode(episode)
    n = ep.length if frames is None else min(frames, ep.length)
    idx = np.arange(n)
    L, R = ds.images(episode, left, frames=idx), ds.images(episode, right, frames=idx)
    states = ep.frames[F.STATE][:n].astype(float)
    base_from_cam = [robot.base_from_cam(states[k], left) for k in range(n)]
    true = np.stack([transform_from_pose2d(gt[F.GT_BASE_POSE][k].astype(float)) @ base_from_cam[k] for k in range(n)])
    # the motion prior: the camera's motion between frames by the recorded base odometry (never the truth)
    priors: list[np.ndarray | None] = [None] * n
    if motion_prior:
        wheelodom_from_cam = [transform_from_pose2d(ep.frames[F.ODOM_POSE][k].astype(float)) @ base_from_cam[k]
                              for k in range(n)]
        priors[1:] = [invert(wheelodom_from_cam[k - 1]) @ wheelodom_from_cam[k] for k in range(1, n)]
    vo = make_odometry(backend, cl.K(), right_from_left, (cl.width, cl.height), config, cr.K())
    vo.reset(true[0])
    proj = ArmMaskProjector(robot) if mask_robot else None
    est, lost, keyframes, spent = [], 0, 0, 0.0
    for k in range(n):
        keep = None if proj is None else ~proj.project(states[k], left, 3)
        t0 = time.perf_counter()
        r = vo.track(float(ep.frames["timestamp"][k]), L[k], R[k], keep, motion_prior=priors[k])
        spent += time.perf_counter() - t0
        est.append(r.odom_from_cam)
        lost += r.tracking_lost
        keyframes += r.keyframe
    est = np.stack(est)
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
            "vetoed_frames": getattr(vo, "vetoed_frames", None),  # lost frames whose step the prior ruled out
            "fps": float(n / spent) if spent > 0 else None, "ms_per_frame": float(1e3 * spent / n)}
