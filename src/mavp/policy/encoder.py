"""Observation encoder shared by every policy family (ACT, and DP / FM with their DiT).

It turns one observation into a sequence of d-dimensional tokens::

    images (B, N_cam, 3, H, W) float in [0, 1] (``images_to_float`` of the stored uint8)
                                      ->  N_cam * (H/16) * (W/16) spatial tokens
    state  (B, 18) normalised         ->  1 token
    pose   (B, 4)  normalised (x, y, cos, sin), only for pose-input variants -> 1 token

Tokens carry learned position embeddings (camera x location for image tokens), so the
transformer that reads them needs none of its own. The CNN is written here (no torchvision
on these machines, no pretrained weights): stride-2 3x3 convolutions with GroupNorm + ReLU.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class EncoderConfig:
    cameras: tuple[str, ...] = ("head_left", "wrist_left", "wrist_right")
    image_size: tuple[int, int] = (64, 48)          # (W, H) pixels
    channels: tuple[int, ...] = (32, 64, 128, 128)  # one stride-2 conv per entry
    groups: int = 8
    share_backbone: bool = True                     # one CNN + camera embedding vs one each

    def __post_init__(self):
        if not self.cameras:
            raise ValueError("EncoderConfig.cameras is empty; name at least one camera")
        w, h = self.image_size
        f = 2 ** len(self.channels)
        if w % f or h % f:
            raise ValueError(f"image_size {self.image_size} must be divisible by {f} "
                             f"(2 ** len(channels)); e.g. 64x48 with 4 conv layers")
        bad = [c for c in self.channels if c % self.groups]
        if bad:
            raise ValueError(f"channels {bad} not divisible by groups={self.groups}")

    @property
    def feature_map(self) -> tuple[int, int]:
        """(H, W) of the last feature map."""
        f = 2 ** len(self.channels)
        return self.image_size[1] // f, self.image_size[0] // f

    @property
    def tokens_per_camera(self) -> int:
        h, w = self.feature_map
        return h * w


def _cnn(channels: tuple[int, ...], groups: int) -> nn.Sequential:
    layers, c_in = [], 3
    for c in channels:
        layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1, bias=False),
                   nn.GroupNorm(groups, c), nn.ReLU(inplace=True)]
        c_in = c
    return nn.Sequential(*layers)


class ObservationEncoder(nn.Module):
    """(images, state, pose) -> tokens (B, N_tokens, d_model); see the module docstring."""

    def __init__(self, cfg: EncoderConfig, d_model: int, state_dim: int, pose_dim: int):
        super().__init__()
        self.cfg, self.d_model, self.pose_dim = cfg, d_model, pose_dim
        n_cnn = 1 if cfg.share_backbone else len(cfg.cameras)
        self.backbones = nn.ModuleList(_cnn(cfg.channels, cfg.groups) for _ in range(n_cnn))
        self.image_proj = nn.Conv2d(cfg.channels[-1], d_model, 1)
        self.image_pos = nn.Parameter(
            torch.randn(len(cfg.cameras) * cfg.tokens_per_camera, d_model) * 0.02)
        self.state_proj = _mlp(state_dim, d_model)
        self.pose_proj = _mlp(pose_dim, d_model) if pose_dim else None
        self.low_dim_pos = nn.Parameter(torch.randn(1 + (pose_dim > 0), d_model) * 0.02)
        self.register_buffer("pixel_mean", torch.tensor([0.5, 0.5, 0.5]).view(1, 3, 1, 1),
                             persistent=False)

    @property
    def num_tokens(self) -> int:
        return 1 + (self.pose_dim > 0) + len(self.cfg.cameras) * self.cfg.tokens_per_camera

    def image_tokens(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, N_cam, 3, H, W) float in [0, 1] -> (B, N_cam * h * w, d)."""
        b, n = images.shape[:2]
        if n != len(self.cfg.cameras):
            raise ValueError(f"expected {len(self.cfg.cameras)} cameras, got {n}")
        x = (images - self.pixel_mean.unsqueeze(1)) / 0.25
        if len(self.backbones) == 1:
            feats = self.backbones[0](x.flatten(0, 1))
            feats = self.image_proj(feats).unflatten(0, (b, n))       # (B, N, d, h, w)
        else:
            feats = torch.stack([self.image_proj(cnn(x[:, i]))
                                 for i, cnn in enumerate(self.backbones)], dim=1)
        tokens = feats.flatten(3).permute(0, 1, 3, 2).flatten(1, 2)  # (B, N*h*w, d)
        return tokens + self.image_pos

    def forward(self, images: torch.Tensor, state: torch.Tensor,
                pose: torch.Tensor | None = None) -> torch.Tensor:
        """images (B, N_cam, 3, H, W) float [0, 1]; state (B, S); pose (B, P) or None."""
        low = [self.state_proj(state)]
        if self.pose_proj is not None:
            if pose is None:
                raise ValueError("this encoder was built with a pose input; pass pose")
            low.append(self.pose_proj(pose))
        low = torch.stack(low, dim=1) + self.low_dim_pos
        return torch.cat([low, self.image_tokens(images)], dim=1)


def _mlp(d_in: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_out), nn.ReLU(inplace=True), nn.Linear(d_out, d_out))


def images_to_float(images_u8: torch.Tensor) -> torch.Tensor:
    """(..., H, W, 3) uint8 -> (..., 3, H, W) float32 in [0, 1], e.g. (B, N_cam, H, W, 3) or
    (B, To, N_cam, H, W, 3)."""
    return images_u8.movedim(-1, -3).float().div_(255.0)
