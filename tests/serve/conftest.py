"""Serving tests share one tiny trained run; torch runs on one thread (the cores are shared)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402
from tests.helpers.serve import tiny_run  # noqa: E402
from tests.helpers.torch_threads import one_torch_thread  # noqa: E402,F401  (autouse)


@pytest.fixture(scope="session")
def run(tmp_path_factory):
    torch.set_num_threads(1)
    return tiny_run(tmp_path_factory.mktemp("serve") / "run", variant="map-pose")
