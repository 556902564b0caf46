"""``python -m mavp`` is the ``mavp`` command."""

from __future__ import annotations

import subprocess
import sys


def test_python_m_mavp_runs_the_cli():
    proc = subprocess.run([sys.executable, "-m", "mavp", "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    for command in ("demo", "bench", "map", "relabel"):
        assert command in proc.stdout
    bad = subprocess.run([sys.executable, "-m", "mavp", "no-such-command"], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr
