"""The multi-process training path: torchrun with two CPU (gloo) processes, then resume."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from mavp.policy.checkpoint import latest_checkpoint
from mavp.policy.runtime import load_policy

ROOT = Path(__file__).resolve().parents[2]  # the repository: the script imports tests.helpers

SCRIPT = textwrap.dedent("""
    import sys

    import torch
    from tests.helpers.policy import TINY_DIT, make_episodes

    from mavp.policy.train import train_policy

    torch.set_num_threads(1)
    out, steps = sys.argv[1], [int(s) for s in sys.argv[2].split(",")]
    eps = make_episodes(3, length=12, seed=21)
    for n in steps:  # a second call resumes the run, in the same processes
        train_policy(eps, out, policy="dp", variant="map-pose", steps=n,
                     overrides={**TINY_DIT, "batch_size": 8, "log_every": 1,
                                "checkpoint_every": 2})
""")


@pytest.mark.slow
def test_torchrun_with_two_gloo_processes_trains_and_resumes(tmp_path):
    script = tmp_path / "train_ddp.py"
    script.write_text(SCRIPT)
    run = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node",
           "2", str(script), str(run), "2,4"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    # the first failing rank's traceback comes first in stderr, torchrun's summary last
    first = [ln for ln in proc.stderr.splitlines() if ln.startswith("[rank")][:60]
    assert proc.returncode == 0, "\n".join(first) + "\n...\n" + proc.stdout[-2000:] + proc.stderr[-2000:]
    rows = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2, 3, 4]
    assert all(r["world_size"] == 2 and np.isfinite(r["loss"]) for r in rows)
    ckpt = latest_checkpoint(run)
    assert ckpt.name == "step_0000004"
    rng = load_file(ckpt / "rng.safetensors")
    assert {"gen_latent", "gen_latent.rank1", "gen_shift"} <= set(rng)
    assert not torch.equal(rng["gen_latent"], rng["gen_latent.rank1"])  # per-rank noise
    assert (ckpt / "ema.safetensors").is_file()
    policy = load_policy(run)
    ep_obs = {"images": {c: np.zeros((24, 32, 3), np.uint8) for c in policy.cameras},
              "state": np.zeros(18), "base_pose": np.zeros(3)}
    assert policy.predict(ep_obs)["arm"].shape == (6, 14)
