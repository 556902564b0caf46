"""``mavp calib check``: the robot model drawn over recorded images, to see at once whether the
calibration and the kinematics agree.

For a few frames of each episode the robot's visual primitives are projected (``projection``,
from the recorded joint state, the URDF and the calibration, exactly as the mapping stage masks
the arm) and drawn over the head images: the projected robot tinted green with a red outline.
On simulated data (episodes with ground truth) the simulator's own robot segmentation, given by
the caller (``mavp.eval.segmentation.SimSegmenter``), is drawn as a blue outline and the IoU of
projection and segmentation is reported (SIMULATION ONLY).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from mavp.data import Dataset
from mavp.data import features as F
from mavp.robot.kinematics import RobotModel
from mavp.robot.projection import ArmMaskProjector, mask_iou

SCHEMA = "mavp.calib_check/1"
_MIN_WIDTH = 320  # small images are enlarged (nearest neighbour) so the outline stays visible


class RobotSegmenter(Protocol):
    """SIMULATION ONLY: where a camera saw the robot in a recorded frame, by the simulator."""

    def robot_mask(self, episode: int, frame: int, camera: str) -> np.ndarray:
        """(H, W) bool, True on the robot's pixels."""
        ...

    def close(self) -> None: ...


def overlay(image: np.ndarray, mask: np.ndarray, truth: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) RGB: robot pixels tinted green, the projection's outline red, the truth's blue."""
    scale = max(1, int(np.ceil(_MIN_WIDTH / image.shape[1])))
    size = (image.shape[1] * scale, image.shape[0] * scale)

    def up(a):
        return cv2.resize(a, size, interpolation=cv2.INTER_NEAREST)

    out = up(image).astype(np.float32)
    m = up(mask.astype(np.uint8))
    out[m > 0] = 0.6 * out[m > 0] + 0.4 * np.array([0, 255, 0])
    out = out.astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, (255, 0, 0), 1)
    if truth is not None:
        contours, _ = cv2.findContours(up(truth.astype(np.uint8)), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, (0, 96, 255), 1)
    return out


def calib_check(data: str | Path, out: str | Path, episodes: list[int] | None = None, frames: int = 4,
                cameras: tuple[str, ...] = (F.HEAD_LEFT, F.HEAD_RIGHT),
                segmenter: Callable[[Dataset], RobotSegmenter] | None = None) -> dict[str, Any]:
    """Write OUT/episode_XXXXXX.png (rows: cameras, columns: frames) and OUT/calib_check.json;
    returns the report. ``segmenter``: SIMULATION ONLY, made from the dataset where it was
    simulated and has ground truth (``mavp.eval.segmentation.SimSegmenter``), to compare with the
    simulator's segmentation; None: no comparison. ``out`` must be new, empty, or an earlier
    check's folder (calib_check.json)."""
    from mavp.io_safety import claim_output_dir

    out = claim_output_dir(out, lambda p: (p / "calib_check.json").is_file(), "calibration check (calib_check.json)")
    ds = Dataset(data)
    out.mkdir(parents=True, exist_ok=True)
    model = RobotModel.from_dataset(ds)
    projector = ArmMaskProjector(model)
    missing = [c for c in cameras if c not in ds.cameras]
    if missing:
        raise ValueError(f"{ds.root}: no camera {missing} (cameras: {ds.cameras})")
    chosen = ds.episode_indices if episodes is None else episodes
    truth_of = None
    if segmenter is not None and any(ds.has_ground_truth(e) for e in chosen) and ds.mavp_meta("sim") is not None:
        truth_of = segmenter(ds)
    per_image, pngs = [], []
    try:
        for e in chosen:
            ep = ds.episode(e)
            idx = np.unique(np.linspace(0, ep.length - 1, min(frames, ep.length)).round().astype(int))
            rows = []
            for cam in cameras:
                images = ds.images(e, cam, frames=idx)
                tiles = []
                for image, t in zip(images, idx.tolist(), strict=True):
                    mask = projector.project(ep.frames[F.STATE][t], cam)
                    entry: dict[str, Any] = {"episode": e, "frame": t, "camera": cam,
                                             "robot_fraction": round(float(mask.mean()), 4)}
                    truth = None
                    if truth_of is not None and ds.has_ground_truth(e):
                        truth = truth_of.robot_mask(e, t, cam)
                        entry["iou"] = round(mask_iou(mask, truth), 4)
                    per_image.append(entry)
                    tiles.append(overlay(image, mask, truth))
                rows.append(np.concatenate(tiles, axis=1))
            png = out / f"episode_{e:06d}.png"
            cv2.imwrite(str(png), cv2.cvtColor(np.concatenate(rows, axis=0), cv2.COLOR_RGB2BGR))
            pngs.append(str(png))
    finally:
        if truth_of is not None:
            truth_of.close()
    ious = [p["iou"] for p in per_image if "iou" in p]
    report = {"schema": SCHEMA, "data": str(ds.root), "out": str(out), "cameras": list(cameras),
              "images": pngs, "frames_checked": len(per_image),
              "mean_iou": round(float(np.mean(ious)), 4) if ious else None,
              "min_iou": round(float(np.min(ious)), 4) if ious else None,
              "legend": {"green": "projected robot model", "red": "its outline",
                         "blue": "simulator robot segmentation (simulated data only)"},
              "per_image": per_image}
    (out / "calib_check.json").write_text(json.dumps(report, indent=2))
    return report
