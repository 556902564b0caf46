"""The map folder: where every stage writes, and the markers that let a rerun skip finished work.

```
MAP/
  meta.json                  format, build config, quality, timings, checksums (docs/contract.md)
  references.json            the sampled reference images: episode, frame, state, base_from_cam
  images/{left,right}/*.png  reference images (the COLMAP image folder)
  masks/arm/...              A: 255 where the projected robot covers the pixel
  masks/dynamic/...          D: 255 where the scene moves
  masks/keep/...             M = (1 - A)(1 - D): 255 where features may be used (Eq. 1)
  features.npz               keypoints / descriptors / scores per reference image
  global_descriptors.npz     bag-of-words vocabulary, idf weights and one vector per image
  pairs.txt, pairs.json      the image pairs that were matched, and why each was chosen
  database.db                COLMAP database: cameras, rig, keypoints, matches, verification
  sparse/                    the selected COLMAP model (cameras/images/points3D/rigs/frames.bin)
  stages/<stage>.json        stage markers: the settings a stage ran with and its time
```
Image names are ``left/e0003_f00042.png``: the stereo role as a folder, so that COLMAP's rig
configuration pairs the left and right image of one time step by their shared file name.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mavp.integrity import sha256_file  # noqa: F401  (re-exported: map files are hashed with it)

REFERENCES = "references.json"
META = "meta.json"
FEATURES = "features.npz"
GLOBAL_DESCRIPTORS = "global_descriptors.npz"
PAIRS = "pairs.txt"
PAIRS_INFO = "pairs.json"
DATABASE = "database.db"
SPARSE = "sparse"
STEREO_ROLES = ("left", "right")


def image_name(role: str, episode: int, frame: int) -> str:
    return f"{role}/e{episode:04d}_f{frame:05d}.png"


def write_json(path: Path, obj: Any) -> None:
    """Write JSON atomically (temporary name, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=False) + "\n")
    os.replace(tmp, path)


def write_mask(path: Path, mask: np.ndarray) -> None:
    """(H, W) bool -> 8-bit PNG, 255 where True."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    if not cv2.imwrite(str(tmp), np.where(mask, 255, 0).astype(np.uint8)):
        raise OSError(f"{path}: could not write the mask")
    os.replace(tmp, path)


def read_mask(path: Path) -> np.ndarray:
    """8-bit PNG -> (H, W) bool (True where > 127)."""
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise FileNotFoundError(f"{path}: mask is missing or unreadable")
    return m > 127


def write_image(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{path}: could not write the image")
    os.replace(tmp, path)


def read_image(path: Path) -> np.ndarray:
    """PNG -> (H, W, 3) uint8 RGB."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"{path}: image is missing or unreadable")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def settings_key(settings: dict[str, Any]) -> str:
    text = json.dumps(settings, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class MapLayout:
    """Paths inside one map folder."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    # files
    @property
    def meta_path(self) -> Path:
        return self.root / META

    @property
    def references_path(self) -> Path:
        return self.root / REFERENCES

    @property
    def image_dir(self) -> Path:
        return self.root / "images"

    @property
    def arm_mask_dir(self) -> Path:
        return self.root / "masks" / "arm"

    @property
    def dynamic_mask_dir(self) -> Path:
        return self.root / "masks" / "dynamic"

    @property
    def keep_mask_dir(self) -> Path:
        return self.root / "masks" / "keep"

    @property
    def features_path(self) -> Path:
        return self.root / FEATURES

    @property
    def global_descriptors_path(self) -> Path:
        return self.root / GLOBAL_DESCRIPTORS

    @property
    def pairs_path(self) -> Path:
        return self.root / PAIRS

    @property
    def pairs_info_path(self) -> Path:
        return self.root / PAIRS_INFO

    @property
    def database_path(self) -> Path:
        return self.root / DATABASE

    @property
    def sparse_dir(self) -> Path:
        return self.root / SPARSE

    @property
    def stage_dir(self) -> Path:
        return self.root / "stages"

    def image_path(self, name: str) -> Path:
        return self.image_dir / name

    def arm_mask_path(self, name: str) -> Path:
        return self.arm_mask_dir / name

    def dynamic_mask_path(self, name: str) -> Path:
        return self.dynamic_mask_dir / name

    def keep_mask_path(self, name: str) -> Path:
        return self.keep_mask_dir / name

    def read_references(self) -> dict[str, Any]:
        try:
            return json.loads(self.references_path.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"{self.references_path}: missing (run the sampling "
                                    "stage first)") from None

    # stage markers
    def marker_path(self, stage: str) -> Path:
        return self.stage_dir / f"{stage}.json"

    def read_marker(self, stage: str) -> dict[str, Any] | None:
        try:
            return json.loads(self.marker_path(stage).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None


def run_stage(layout: MapLayout, stage: str, settings: dict[str, Any], outputs: list[Path],
              fn: Callable[[], Any], log: Callable[[str], None] | None = None) -> float:
    """Run ``fn`` unless the stage already finished with the same ``settings``.

    The marker is written before ``fn`` runs (finished: false) and again after: a rerun with
    the same settings resumes an interrupted stage (stages skip files they already wrote); a
    rerun with other settings first removes the stage's ``outputs``. Returns the stage's time
    in seconds (the recorded time when it was skipped); the marker also records the process
    CPU time (all threads), which stays comparable when other work shares the cores."""
    key = settings_key(settings)
    marker = layout.read_marker(stage)
    if marker and marker.get("key") == key and marker.get("finished"):
        if all(p.exists() for p in outputs):
            if log:
                log(f"{stage}: finished before with the same settings, skipped")
            return float(marker.get("seconds", 0.0))
    if not (marker and marker.get("key") == key):
        for p in outputs:
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    write_json(layout.marker_path(stage), {"stage": stage, "key": key, "settings": settings,
                                           "finished": False})
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    write_json(layout.marker_path(stage), {"stage": stage, "key": key, "settings": settings,
                                           "finished": True, "seconds": round(seconds, 3),
                                           "cpu_seconds": round(cpu, 3)})
    return seconds
