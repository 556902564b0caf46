"""Settings and session fixtures shared by the localisation and odometry tests.

Fixtures (registered for the whole suite by tests/conftest.py; the recording and the map are
made once per run, across pytest-xdist workers too: ``tests.helpers.once``): ``loc_dataset``,
two recorded demonstrations — $MAVP_LOCALISATION_TEST_DATA when that is set (read only),
otherwise recorded with the simulator; ``loc_map``, a small map built from the first;
``robot``, the dataset's ``RobotModel``.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("GLOG_minloglevel", "2")
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mavp.data import Dataset  # noqa: E402
from mavp.mapping import MapConfig, build_map  # noqa: E402  (mavp.mapping loads cv2 before pycolmap)
from tests.helpers.once import made_once  # noqa: E402

# A recorded dataset to reuse (read only; at least 2 episodes of TASK), or None: record one.
GATE = Path(os.environ["MAVP_LOCALISATION_TEST_DATA"]) if os.environ.get("MAVP_LOCALISATION_TEST_DATA") else None
TASK = "disassemble_and_deliver"
EPISODES = 2
MAP_EPISODES = (0,)   # the map; episode 1 is held out for queries, VO and relabelling
QUERY_EPISODE = 1


def small_config(**kw) -> MapConfig:
    """One demonstration x 8 stereo pairs (plus densification), one COLMAP thread."""
    base = dict(episodes=MAP_EPISODES, pairs_per_episode=8, num_threads=1, retrieval_top_k=4,
                verify_max_trials=1000)
    base.update(kw)
    return MapConfig(**base)


@pytest.fixture(scope="session")
def loc_dataset(tmp_path_factory) -> Dataset:
    if GATE is not None and (GATE / "meta" / "info.json").exists():
        ds = Dataset(GATE)
        if len(ds.episode_indices) >= EPISODES and ds.has_ground_truth(0):
            return ds
    from mavp.sim.record import record_dataset

    root = made_once(tmp_path_factory, "loc_data",
                     lambda d: record_dataset(TASK, EPISODES, d / "demo", seed=0, workers=1, progress=False))
    return Dataset(root / "demo")


@pytest.fixture(scope="session")
def loc_map(loc_dataset, tmp_path_factory) -> Path:
    from mavp.mapping import evaluate_reference_poses, load_map

    path = made_once(tmp_path_factory, "loc_maps",
                     lambda d: build_map(loc_dataset, d / "map", "full", small_config(), progress=False)) / "map"
    # SIMULATION ONLY: every test here measures against this map; say so when it is wrong.
    ev = evaluate_reference_poses(path, loc_dataset)
    assert ev.get("max_position_error_cm", np.inf) < 3.0, (
        f"the test map's reference cameras are off the truth: {ev}; quality: {load_map(path).quality}")
    return path


@pytest.fixture(scope="session")
def robot(loc_dataset):
    from mavp.robot.kinematics import RobotModel

    return RobotModel.from_dataset(loc_dataset)
