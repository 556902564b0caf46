"""Fixtures of the issue-30 tests: a synthetic dataset, a tiny run, one simulated recording."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("GLOG_minloglevel", "2")
import cv2  # noqa: E402,F401  (before pycolmap: see mavp/mapping/__init__.py)
import pytest  # noqa: E402
from tests.helpers.safety import tiny_run, write_dataset  # noqa: E402
from tests.helpers.torch_threads import one_torch_thread  # noqa: E402,F401  (autouse)


@pytest.fixture(scope="session")
def synthetic(tmp_path_factory):
    """Three synthetic episodes (read only: copy it to damage it)."""
    return write_dataset(tmp_path_factory.mktemp("synthetic") / "data")


@pytest.fixture(scope="session")
def run(synthetic, tmp_path_factory):
    """A run trained for two steps on ``synthetic`` (read only)."""
    return tiny_run(synthetic, tmp_path_factory.mktemp("run") / "run")


@pytest.fixture(scope="session")
def recording(tmp_path_factory):
    """One simulated demonstration (about 20 s; read only: copy it to extend it)."""
    from mavp.sim.record import record_dataset

    return record_dataset("disassemble_and_deliver", 1, tmp_path_factory.mktemp("rec") / "data", seed=0, workers=1,
                          progress=False)
