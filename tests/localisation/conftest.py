"""Shared fixtures: two recorded demonstrations and a small map built from the first.

The dataset is $MAVP_LOCALISATION_TEST_DATA when that is set (read only); otherwise two
demonstrations are recorded with the simulator.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("GLOG_minloglevel", "2")
import cv2  # noqa: E402  (before pycolmap: see mavp/mapping/__init__.py)
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from loc_data import EPISODES, GATE, TASK, small_config  # noqa: E402

from mavp.data import Dataset  # noqa: E402
from mavp.mapping import build_map  # noqa: E402

cv2.setNumThreads(1)


@pytest.fixture(scope="session")
def loc_dataset(tmp_path_factory) -> Dataset:
    if GATE is not None and (GATE / "meta" / "info.json").exists():
        ds = Dataset(GATE)
        if len(ds.episode_indices) >= EPISODES and ds.has_ground_truth(0):
            return ds
    from mavp.sim.record import record_dataset

    out = tmp_path_factory.mktemp("loc_data") / "demo"
    record_dataset(TASK, EPISODES, out, seed=0, workers=1, progress=False)
    return Dataset(out)


@pytest.fixture(scope="session")
def loc_map(loc_dataset, tmp_path_factory) -> Path:
    from mavp.mapping import evaluate_reference_poses, load_map

    out = tmp_path_factory.mktemp("loc_maps") / "map"
    path = build_map(loc_dataset, out, "full", small_config(), progress=False)
    # SIMULATION ONLY: every test here measures against this map; say so when it is wrong.
    ev = evaluate_reference_poses(path, loc_dataset)
    assert ev.get("max_position_error_cm", np.inf) < 3.0, (
        f"the test map's reference cameras are off the truth: {ev}; quality: {load_map(path).quality}")
    return path


@pytest.fixture(scope="session")
def robot(loc_dataset):
    from mavp.robot.kinematics import RobotModel

    return RobotModel.from_dataset(loc_dataset)
