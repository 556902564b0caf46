"""In-domain self-supervised pretraining of a frozen image encoder (``frozen.py``).

    from mavp.policy.pretrain import PretrainConfig, pretrain_encoder
    path = pretrain_encoder(["demos/dd", "demos/lbp", ...], "encoders/mae128.safetensors",
                            PretrainConfig(image_size=(128, 96), steps=1500))
    train_policy("demos/dd", "runs/x", overrides={"encoder.frozen": str(path)})

Frames: every ``frame_stride``-th frame of every episode and camera of the datasets (all
cameras unless ``cameras`` names some), resized to ``image_size`` (cv2.INTER_AREA, as the
policy sees them), at most ``max_images`` of them (a seeded random subset), a
``val_fraction`` of them held out to measure the objective.

Objective ``masked`` (masked-image modelling with a CNN, as SimMIM): the image is cut into
``mask_patch`` x ``mask_patch`` patches, a ``mask_ratio`` of them is blanked (set to the
normalised mean, 0), and a linear head on the backbone's stride-s feature map predicts each
s x s block of the whole image (1x1 conv to 3 s^2 channels + pixel shuffle); the loss is the
mean squared error on the blanked pixels (normalised units). The backbone must infer what it
cannot see from the context, so its features carry the scene's layout. ``denoise``: Gaussian
noise of ``noise_std`` on every pixel, loss on all pixels. Both take a random shift of up to
``shift_px`` pixels of the input and target (the policy's augmentation).

Output: the backbone as a frozen-encoder file (safetensors, config in its metadata) and a
sidecar JSON with this config, the datasets, the loss history and the file's sha256.
Everything random comes from ``seed``; the same inputs give the same file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from mavp.policy.augment import random_shift
from mavp.policy.frozen import BackboneConfig, build_backbone, save_frozen_encoder

OBJECTIVES = ("masked", "denoise")
PRETRAIN_SCHEMA = "mavp.encoder_pretrain/1"


@dataclass(frozen=True)
class PretrainConfig:
    # the encoder (frozen.BackboneConfig)
    arch: str = "mavp-cnn"
    image_size: tuple[int, int] = (128, 96)              # (W, H)
    channels: tuple[int, ...] = (16, 32, 64, 128, 128)
    groups: int = 8
    resnet_stages: int = 4
    # the data
    cameras: tuple[str, ...] | None = None               # None: every camera of each dataset
    frame_stride: int = 2
    max_images: int = 6000
    val_fraction: float = 0.05
    # the objective
    objective: str = "masked"
    mask_ratio: float = 0.5
    mask_patch: int = 16                                  # px
    noise_std: float = 0.5                                # denoise, normalised units
    shift_px: int = 4
    # the optimisation
    steps: int = 1500
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.05
    warmup_steps: int = 100
    min_lr_ratio: float = 0.1
    seed: int = 0
    num_threads: int = 0                                  # 0 keeps torch's
    log_every: int = 50
    eval_every: int = 250
    progress: bool = True

    def __post_init__(self):
        _ = self.backbone  # validates arch, size, channels
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if not 0.0 < self.mask_ratio < 1.0:
            raise ValueError(f"mask_ratio must be in (0, 1), got {self.mask_ratio}")
        w, h = self.image_size
        if self.mask_patch < 1 or w % self.mask_patch or h % self.mask_patch:
            raise ValueError(f"mask_patch {self.mask_patch} must divide image_size "
                             f"{self.image_size}")
        for name in ("frame_stride", "max_images", "steps", "batch_size", "log_every",
                     "eval_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.val_fraction < 0.5:
            raise ValueError(f"val_fraction must be in [0, 0.5), got {self.val_fraction}")
        if self.shift_px < 0 or self.noise_std <= 0 or self.lr <= 0:
            raise ValueError("shift_px must be >= 0, noise_std and lr > 0")

    @property
    def backbone(self) -> BackboneConfig:
        return BackboneConfig(arch=self.arch, image_size=tuple(self.image_size),
                              channels=tuple(self.channels), groups=self.groups,
                              resnet_stages=self.resnet_stages)

    def to_json(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))


class MaskedAutoencoder(nn.Module):
    """backbone + linear pixel head: images (B, 3, H, W) normalised -> (B, 3, H, W)."""

    def __init__(self, cfg: BackboneConfig):
        super().__init__()
        self.backbone = build_backbone(cfg)
        c, s = cfg.feature_shape[0], cfg.stride
        self.head = nn.Sequential(nn.Conv2d(c, 3 * s * s, 1), nn.PixelShuffle(s))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.backbone(x))


def collect_images(datasets: Sequence, cfg: PretrainConfig, rng: np.random.Generator,
                   progress: bool = True) -> tuple[np.ndarray, list[dict]]:
    """-> images (N, H, W, 3) uint8 at ``cfg.image_size`` and, per dataset, what was taken."""
    from mavp.policy.train import _open_dataset

    opened = [_open_dataset(d) for d in datasets]
    videos = []   # (dataset index, episode, camera, frame indices)
    for k, (ds, _) in enumerate(opened):
        cams = list(cfg.cameras) if cfg.cameras is not None else list(ds.cameras)
        missing = [c for c in cams if c not in ds.cameras]
        if missing:
            raise ValueError(f"dataset {opened[k][1]} has cameras {ds.cameras}, not {missing}")
        for i in ds.episode_indices:
            length = int(ds.episode(i).length)
            for cam in cams:
                videos.append((k, i, cam, np.arange(0, length, cfg.frame_stride)))
    total = sum(len(v[3]) for v in videos)
    if total == 0:
        raise ValueError("the datasets hold no frames to pretrain on")
    keep = np.sort(rng.permutation(total)[:cfg.max_images])
    w, h = cfg.image_size
    images = np.empty((len(keep), h, w, 3), dtype=np.uint8)
    taken = [{"dataset": ref, "episodes": 0, "images": 0} for _, ref in opened]
    o, offset = 0, 0
    bar = tqdm(total=len(videos), desc="pretrain: decoding", unit="video", disable=not progress,
               leave=False)
    for k, i, cam, frames in videos:
        sel = keep[(keep >= offset) & (keep < offset + len(frames))] - offset
        offset += len(frames)
        if len(sel):
            decoded = opened[k][0].images(i, cam, size=(w, h))
            images[o:o + len(sel)] = decoded[frames[sel]]
            o += len(sel)
            taken[k]["images"] += len(sel)
        bar.update()
    bar.close()
    for k, (ds, _) in enumerate(opened):
        taken[k]["episodes"] = len(ds.episode_indices)
    return images, taken


def _mask(n: int, cfg: PretrainConfig, generator: torch.Generator) -> torch.Tensor:
    """(n, 1, H, W) float, 1 where a pixel is blanked: ``mask_ratio`` of the patches each."""
    w, h = cfg.image_size
    gh, gw = h // cfg.mask_patch, w // cfg.mask_patch
    n_mask = max(1, round(cfg.mask_ratio * gh * gw))
    order = torch.rand((n, gh * gw), generator=generator).argsort(dim=1)
    grid = torch.zeros((n, gh * gw))
    grid.scatter_(1, order[:, :n_mask], 1.0)
    grid = grid.view(n, 1, gh, gw)
    return grid.repeat_interleave(cfg.mask_patch, 2).repeat_interleave(cfg.mask_patch, 3)


def objective_loss(model: nn.Module, images: torch.Tensor, cfg: PretrainConfig,
                   generator: torch.Generator, mean: torch.Tensor,
                   std: torch.Tensor) -> torch.Tensor:
    """images (B, 3, H, W) float [0, 1] -> the objective's scalar loss."""
    target = (images - mean) / std
    if cfg.objective == "masked":
        mask = _mask(len(images), cfg, generator)
        pred = model(target * (1.0 - mask))
        err = (pred - target).pow(2) * mask
        return err.sum() / (mask.sum() * 3).clamp_min(1.0)
    noise = torch.randn(target.shape, generator=generator) * cfg.noise_std
    return (model(target + noise) - target).pow(2).mean()


