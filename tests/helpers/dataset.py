"""Small synthetic episodes for the dataset tests: textured images, random vectors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mavp.data import DatasetWriter, stage_episode
from mavp.data.features import GT_BASE_POSE, GT_SIM_QPOS, GT_STEPS_DONE, VECTOR_FEATURES

FPS = 10.0
T = 20
CAMERAS = {"head_left": (48, 64), "head_right": (48, 64),
           "wrist_left": (24, 32), "wrist_right": (24, 32)}
CALIBRATION = {"head_left": {"fx": 50.0, "fy": 50.0, "cx": 32.0, "cy": 24.0},
               "stereo_baseline_m": 0.06}


def textured_images(t: int, height: int, width: int, seed: int) -> np.ndarray:
    """(t, H, W, 3) uint8: smooth colour noise plus a checkerboard, moving 1 px per frame."""
    rng = np.random.default_rng(seed)
    big_h, big_w = height + t + 8, width + t + 8
    smooth = cv2.resize(rng.random((6, 8, 3)).astype(np.float32), (big_w, big_h),
                        interpolation=cv2.INTER_CUBIC)
    yy, xx = np.mgrid[:big_h, :big_w]
    checker = (((yy // 4) + (xx // 4)) % 2).astype(np.float32)[..., None]
    texture = np.clip(40 + 150 * smooth + 50 * checker, 0, 255).astype(np.uint8)
    return np.stack([texture[i:i + height, i:i + width] for i in range(t)])


def make_episode(seed: int, t: int = T, ground_truth: bool = True) -> dict:
    """Keyword arguments of `DatasetWriter.add_episode` / `stage_episode`."""
    rng = np.random.default_rng(seed)
    frames = {key: rng.normal(size=(t, dim)).astype(np.float32)
              for key, (dim, _) in VECTOR_FEATURES.items()}
    images = {cam: textured_images(t, h, w, seed * 10 + k)
              for k, (cam, (h, w)) in enumerate(CAMERAS.items())}
    gt = None
    if ground_truth:
        gt = {GT_BASE_POSE: rng.normal(size=(t, 3)), GT_SIM_QPOS: rng.normal(size=(t, 25)),
              GT_STEPS_DONE: (rng.random((t, 3)) > 0.5).astype(np.uint8)}
    return {"frames": frames, "timestamps": np.arange(t) / FPS, "images": images,
            "task": "drawer_packing" if seed % 2 == 0 else "bag_packing",
            "success": seed % 3 != 1, "ground_truth": gt, "extra": {"seed": seed}}


def open_writer(root: Path, append: bool = False, **kwargs) -> DatasetWriter:
    return DatasetWriter(root, FPS, CAMERAS, VECTOR_FEATURES,
                         mavp_meta={"calibration": CALIBRATION, "sim": {"task": "test"}},
                         mavp_files={"robot.urdf": "<robot name='mavp'/>"},
                         append=append, **kwargs)


def write_dataset(root: Path, n: int) -> list[dict]:
    episodes = [make_episode(seed) for seed in range(n)]
    with open_writer(root) as writer:
        for episode in episodes:
            writer.add_episode(**episode)
    return episodes


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def stage_in_worker(staging_dir: str, seed: int):
    """Run in a spawned process: stage one episode, return the StagedEpisode."""
    return stage_episode(staging_dir, **make_episode(seed))


def record_then_die(root: str, committed: int) -> None:
    """Run in a spawned process: commit `committed` episodes, stage one more, move part of
    it into place as an unfinished commit would, then kill itself (no cleanup runs)."""
    import os
    import signal

    from mavp.data.layout import video_relpath

    writer = open_writer(Path(root), append=True)
    for seed in range(committed):
        writer.add_episode(**make_episode(seed))
    staged = stage_episode(writer.staging_dir, **make_episode(committed))
    half = Path(root) / video_relpath(committed, "observation.images.head_left")
    half.parent.mkdir(parents=True, exist_ok=True)
    os.replace(staged.video_files["head_left"], half)
    (Path(root) / "meta" / "info.json.tmp-999-dead").write_text('{"trunc')
    os.kill(os.getpid(), signal.SIGKILL)
