"""Training-time augmentations: pose-noise on the base-pose input (Eq. 6-7) and random image
shifts. Each takes its randomness from a generator passed in; neither touches global RNGs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as nnf

from mavp.policy.normalize import wrap_angle


@dataclass(frozen=True)
class PoseNoise:
    """b~ = b + eps, eps ~ N(0, diag(sigma_x^2, sigma_y^2, sigma_yaw^2)), yaw wrapped (Eq. 6).

    Only the pose *input* is perturbed; the action labels stay as demonstrated (Eq. 7).
    """

    sigma_x_m: float
    sigma_y_m: float
    sigma_yaw_rad: float

    def __post_init__(self):
        for name in ("sigma_x_m", "sigma_y_m", "sigma_yaw_rad"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"PoseNoise.{name} must be finite and >= 0, got {v}")

    @classmethod
    def from_meta(cls, meta: dict | None) -> PoseNoise:
        """From the dataset's ``localisation_noise`` meta (written by `mavp relabel`)."""
        if meta is None:
            raise ValueError(
                "the dataset has no localisation_noise meta; relabel it with `mavp relabel` "
                "(which estimates Sigma), or give the noise explicitly, e.g. "
                "overrides={'pose_noise_sigma': [0.01, 0.01, 0.005]} (m, m, rad)")
        return cls(float(meta["sigma_x_m"]), float(meta["sigma_y_m"]),
                   float(meta["sigma_yaw_rad"]))

    @property
    def sigma(self) -> np.ndarray:
        return np.array([self.sigma_x_m, self.sigma_y_m, self.sigma_yaw_rad])

    def __call__(self, poses, generator):
        """(..., 3) poses (x m, y m, yaw rad) -> perturbed copy, yaw wrapped to (-pi, pi].

        ``generator``: ``numpy.random.Generator`` for numpy input, ``torch.Generator`` for
        tensors.
        """
        if isinstance(poses, torch.Tensor):
            sigma = torch.as_tensor(self.sigma, dtype=poses.dtype, device=poses.device)
            eps = torch.randn(poses.shape, generator=generator, dtype=poses.dtype,
                              device=poses.device) * sigma
            out = poses + eps
            return torch.cat([out[..., :2], wrap_angle(out[..., 2:3])], dim=-1)
        poses = np.asarray(poses)
        if poses.shape[-1] != 3:
            raise ValueError(f"poses must be (..., 3), got shape {poses.shape}")
        out = poses + generator.normal(size=poses.shape) * self.sigma
        out[..., 2] = wrap_angle(out[..., 2])
        return out.astype(poses.dtype, copy=False)


def random_shift(images: torch.Tensor, pad: int, generator: torch.Generator) -> torch.Tensor:
    """Shift each image by up to ``pad`` pixels (edge-replicate padding, then a random crop).

    images: (N, C, H, W) float. One offset per image, drawn from ``generator``.
    """
    if pad <= 0:
        return images
    n, _, h, w = images.shape
    padded = nnf.pad(images, (pad, pad, pad, pad), mode="replicate")
    dev = images.device
    off = torch.randint(0, 2 * pad + 1, (n, 2), generator=generator).to(dev)
    rows = off[:, 0, None] + torch.arange(h, device=dev)[None, :]         # (N, H)
    cols = off[:, 1, None] + torch.arange(w, device=dev)[None, :]         # (N, W)
    idx_n = torch.arange(n, device=dev)[:, None, None]
    out = padded.permute(0, 2, 3, 1)[idx_n, rows[:, :, None], cols[:, None, :]]
    return out.permute(0, 3, 1, 2).contiguous()
