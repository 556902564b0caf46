"""Session fixtures made once per test run, also when pytest-xdist runs the suite in several
worker processes (``scripts/test.sh`` does: ``-n auto --dist loadfile``).

Each xdist worker has its own session, so a plain session fixture would record the same demos
or build the same map once per worker. ``made_once`` builds into a folder beside the workers'
temporary folders under a file lock: the first worker to ask builds it, the others wait and
reuse it. Without xdist it is an ordinary folder of this session. A build that fails leaves no
"done" marker, so the next worker to ask tries again (and fails with its own error).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

from filelock import FileLock


def made_once(tmp_path_factory, name: str, build: Callable[[Path], object]) -> Path:
    """The folder ``name``, filled by ``build(folder)`` once for the whole run; returns it."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the run's folder, above each worker's own basetemp
    out, done = root / name, root / f"{name}.done"
    with FileLock(str(root / f"{name}.lock")):
        if not done.exists():
            if out.exists():
                shutil.rmtree(out)  # what a failed build left
            out.mkdir()
            build(out)
            done.touch()
    return out
