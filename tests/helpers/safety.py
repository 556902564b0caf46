"""Small inputs for the issue-30 tests: a synthetic dataset on disk, a tiny trained run, and
``run_mavp`` (the ``mavp`` console script, run in this process)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from mavp.data import DatasetWriter
from mavp.data import features as F

CAMERAS = {"head_left": (24, 32), "head_right": (24, 32), "wrist_left": (24, 32), "wrist_right": (24, 32)}
FEATURES = {**F.VECTOR_FEATURES, F.BASE_POSE_MAP: (3, F.POSE_NAMES)}
# a model small enough to train in a second
TINY = {"cameras": ["head_left", "wrist_left", "wrist_right"], "image_size": [32, 24], "channels": [8, 16],
        "chunk_size": 4, "d_model": 16, "n_heads": 2, "ff_dim": 32, "n_encoder_layers": 1, "n_decoder_layers": 1,
        "n_vae_layers": 1, "latent_dim": 4, "batch_size": 4, "warmup_steps": 1, "image_shift_px": 0,
        "progress": False, "autocast": "none", "num_threads": 1}


def write_dataset(root: Path, episodes: int = 3, length: int = 12) -> Path:
    """``episodes`` synthetic episodes (every vector feature, ground truth, four cameras)."""
    rng = np.random.default_rng(0)
    with DatasetWriter(root, 10.0, CAMERAS, FEATURES, mavp_meta={"calibration": {"cameras": {}}},
                       mavp_files={"robot.urdf": "<robot name='mavp'/>"}) as writer:
        for k in range(episodes):
            frames = {key: rng.normal(size=(length, dim)).astype(np.float32) for key, (dim, _) in FEATURES.items()}
            images = {c: rng.integers(0, 255, (length, h, w, 3), dtype=np.uint8) for c, (h, w) in CAMERAS.items()}
            gt = {F.GT_BASE_POSE: rng.normal(size=(length, 3)), F.GT_SIM_QPOS: rng.normal(size=(length, 5)),
                  F.GT_STEPS_DONE: np.zeros((length, 3), np.uint8)}
            writer.add_episode(frames, np.arange(length) / 10.0, images, "synthetic", True, gt, {"seed": k})
    return root


def truncate_episode(root: Path, episode: int) -> Path:
    """Cut the data file of ``episode`` short (as a full disk or a killed copy would)."""
    from mavp.data.layout import data_relpath

    path = root / data_relpath(episode)
    path.write_bytes(path.read_bytes()[:100])
    return path


def tiny_run(data: Path, out: Path, steps: int = 2) -> Path:
    from mavp.policy.train import train_policy

    return train_policy(data, out, variant="velocity", steps=steps, overrides={**TINY, "checkpoint_every": 2})


def run_mavp(monkeypatch, capsys, *args) -> tuple[int, str, str]:
    """``mavp ARGS`` through ``mavp.cli.main.main``: (exit code, stdout, stderr)."""
    from mavp.cli.main import main

    monkeypatch.setattr(sys, "argv", ["mavp", *map(str, args)])
    with pytest.raises(SystemExit) as exit_:
        main()
    captured = capsys.readouterr()
    return exit_.value.code or 0, captured.out, captured.err


def one_line_error(code: int, err: str, *expected: str) -> None:
    """Exit 2, one line ``mavp: error: ...`` holding every ``expected`` text, no traceback."""
    assert code == 2, err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("mavp: error: "), err
    for text in expected:
        assert text in lines[0], (text, err)
