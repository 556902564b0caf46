"""Observation encoder shared by every policy family (ACT, and DP / FM with their DiT).

It turns one observation into a sequence of d-dimensional tokens::

    images (B, N_cam, 3, H, W) float in [0, 1] (``images_to_float`` of the stored uint8)
                                      ->  N_cam * (H/16) * (W/16) spatial tokens
    state  (B, 18) normalised         ->  1 token (only the parts in ``state_parts``)
    pose   (B, 4)  normalised (x, y, cos, sin), only for pose-input variants -> 1 token

Tokens carry learned position embeddings (camera x location for image tokens), so the
transformer that reads them needs none of its own. The CNN is written here (no torchvision
on these machines, no pretrained weights): stride-2 3x3 convolutions with GroupNorm + ReLU.

With ``EncoderConfig.frozen`` (a frozen encoder file, ``policy/frozen.py``) there is no CNN
to train: the policy reads the encoder's features, cached once per frame for training and
computed from live images by the runtime, and only a LayerNorm + linear map of them to
d-dimensional tokens is learned::

    features (B, N_cam, C, h, w) float32  ->  N_cam * h * w spatial tokens
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as nnf
from torch import nn

from mavp.data.features import STATE_SLICES
from mavp.policy.frozen import mavp_cnn


@dataclass(frozen=True)
class EncoderConfig:
    cameras: tuple[str, ...] = ("head_left", "wrist_left", "wrist_right")
    image_size: tuple[int, int] = (64, 48)          # (W, H) pixels
    channels: tuple[int, ...] = (32, 64, 128, 128)  # one stride-2 conv per entry
    groups: int = 8
    share_backbone: bool = True                     # one CNN + camera embedding vs one each
    # A frozen encoder file (policy/frozen.py): its features replace the CNN, and then
    # image_size / channels / groups / share_backbone are unused (the file has its own).
    frozen: str | None = None
    # With frozen: average-pool each camera's (h, w) feature map to feature_pool = (h', w')
    # before it becomes tokens (fewer tokens, a cheaper transformer); None keeps (h, w).
    feature_pool: tuple[int, int] | None = None
    # The parts of the joint state the policy sees (names of features.STATE_SLICES: left_arm,
    # right_arm, gripper, torso); the others are zeroed before the state token. None: all.
    state_parts: tuple[str, ...] | None = None

    def __post_init__(self):
        if not self.cameras:
            raise ValueError("EncoderConfig.cameras is empty; name at least one camera")
        if self.state_parts is not None:
            bad = [p for p in self.state_parts if p not in STATE_SLICES]
            if bad or len(set(self.state_parts)) != len(self.state_parts):
                raise ValueError(f"EncoderConfig.state_parts {list(self.state_parts)}: name each "
                                 f"once, from {sorted(STATE_SLICES)} (or None: all)")
        if self.frozen is not None and not (isinstance(self.frozen, str) and self.frozen):
            raise ValueError(f"EncoderConfig.frozen must be a path to a frozen encoder file "
                             f"or None, got {self.frozen!r}")
        if self.feature_pool is not None and (self.frozen is None or len(self.feature_pool) != 2
                                              or min(self.feature_pool) < 1):
            raise ValueError(f"feature_pool must be (h, w) >= 1 and needs frozen, got "
                             f"{self.feature_pool}")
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


_cnn = mavp_cnn  # the from-scratch CNN is the "mavp-cnn" architecture of frozen encoders


class ObservationEncoder(nn.Module):
    """(images, state, pose) -> tokens (B, N_tokens, d_model); see the module docstring.

    ``feature_shape`` (C, h, w): the frozen encoder's features per image, for a config with
    ``frozen`` set; ``forward`` then takes features (B, N_cam, C, h, w) in place of images."""

    def __init__(self, cfg: EncoderConfig, d_model: int, state_dim: int, pose_dim: int,
                 feature_shape: tuple[int, int, int] | None = None):
        super().__init__()
        self.cfg, self.d_model, self.pose_dim = cfg, d_model, pose_dim
        if (cfg.frozen is None) != (feature_shape is None):
            raise ValueError("a frozen encoder config needs feature_shape (C, h, w), and "
                             "feature_shape needs EncoderConfig.frozen")
        self.feature_shape = tuple(feature_shape) if feature_shape is not None else None
        if self.feature_shape is None:
            n_cnn = 1 if cfg.share_backbone else len(cfg.cameras)
            self.backbones = nn.ModuleList(_cnn(cfg.channels, cfg.groups) for _ in range(n_cnn))
            self.image_proj = nn.Conv2d(cfg.channels[-1], d_model, 1)
            self._tokens_per_camera = cfg.tokens_per_camera
        else:
            c, fh, fw = self.feature_shape
            if cfg.feature_pool is not None:
                fh, fw = cfg.feature_pool
                if fh > self.feature_shape[1] or fw > self.feature_shape[2]:
                    raise ValueError(f"feature_pool {cfg.feature_pool} is larger than the "
                                     f"features' (h, w) {self.feature_shape[1:]}")
            self.feature_norm = nn.LayerNorm(c)
            self.image_proj = nn.Linear(c, d_model)
            self._tokens_per_camera = fh * fw
        self.image_pos = nn.Parameter(
            torch.randn(len(cfg.cameras) * self._tokens_per_camera, d_model) * 0.02)
        self.state_proj = _mlp(state_dim, d_model)
        mask = torch.ones(state_dim)
        if cfg.state_parts is not None:
            mask.zero_()
            for part in cfg.state_parts:
                mask[STATE_SLICES[part]] = 1.0
        self.register_buffer("state_mask", mask, persistent=False)
        self.pose_proj = _mlp(pose_dim, d_model) if pose_dim else None
        self.low_dim_pos = nn.Parameter(torch.randn(1 + (pose_dim > 0), d_model) * 0.02)
        self.register_buffer("pixel_mean", torch.tensor([0.5, 0.5, 0.5]).view(1, 3, 1, 1),
                             persistent=False)

    @property
    def num_tokens(self) -> int:
        return 1 + (self.pose_dim > 0) + len(self.cfg.cameras) * self._tokens_per_camera

    def image_tokens(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, N_cam, 3, H, W) float in [0, 1] -> (B, N_cam * h * w, d); with a
        frozen encoder: features (B, N_cam, C, h, w) -> (B, N_cam * h * w, d)."""
        b, n = images.shape[:2]
        if n != len(self.cfg.cameras):
            raise ValueError(f"expected {len(self.cfg.cameras)} cameras, got {n}")
        if self.feature_shape is not None:
            if tuple(images.shape[2:]) != self.feature_shape:
                raise ValueError(f"expected frozen-encoder features (B, {n}, "
                                 f"{', '.join(map(str, self.feature_shape))}), got "
                                 f"{tuple(images.shape)}")
            if self.cfg.feature_pool is not None:
                images = nnf.adaptive_avg_pool2d(images.flatten(0, 1), self.cfg.feature_pool)
                images = images.unflatten(0, (b, n))
            feats = images.flatten(3).transpose(-1, -2)                 # (B, N, h*w, C)
            tokens = self.image_proj(self.feature_norm(feats)).flatten(1, 2)
            return tokens + self.image_pos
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
        """images (B, N_cam, 3, H, W) float [0, 1] (or frozen features (B, N_cam, C, h, w));
        state (B, S); pose (B, P) or None."""
        low = [self.state_proj(state * self.state_mask)]
        if self.pose_proj is not None:
            if pose is None:
                raise ValueError("this encoder was built with a pose input; pass pose")
            low.append(self.pose_proj(pose))
        low = torch.stack(low, dim=1) + self.low_dim_pos
        return torch.cat([low, self.image_tokens(images)], dim=1)


def _mlp(d_in: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_out), nn.ReLU(inplace=True), nn.Linear(d_out, d_out))


def visual_input(batch: dict) -> torch.Tensor:
    """A model batch's visual input: ``features`` (frozen encoder) or ``images``."""
    return batch["features"] if "features" in batch else batch["images"]


def images_to_float(images_u8: torch.Tensor) -> torch.Tensor:
    """(..., H, W, 3) uint8 -> (..., 3, H, W) float32 in [0, 1], e.g. (B, N_cam, H, W, 3) or
    (B, To, N_cam, H, W, 3)."""
    return images_u8.movedim(-1, -3).float().div_(255.0)
