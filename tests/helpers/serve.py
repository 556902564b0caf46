"""A tiny trained run for serving tests: two synthetic episodes, five training steps.

The policy acts badly (it is barely trained) but deterministically, which is all the serving
tests need: the same observations must give the same commands in-process and over the network.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mavp.data import features as F
from mavp.policy.samples import EpisodeArrays

CAMERAS = ("head_left", "wrist_left", "wrist_right")
TINY = {
    "cameras": list(CAMERAS), "image_size": [32, 24], "channels": [8, 16, 16],
    "chunk_size": 6, "d_model": 32, "n_heads": 2, "ff_dim": 64, "n_encoder_layers": 1,
    "n_decoder_layers": 1, "n_vae_layers": 1, "latent_dim": 8, "dropout": 0.0,
    "batch_size": 8, "lr": 2e-3, "warmup_steps": 2, "image_shift_px": 0,
    "progress": False, "log_every": 10, "eval_every": 1000, "checkpoint_every": 5,
    "kl_weight": 1.0, "autocast": "none",
}


def _episode(rng: np.random.Generator, length: int, size=(32, 24)) -> EpisodeArrays:
    t = np.arange(length)
    s = t / (length - 1)
    start = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)])
    pose = start + s[:, None] * np.array([0.5, -0.3, 0.4])
    vel = np.tile(np.array([0.5, -0.3, 0.4]) / (length - 1) * 10.0, (length, 1))
    arm = 0.3 * np.sin(0.3 * t[:, None] + rng.uniform(0, 6, 14)[None, :])
    grip = np.repeat((t >= length // 2).astype(float)[:, None], 2, axis=1)
    torso = np.stack([0.1 * s, 0.0 * s], axis=1)
    state = np.concatenate([arm, grip, torso], axis=1)
    nxt = np.minimum(t + 1, length - 1)
    frames = {F.STATE: state, F.ODOM_POSE: pose - start, F.BASE_POSE_MAP: pose,
              F.ACTION: F.join_action({F.BASE_VELOCITY: vel, F.ARM: arm[nxt], F.GRIPPER: grip[nxt],
                                       F.TORSO: torso[nxt]})}
    w, h = size
    images = {c: rng.integers(0, 255, (length, h, w, 3), dtype=np.uint8) for c in CAMERAS}
    return EpisodeArrays(frames={k: v.astype(np.float32) for k, v in frames.items()}, images=images,
                         success=True, task="synthetic")


def tiny_run(out: Path, variant: str = "map-pose", seed: int = 0) -> Path:
    from mavp.policy.train import train_policy

    rng = np.random.default_rng(seed)
    eps = [_episode(rng, 12) for _ in range(2)]
    return train_policy(eps, out, variant=variant, steps=5, overrides=TINY)
