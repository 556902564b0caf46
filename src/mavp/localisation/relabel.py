"""Relabelling demonstrations into the map frame (``mavp relabel``).

``relabel_ground_truth`` is the early gate's stand-in for map localisation: SIMULATION ONLY,
it copies the simulator's true base pose into ``observation.base_pose_map`` (the map frame is
then the simulator's world frame) and marks the dataset's ``meta/mavp/map.json`` with
``source: simulator-ground-truth`` so that no result can pass it off as localised.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mavp.data import Dataset, DatasetError, derive_dataset
from mavp.data import features as F

GROUND_TRUTH_SOURCE = "simulator-ground-truth"


def relabel_ground_truth(data: str | Path, out: str | Path) -> Path:
    src = Dataset(data)
    new = {}
    for i in src.episode_indices:
        gt = src.ground_truth(i)
        if gt is None or F.GT_BASE_POSE not in gt:
            raise DatasetError(f"{src.root}: episode {i} has no simulator ground truth "
                               f"({F.GT_BASE_POSE}); relabel a real dataset with --map MAP")
        new[i] = {F.BASE_POSE_MAP: np.asarray(gt[F.GT_BASE_POSE], np.float32)}
    meta = {"map": {"source": GROUND_TRUTH_SOURCE, "path": None, "sha256": None},
            "localisation_noise": None}
    meta = {k: v for k, v in meta.items() if v is not None}
    return derive_dataset(src, out, new, {F.BASE_POSE_MAP: (3, F.POSE_NAMES)}, mavp_meta=meta)
