"""What a result was measured with: the machine and the versions of the dependencies whose
releases move mavp's figures (rendering, features, reconstruction, training). Every manifest
and benchmark JSON records both (docs/dependencies.md)."""

from __future__ import annotations

import os
import platform
from importlib import metadata

# package (as a result names it) -> the distributions that provide it, in order of preference
_DISTRIBUTIONS = {
    "mujoco": ("mujoco",),
    "opencv": ("opencv-python-headless", "opencv-python", "opencv-contrib-python-headless",
               "opencv-contrib-python"),
    "pycolmap": ("pycolmap", "pycolmap-cuda12", "pycolmap-cuda"),
    "torch": ("torch",),
    "numpy": ("numpy",),
}


def dependency_versions() -> dict[str, str | None]:
    """``{"mujoco": "4.1.0", "opencv": "5.1.0.95", ...}`` from the installed distributions (none
    is imported); None for one that is not installed."""
    out: dict[str, str | None] = {"mavp": _version("mavp"), "python": platform.python_version()}
    for name, dists in _DISTRIBUTIONS.items():
        out[name] = next((v for v in map(_version, dists) if v is not None), None)
    return out


def machine_info() -> dict:
    """The host a measurement ran on: node name, platform, processor, CPU count."""
    return {"node": platform.node(), "platform": platform.platform(), "processor": _cpu_model(),
            "python": platform.python_version(), "cpus": os.cpu_count()}


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
