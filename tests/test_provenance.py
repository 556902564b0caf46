"""The versions a manifest records are the installed ones, and a missing package is None."""

from __future__ import annotations

import cv2
import mujoco
import numpy as np
import pycolmap
import torch

from mavp import provenance


def test_dependency_versions_are_the_installed_ones():
    v = provenance.dependency_versions()
    assert v["mujoco"] == mujoco.__version__ and v["numpy"] == np.__version__
    assert v["torch"] == torch.__version__ and v["pycolmap"] == pycolmap.__version__
    assert v["opencv"].startswith(cv2.__version__)  # the wheel adds a build number: 5.1.0.95


def test_a_package_that_is_not_installed_is_none(monkeypatch):
    monkeypatch.setitem(provenance._DISTRIBUTIONS, "mujoco", ("no-such-distribution-mavp",))
    assert provenance.dependency_versions()["mujoco"] is None
