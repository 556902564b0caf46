"""Evaluation of a map against simulator ground truth. SIMULATION ONLY.

Nothing in the map-building pipeline calls this module. It reads the dataset's simulator
ground truth (``meta/mavp/ground_truth``) and, for the mask metrics, re-renders the simulator's
per-pixel segmentation (``sim_segmentation``): the one place in ``mavp.mapping`` that imports
``mavp.sim``, lazily and for evaluation only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavp.data import features as F
from mavp.geometry import transform_from_pose2d, umeyama

SEG_STATIC, SEG_ROBOT, SEG_MOVING, SEG_DYNAMIC_STILL = 0, 1, 2, 3


def _angle_deg(R: np.ndarray) -> np.ndarray:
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


def evaluate_reference_poses(map_, dataset) -> dict[str, Any]:
    """SIMULATION ONLY. Reference-camera pose errors of a loaded map against ground truth.

    The registered reference cameras' centres are aligned to the true ones by Sim(3) (scale
    error = |s - 1|, s the metres of truth per map metre) and by SE(3) (position errors, the
    map's own metric scale kept); rotation errors after the best rotation of the camera
    orientations (and, for comparison, after the position fit's rotation). ``map_``: a
    ``Map`` (``load_map``) or its path. Returns JSON-ready figures (cm, deg, percent)."""
    from mavp.mapping.mapfile import Map, load_map

    m = map_ if isinstance(map_, Map) else load_map(map_)
    gt_cache: dict = {}
    est, true = [], []
    for ref in m.references["images"]:
        map_from_cam = m.map_from_cam(ref["name"])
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
    rot_err = _angle_deg(np.swapaxes(true[:, :3, :3], -1, -2) @ R_rot @ est[:, :3, :3])
    rot_err_pos = _angle_deg(np.swapaxes(true[:, :3, :3], -1, -2) @ R @ est[:, :3, :3])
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


# --- masks -------------------------------------------------------------------------------

def mask_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    union = np.logical_or(pred, truth).sum()
    return float(np.logical_and(pred, truth).sum() / union) if union else 1.0


@dataclass
class PixelCounts:
    """Accumulated confusion counts of a binary mask against a binary truth."""

    tp: int = 0
    fp: int = 0
    fn: int = 0

    def add(self, pred: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None):
        if valid is None:
            valid = np.ones(pred.shape, bool)
        self.tp += int((pred & truth & valid).sum())
        self.fp += int((pred & ~truth & valid).sum())
        self.fn += int((~pred & truth & valid).sum())

    @property
    def recall(self) -> float | None:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else None

    @property
    def precision(self) -> float | None:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else None

    @property
    def iou(self) -> float | None:
        d = self.tp + self.fp + self.fn
        return self.tp / d if d else None


class SimSegmenter:
    """SIMULATION ONLY: re-renders the simulator's per-pixel classes for recorded frames.

    Classes: 0 static scene, 1 robot, 2 dynamic object moving at that frame (its body moved
    more than ``moving_m`` or ``moving_deg`` within +-``window_frames``), 3 dynamic object
    standing still. The scene is rebuilt from the dataset's recorded simulator parameters."""

    def __init__(self, dataset, task: str | None = None, moving_m: float = 0.01,
                 moving_deg: float = 2.0):
        import os

        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        from mavp.sim.env import SimEnv  # evaluation only (module docstring)

        sim = dataset.mavp_meta("sim") or {}
        task = task or sim.get("task") or dataset.tasks[0]
        self._mj = mujoco
        self.env = SimEnv(task, params=sim.get("params"), render=True)
        self.dataset = dataset
        self.moving_m, self.moving_deg = moving_m, moving_deg
        m = self.env.model
        cls = np.asarray(self.env.geom_class)
        self._dyn_geoms = np.where(cls == 2)[0]
        self._dyn_bodies = np.unique(m.geom_bodyid[self._dyn_geoms])
        self._episode: int | None = None
        self._qpos = np.zeros((0, 0))
        self._times = np.zeros(0)

    def _load(self, episode: int) -> None:
        if episode == self._episode:
            return
        gt = self.dataset.ground_truth(episode)
        if gt is None:
            raise ValueError(f"episode {episode} has no simulator ground truth")
        seed = self.dataset.episode(episode).extra.get("seed")
        # Task state that qpos does not hold (mocap content such as a conveyor belt) is
        # derived from the episode's seed: replay the reset, then the task's clock per frame.
        self.env.reset(seed=seed)
        self._qpos = gt[F.GT_SIM_QPOS]
        self._times = self.dataset.episode(episode).frames["timestamp"]
        self._episode = episode

    def _set_frame(self, frame: int) -> None:
        env = self.env
        env.data.qpos[:] = self._qpos[frame]
        env.time = float(self._times[frame])
        env.task.before_physics(env, 0.0)  # moves kinematic (mocap) content to env.time
        env.data.qpos[:] = self._qpos[frame]
        self._mj.mj_forward(env.model, env.data)

    def _poses(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        self._set_frame(frame)
        d = self.env.data
        b = self._dyn_bodies
        return d.xpos[b].copy(), d.xmat[b].reshape(-1, 3, 3).copy()

    def labels(self, episode: int, frame: int, camera: str, window_frames: int) -> np.ndarray:
        """(H, W) uint8 classes (see the class docstring) of ``camera`` at ``frame``."""
        self._load(episode)
        T = len(self._qpos)
        moving = np.zeros(len(self._dyn_bodies), bool)
        p0, R0 = self._poses(frame)
        for n in range(max(0, frame - window_frames), min(T, frame + window_frames + 1)):
            if n == frame:
                continue
            p, R = self._poses(n)
            moving |= (np.linalg.norm(p - p0, axis=1) > self.moving_m) | (
                _angle_deg(np.swapaxes(R0, -1, -2) @ R) > self.moving_deg)
        cls = np.asarray(self.env.geom_class).astype(np.int32).copy()
        body_moving = dict(zip(self._dyn_bodies.tolist(), moving.tolist(), strict=True))
        for g in self._dyn_geoms:
            cls[g] = SEG_MOVING if body_moving[int(self.env.model.geom_bodyid[g])] \
                else SEG_DYNAMIC_STILL
        self._set_frame(frame)
        return self.env.rig.segmentation(self.env.data, camera, cls)

    def close(self) -> None:
        self.env.close()


def evaluate_masks(map_, dataset, window_frames: int | None = None,
                   max_images: int | None = None) -> dict[str, Any]:
    """SIMULATION ONLY. Arm-mask IoU and dynamic-mask recall / precision of a map's masks
    against re-rendered simulator segmentation.

    arm: IoU of A (as stored, dilated) and of A undilated (re-projected) with the robot pixels.
    dynamic: D against moving-object pixels (class 2), robot pixels excluded from the count
    (they are masked by A); ``combined``: A or D against the same truth, the mask that the
    features actually avoid. Both over the map's reference images (or the first
    ``max_images``)."""
    from mavp.mapping.layout import read_mask
    from mavp.mapping.mapfile import Map, load_map
    from mavp.robot.kinematics import RobotModel
    from mavp.robot.projection import ArmMaskProjector

    m = map_ if isinstance(map_, Map) else load_map(map_)
    cfg = m.meta["build_config"]
    window = window_frames if window_frames is not None else int(cfg["dynamic_gap_frames"])
    refs = m.references["images"][:max_images] if max_images else m.references["images"]
    model = RobotModel.from_dataset(dataset)
    projector = ArmMaskProjector(model)
    seg = SimSegmenter(dataset)
    arm_iou, arm_iou_raw = PixelCounts(), PixelCounts()
    dyn, comb = PixelCounts(), PixelCounts()
    moving_px = 0
    try:
        for r in refs:
            labels = seg.labels(r["episode"], r["frame"], r["camera"], window)
            robot = labels == SEG_ROBOT
            moving = labels == SEG_MOVING
            moving_px += int(moving.sum())
            A = read_mask(m.layout.arm_mask_path(r["name"]))
            arm_iou.add(A, robot)
            arm_iou_raw.add(projector.project(np.asarray(r["state"]), r["camera"], 0), robot)
            dpath = m.layout.dynamic_mask_path(r["name"])
            if dpath.exists():
                D = read_mask(dpath)
                dyn.add(D, moving, valid=~robot)
                comb.add(D | A, moving, valid=~robot)
    finally:
        seg.close()
    return {"images": len(refs), "window_frames": window, "moving_pixels": moving_px,
            "arm_mask_iou": arm_iou.iou, "arm_mask_iou_undilated": arm_iou_raw.iou,
            "dynamic_recall": dyn.recall, "dynamic_precision": dyn.precision,
            "combined_recall": comb.recall, "combined_precision": comb.precision}


__all__ = ["PixelCounts", "SimSegmenter", "evaluate_masks", "evaluate_reference_poses",
           "ground_truth_world_from_cam", "mask_iou"]
