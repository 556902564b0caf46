"""Evaluation of a map's reference poses against simulator ground truth. SIMULATION ONLY.

Nothing in the map-building pipeline calls this module. It reads the ground truth that a
simulated dataset records (``meta/mavp/ground_truth``) and nothing of the simulator itself; the
mask metrics, which re-render the simulator's segmentation, are ``mavp.eval.segmentation``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from mavp.data import features as F
from mavp.geometry import transform_from_pose2d, umeyama


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) of (..., 3, 3) rotations."""
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def ground_truth_world_from_cam(dataset, ref: dict[str, Any], gt_cache: dict) -> np.ndarray:
    """SIMULATION ONLY: the reference camera's true pose in the simulator's world frame,
    world_from_base (true planar base pose, base_link on the floor) @ base_from_cam (FK)."""
    ep = ref["episode"]
    if ep not in gt_cache:
        gt = dataset.ground_truth(ep)
        if gt is None or F.GT_BASE_POSE not in gt:
            raise ValueError(f"{dataset.root}: episode {ep} has no simulator ground truth; "
                             "reference-pose evaluation is for simulated data only")
        gt_cache[ep] = gt
    pose = gt_cache[ep][F.GT_BASE_POSE][ref["frame"]].astype(float)
    return transform_from_pose2d(pose) @ np.asarray(ref["base_from_cam"])


def evaluate_reference_poses(map_, dataset, world_from_cam: Mapping[str, np.ndarray] | None = None
                             ) -> dict[str, Any]:
    """SIMULATION ONLY. Reference-camera pose errors of a loaded map against ground truth.

    The registered reference cameras' centres are aligned to the true ones by Sim(3) (scale
    error = |s - 1|, s the metres of truth per map metre) and by SE(3) (position errors, the
    map's own metric scale kept); rotation errors after the best rotation of the camera
    orientations (and, for comparison, after the position fit's rotation). ``map_``: a
    ``Map`` (``load_map``) or its path. ``world_from_cam``: image name -> (4, 4) camera pose
    of another reconstruction of the map's reference images (e.g. COLMAP's stock pipeline), to
    measure in place of the map's own. Returns JSON-ready figures (cm, deg, percent)."""
    from mavp.mapping.mapfile import Map, load_map

    m = map_ if isinstance(map_, Map) else load_map(map_)
    gt_cache: dict = {}
    est, true = [], []
    for ref in m.references["images"]:
        map_from_cam = m.map_from_cam(ref["name"]) if world_from_cam is None else world_from_cam.get(ref["name"])
        if map_from_cam is None:
            continue
        est.append(map_from_cam)
        true.append(ground_truth_world_from_cam(dataset, ref, gt_cache))
    out: dict[str, Any] = {"registered": len(est), "selected": len(m.references["images"])}
    if len(est) < 3:
        out["error"] = "fewer than 3 registered reference images"
        return out
    est, true = np.stack(est), np.stack(true)
    R_s, t_s, s = umeyama(est[:, :3, 3], true[:, :3, 3], with_scale=True)
    R, t, _ = umeyama(est[:, :3, 3], true[:, :3, 3], with_scale=False)
    pos_err = np.linalg.norm(est[:, :3, 3] @ R.T + t - true[:, :3, 3], axis=1)
    pos_err_sim = np.linalg.norm(s * est[:, :3, 3] @ R_s.T + t_s - true[:, :3, 3], axis=1)
    # Rotation errors after the rotation that best aligns the camera orientations (chordal
    # mean of R_true R_map^T): the camera centres lie nearly in one horizontal plane, so the
    # position fit leaves the tilt uncertain by a few tenths of a degree.
    M = np.einsum("nij,nkj->ik", true[:, :3, :3], est[:, :3, :3])
    U, _, Vt = np.linalg.svd(M)
    R_rot = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    rot_err = rotation_angle_deg(np.swapaxes(true[:, :3, :3], -1, -2) @ R_rot @ est[:, :3, :3])
    rot_err_pos = rotation_angle_deg(np.swapaxes(true[:, :3, :3], -1, -2) @ R @ est[:, :3, :3])
    # Gravity: the map's z axis against the world's (both floor normals, z up).
    gravity_deg = float(np.degrees(np.arccos(np.clip(R_rot[2, 2], -1.0, 1.0))))
    out.update({
        "median_position_error_cm": float(np.median(pos_err) * 100),
        "max_position_error_cm": float(pos_err.max() * 100),
        "median_rotation_error_deg": float(np.median(rot_err)),
        "max_rotation_error_deg": float(rot_err.max()),
        "median_rotation_error_position_fit_deg": float(np.median(rot_err_pos)),
        "median_position_error_sim3_cm": float(np.median(pos_err_sim) * 100),
        "scale": float(s),
        "scale_error_pct": float(abs(s - 1.0) * 100),
        "gravity_error_deg": gravity_deg,
    })
    return out


__all__ = ["evaluate_reference_poses", "ground_truth_world_from_cam", "rotation_angle_deg"]
