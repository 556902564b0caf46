"""Tiny synthetic episodes in memory, and a tiny model configuration, for policy tests.

An episode drives the base from a random start pose to a goal, swings the arm joints along
sinusoids, closes the grippers halfway and raises the torso. Images are fixed random
patterns per camera with a bright square whose position encodes the time step, so that the
observation determines where in the episode a frame is.
"""

from __future__ import annotations

import numpy as np

from mavp.data import features as F
from mavp.geometry import wrap_angle
from mavp.policy.samples import EpisodeArrays

CAMERAS = ("head_left", "wrist_left", "wrist_right")

TINY = {
    "cameras": list(CAMERAS), "image_size": [32, 24], "channels": [8, 16, 16],
    "chunk_size": 6, "d_model": 32, "n_heads": 2, "ff_dim": 64, "n_encoder_layers": 1,
    "n_decoder_layers": 1, "n_vae_layers": 1, "latent_dim": 8, "dropout": 0.0,
    "batch_size": 16, "lr": 2e-3, "warmup_steps": 10, "image_shift_px": 0,
    "progress": False, "log_every": 10, "eval_every": 1000, "checkpoint_every": 1000,
    "kl_weight": 1.0, "autocast": "none",
}


def make_episode(rng: np.random.Generator, length: int, size=(32, 24), fps: float = 10.0,
                 success: bool = True) -> EpisodeArrays:
    t = np.arange(length)
    s = 0.5 - 0.5 * np.cos(np.pi * t / (length - 1))                  # 0 -> 1, smooth
    start = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi)])
    delta = np.array([0.6, -0.4, 0.8])
    pose_map = start + s[:, None] * delta
    pose_map[:, 2] = wrap_angle(pose_map[:, 2])
    c, sn = np.cos(start[2]), np.sin(start[2])
    d = pose_map[:, :2] - start[:2]
    odom = np.stack([c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1],
                     wrap_angle(pose_map[:, 2] - start[2])], axis=1)
    step = np.diff(pose_map, axis=0, append=pose_map[-1:]) * fps
    step[:, 2] = wrap_angle(step[:, 2] / fps) * fps
    cy, sy = np.cos(pose_map[:, 2]), np.sin(pose_map[:, 2])
    vel = np.stack([cy * step[:, 0] + sy * step[:, 1], -sy * step[:, 0] + cy * step[:, 1],
                    step[:, 2]], axis=1)
    phase = rng.uniform(0, 2 * np.pi, 14)
    arm = 0.5 * np.sin(0.3 * t[:, None] + phase[None, :])
    grip = np.repeat((t >= length // 2).astype(float)[:, None], 2, axis=1)
    torso = np.stack([0.1 * s, 0.05 * np.sin(0.2 * t)], axis=1)
    state = np.concatenate([arm, grip, torso], axis=1)
    nxt = np.minimum(t + 1, length - 1)
    frames = {F.STATE: state, F.ODOM_POSE: odom, F.BASE_POSE_MAP: pose_map,
              F.ACTION: F.join_action({F.BASE_VELOCITY: vel, F.ARM: arm[nxt], F.GRIPPER: grip[nxt],
                                       F.TORSO: torso[nxt]})}
    frames = {k: v.astype(np.float32) for k, v in frames.items()}
    w, h = size
    images = {}
    for cam in CAMERAS:
        pattern = rng.integers(0, 160, (h, w, 3), dtype=np.uint8)
        video = np.repeat(pattern[None], length, axis=0)
        for i in range(length):
            x = int((w - 6) * i / max(length - 1, 1))
            video[i, h // 3:h // 3 + 6, x:x + 6] = 255
        images[cam] = video
    return EpisodeArrays(frames=frames, images=images, success=success, task="synthetic")


def make_episodes(n: int = 3, length: int = 20, seed: int = 0, size=(32, 24),
                  failed: tuple[int, ...] = ()) -> list[EpisodeArrays]:
    rng = np.random.default_rng(seed)
    return [make_episode(rng, length, size, success=i not in failed) for i in range(n)]


# The DP / FM counterpart of TINY: the same encoder and training settings, a tiny DiT.
TINY_DIT = {
    **{k: v for k, v in TINY.items()
       if k not in ("n_encoder_layers", "n_decoder_layers", "n_vae_layers", "latent_dim",
                    "kl_weight")},
    "n_layers": 2, "n_obs_steps": 1, "n_action_steps": 4, "num_inference_steps": 5,
    "base_loss_weight": 1.0,
}
