"""Shared fixtures: a small recorded dataset and one small map built from it (once per run,
across pytest-xdist workers too: ``tests.helpers.once``).

The dataset is $MAVP_MAPPING_TEST_DATA when that is set (read only); otherwise the two
demonstrations the localisation tests record (``loc_dataset``, tests/helpers/localisation.py).
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("GLOG_minloglevel", "2")
import cv2  # noqa: E402,F401  (before pycolmap: see mavp/mapping/__init__.py)
import pytest  # noqa: E402
from tests.helpers.mapping import EPISODES, GATE, TASK, small_config  # noqa: E402
from tests.helpers.once import made_once  # noqa: E402

from mavp.data import Dataset  # noqa: E402
from mavp.mapping import build_map  # noqa: E402


@pytest.fixture(scope="session")
def dataset(request) -> Dataset:
    if GATE is not None and (GATE / "meta" / "info.json").exists():
        ds = Dataset(GATE)
        if all(e in ds.episode_indices for e in EPISODES) and ds.has_ground_truth(0):
            return ds
    # the localisation tests' recording is these demos (same task, seed and episodes): not twice
    from tests.helpers import localisation as loc

    assert (loc.TASK, loc.EPISODES) == (TASK, len(EPISODES)), "the shared recording no longer fits"
    return request.getfixturevalue("loc_dataset")


@pytest.fixture(scope="session")
def full_map(dataset, tmp_path_factory) -> Path:
    return made_once(tmp_path_factory, "maps",
                     lambda d: build_map(dataset, d / "full", "full", small_config(), progress=False)) / "full"
