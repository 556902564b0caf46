"""Shared fixtures: a small recorded dataset and one small map built from it.

The dataset is $MAVP_MAPPING_TEST_DATA when that is set (read only); otherwise two
demonstrations are recorded with the simulator (about a minute).
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("GLOG_minloglevel", "2")
import cv2  # noqa: E402,F401  (before pycolmap: see mavp/mapping/__init__.py)
import pytest  # noqa: E402
from tests.helpers.mapping import EPISODES, GATE, TASK, small_config  # noqa: E402

from mavp.data import Dataset  # noqa: E402
from mavp.mapping import build_map  # noqa: E402


@pytest.fixture(scope="session")
def dataset(tmp_path_factory) -> Dataset:
    if GATE is not None and (GATE / "meta" / "info.json").exists():
        ds = Dataset(GATE)
        if all(e in ds.episode_indices for e in EPISODES) and ds.has_ground_truth(0):
            return ds
    from mavp.sim.record import record_dataset

    out = tmp_path_factory.mktemp("mapping_data") / "demo"
    record_dataset(TASK, len(EPISODES), out, seed=0, workers=1, progress=False)
    return Dataset(out)


@pytest.fixture(scope="session")
def full_map(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("maps") / "full"
    return build_map(dataset, out, "full", small_config(), progress=False)
