"""Mask metrics against the simulator's per-pixel segmentation. SIMULATION ONLY.

``SimSegmenter`` rebuilds the scene of a simulated dataset and re-renders, for a recorded frame,
which pixels show the robot, a moving object or the static scene; ``evaluate_masks`` scores a
map's arm and dynamic masks against it (q6, the mapping benchmark), and ``mavp calib check``
draws the robot's segmentation beside its projection (``mavp.robot.calib_check``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavp.data import features as F
from mavp.mapping.evaluate import rotation_angle_deg

SEG_STATIC, SEG_ROBOT, SEG_MOVING, SEG_DYNAMIC_STILL = 0, 1, 2, 3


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

        from mavp.sim.env import SimEnv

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
                rotation_angle_deg(np.swapaxes(R0, -1, -2) @ R) > self.moving_deg)
        cls = np.asarray(self.env.geom_class).astype(np.int32).copy()
        body_moving = dict(zip(self._dyn_bodies.tolist(), moving.tolist(), strict=True))
        for g in self._dyn_geoms:
            cls[g] = SEG_MOVING if body_moving[int(self.env.model.geom_bodyid[g])] \
                else SEG_DYNAMIC_STILL
        self._set_frame(frame)
        return self.env.rig.segmentation(self.env.data, camera, cls)

    def robot_mask(self, episode: int, frame: int, camera: str) -> np.ndarray:
        """(H, W) bool: where ``camera`` sees the robot at ``frame``."""
        return self.labels(episode, frame, camera, window_frames=0) == SEG_ROBOT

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


__all__ = ["SEG_DYNAMIC_STILL", "SEG_MOVING", "SEG_ROBOT", "SEG_STATIC", "PixelCounts", "SimSegmenter",
           "evaluate_masks"]