def _lr_at(step: int, cfg: PretrainConfig) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    cos = 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))
    return cfg.lr * (cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * cos)


def _to_float(images_u8: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(images_u8).permute(0, 3, 1, 2).float().div_(255.0)


@torch.no_grad()
def _val_loss(model, val: np.ndarray, cfg: PretrainConfig, mean, std) -> float:
    model.eval()
    gen = torch.Generator().manual_seed(cfg.seed + 7)  # the same masks at every evaluation
    total, n = 0.0, 0
    for i in range(0, len(val), 128):
        x = _to_float(val[i:i + 128])
        total += float(objective_loss(model, x, cfg, gen, mean, std)) * len(x)
        n += len(x)
    model.train()
    return total / max(n, 1)


def pretrain_encoder(datasets: Sequence, out_path, cfg: PretrainConfig | None = None) -> Path:
    """Pretrain a backbone on the frames of ``datasets`` (dataset folders, Dataset-like
    objects or lists of ``EpisodeArrays``); write ``out_path`` (.safetensors) and its .json.
    Returns ``out_path``; its sha256 is in the JSON (and is what a run records)."""
    cfg = cfg or PretrainConfig()
    out_path = Path(out_path)
    if out_path.suffix != ".safetensors":
        raise ValueError(f"out_path must end in .safetensors, got {out_path.name}")
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    images, taken = collect_images(datasets, cfg, rng, cfg.progress)
    n_val = int(round(cfg.val_fraction * len(images))) if len(images) >= 20 else 0
    order = rng.permutation(len(images))
    val, train = images[np.sort(order[:n_val])], images[np.sort(order[n_val:])]
    t_data = time.perf_counter() - t_start

    threads = torch.get_num_threads()
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            model, history = _fit(train, val, cfg, rng)
    finally:
        torch.set_num_threads(threads)
    bcfg = cfg.backbone
    info = {"pretrain_schema": PRETRAIN_SCHEMA, "pretrain": cfg.to_json(), "datasets": taken,
            "images": {"train": len(train), "val": len(val)}, "history": history,
            "wall_s": {"data": t_data, "total": time.perf_counter() - t_start},
            "versions": _versions()}
    save_frozen_encoder(out_path, bcfg, model.backbone, info)
    return out_path


def _fit(train: np.ndarray, val: np.ndarray, cfg: PretrainConfig, rng: np.random.Generator):
    bcfg = cfg.backbone
    model = MaskedAutoencoder(bcfg)
    mean = torch.tensor(bcfg.pixel_mean).view(1, 3, 1, 1)
    std = torch.tensor(bcfg.pixel_std).view(1, 3, 1, 1)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    history = []
    if len(val):
        history.append({"step": 0, "val_loss": _val_loss(model, val, cfg, mean, std)})
    bar = tqdm(total=cfg.steps, desc=f"pretrain {cfg.arch} {cfg.objective}",
               disable=not cfg.progress, dynamic_ncols=True)
    model.train()
    t0, loss_sum, n = time.perf_counter(), 0.0, 0
    for step in range(1, cfg.steps + 1):
        for g in opt.param_groups:
            g["lr"] = _lr_at(step - 1, cfg)
        x = _to_float(train[rng.integers(0, len(train), cfg.batch_size)])
        x = random_shift(x, cfg.shift_px, gen)
        loss = objective_loss(model, x, cfg, gen, mean, std)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        loss_sum, n = loss_sum + float(loss.detach()), n + 1
        if step % cfg.log_every == 0 or step == cfg.steps:
            dt = time.perf_counter() - t0
            row = {"step": step, "loss": loss_sum / n, "images_per_s": n * cfg.batch_size / dt}
            if len(val) and (step % cfg.eval_every == 0 or step == cfg.steps):
                row["val_loss"] = _val_loss(model, val, cfg, mean, std)
            history.append(row)
            bar.set_postfix(loss=f"{row['loss']:.4f}")
            t0, loss_sum, n = time.perf_counter(), 0.0, 0
        bar.update()
    bar.close()
    return model.eval(), history


def _versions() -> dict:
    try:
        from mavp.provenance import dependency_versions
    except ImportError:
        return {}
    return dependency_versions()
