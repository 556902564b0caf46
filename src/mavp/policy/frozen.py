"""Frozen image encoders: the file format, the architectures, and per-frame feature caches.

A frozen encoder is a backbone that turns one camera image into a feature map; policies
trained with ``EncoderConfig.frozen`` read those features (cached once per frame) instead of
training a CNN on pixels. It is a safetensors file::

    encoder.safetensors   tensors "backbone.<name>"; header metadata "mavp_encoder" = the
                          ``BackboneConfig`` as JSON (what ``policy/pretrain.py`` writes)
    encoder.json          optional sidecar, {"backbone": {...BackboneConfig...}, ...}; the
                          config of a file without the metadata (e.g. your own weights)

Its ``sha256`` (of the safetensors file) names the weights; ``key`` (sha256 of that and the
config, 16 hex digits) names the features, and so the cache folder they are kept in.

Architectures (``BackboneConfig.arch``):

- ``mavp-cnn``: ``ObservationEncoder``'s CNN (stride-2 3x3 conv + GroupNorm + ReLU per entry
  of ``channels``), pretrained in-domain by ``policy/pretrain.py``.
- ``resnet18``: ResNet-18 (He et al., 2016) with torchvision's parameter names, so weights you
  bring plug in as they are: ``save_file(torchvision_model.state_dict(), "r18.safetensors")``
  and a sidecar ``r18.json`` = ``{"backbone": {"arch": "resnet18", "image_size": [128, 96],
  "pixel_mean": [0.485, 0.456, 0.406], "pixel_std": [0.229, 0.224, 0.225]}}``. ``fc.*`` and
  a "module." / "backbone." prefix are ignored; ``resnet_stages`` = 4 ends at layer4 (512
  channels, stride 32), 3 at layer3 (256, stride 16). Nothing is downloaded, ever.

Features: images (N, 3, H, W) uint8 -> (N, C, h, w) float32; ``FrozenEncoder.features``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file
from torch import nn

ARCHS = ("mavp-cnn", "resnet18")
META_KEY = "mavp_encoder"
ENCODER_SCHEMA = "mavp.frozen_encoder/1"
FEATURES_SCHEMA = "mavp.frame_features/1"
FROZEN_FILE = "frozen_encoder.safetensors"   # a training run's copy of its frozen encoder


@dataclass(frozen=True)
class BackboneConfig:
    """What a frozen encoder computes: its architecture, input size and pixel normalisation.

    Images are resized to ``image_size`` (W, H) with cv2.INTER_AREA (as the dataset reader
    and the runtime do), scaled to [0, 1], then normalised by ``pixel_mean`` / ``pixel_std``.
    """

    arch: str = "mavp-cnn"
    image_size: tuple[int, int] = (128, 96)                 # (W, H) pixels
    channels: tuple[int, ...] = (16, 32, 64, 128, 128)      # mavp-cnn: one stride-2 conv each
    groups: int = 8                                         # mavp-cnn GroupNorm groups
    resnet_stages: int = 4                                  # resnet18: 3 (layer3) | 4 (layer4)
    pixel_mean: tuple[float, float, float] = (0.5, 0.5, 0.5)
    pixel_std: tuple[float, float, float] = (0.25, 0.25, 0.25)

    def __post_init__(self):
        if self.arch not in ARCHS:
            raise ValueError(f"unknown backbone arch {self.arch!r}; choose one of {ARCHS}")
        if len(self.image_size) != 2 or min(self.image_size) < 8:
            raise ValueError(f"image_size must be (W, H) >= 8 px, got {self.image_size}")
        if len(self.pixel_mean) != 3 or len(self.pixel_std) != 3 or min(self.pixel_std) <= 0:
            raise ValueError("pixel_mean and pixel_std must be 3 floats, std > 0")
        if self.arch == "mavp-cnn":
            if not self.channels:
                raise ValueError("mavp-cnn needs at least one entry in channels")
            bad = [c for c in self.channels if c % self.groups]
            if bad:
                raise ValueError(f"channels {bad} not divisible by groups={self.groups}")
        if self.arch == "resnet18" and self.resnet_stages not in (3, 4):
            raise ValueError(f"resnet_stages must be 3 or 4, got {self.resnet_stages}")
        s = self.stride
        w, h = self.image_size
        if w % s or h % s:
            raise ValueError(f"image_size {self.image_size} must be divisible by the "
                             f"backbone's stride {s}")

    @property
    def stride(self) -> int:
        if self.arch == "mavp-cnn":
            return 2 ** len(self.channels)
        return 2 ** (self.resnet_stages + 1)

    @property
    def feature_shape(self) -> tuple[int, int, int]:
        """(C, h, w) of one image's features."""
        w, h = self.image_size
        c = self.channels[-1] if self.arch == "mavp-cnn" else 64 * 2 ** (self.resnet_stages - 1)
        return c, h // self.stride, w // self.stride

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_json(cls, d: dict) -> BackboneConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - fields)
        if unknown:
            raise ValueError(f"unknown backbone fields {unknown}; known: {sorted(fields)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


# ------------------------------------------------------------------------------ architectures
def mavp_cnn(channels: tuple[int, ...], groups: int) -> nn.Sequential:
    """Stride-2 3x3 conv + GroupNorm + ReLU per entry of ``channels`` (3 input channels)."""
    layers, c_in = [], 3
    for c in channels:
        layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1, bias=False),
                   nn.GroupNorm(groups, c), nn.ReLU(inplace=True)]
        c_in = c
    return nn.Sequential(*layers)


class _BasicBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = (nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False),
                                         nn.BatchNorm2d(c_out))
                           if stride != 1 or c_in != c_out else None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + (x if self.downsample is None else self.downsample(x)))


class ResNet18Trunk(nn.Module):
    """ResNet-18 without its pooling and classifier; torchvision's parameter names."""

    def __init__(self, stages: int = 4):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        widths, c_in = (64, 128, 256, 512)[:stages], 64
        for i, c in enumerate(widths):
            stride = 1 if i == 0 else 2
            setattr(self, f"layer{i + 1}", nn.Sequential(_BasicBlock(c_in, c, stride),
                                                         _BasicBlock(c, c, 1)))
            c_in = c
        self.stages = stages

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        for i in range(self.stages):
            x = getattr(self, f"layer{i + 1}")(x)
        return x


def build_backbone(cfg: BackboneConfig) -> nn.Module:
    if cfg.arch == "mavp-cnn":
        return mavp_cnn(cfg.channels, cfg.groups)
    return ResNet18Trunk(cfg.resnet_stages)


# ------------------------------------------------------------------------------ the encoder
class FrozenEncoder(nn.Module):
    """A loaded frozen encoder (eval mode, no gradients); see the module docstring.

    ``sha256``: of the weights file; ``key``: of the weights and the config (the features'
    identity); ``source``: the path it was loaded from."""

    def __init__(self, cfg: BackboneConfig, backbone: nn.Module, sha256: str = "",
                 source: str = ""):
        super().__init__()
        self.cfg, self.backbone, self.sha256, self.source = cfg, backbone, sha256, source
        self.register_buffer("mean", torch.tensor(cfg.pixel_mean).view(1, 3, 1, 1),
                             persistent=False)
        self.register_buffer("std", torch.tensor(cfg.pixel_std).view(1, 3, 1, 1),
                             persistent=False)
        self.requires_grad_(False)
        self.eval()

    @property
    def key(self) -> str:
        doc = {"schema": ENCODER_SCHEMA, "weights_sha256": self.sha256,
               "backbone": self.cfg.to_json()}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]

    @property
    def image_size(self) -> tuple[int, int]:
        return tuple(self.cfg.image_size)

    @property
    def feature_shape(self) -> tuple[int, int, int]:
        return self.cfg.feature_shape

    def train(self, mode: bool = True) -> FrozenEncoder:
        return super().train(False)  # frozen: BatchNorm keeps its running statistics

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (N, 3, H, W) float in [0, 1] at ``image_size`` -> (N, C, h, w) float32."""
        return self.backbone((images - self.mean) / self.std)

    def resize(self, image: np.ndarray) -> np.ndarray:
        """(H', W', 3) uint8 of any size -> (H, W, 3) at ``image_size`` (cv2.INTER_AREA)."""
        w, h = self.image_size
        return image if image.shape[:2] == (h, w) else cv2.resize(
            image, (w, h), interpolation=cv2.INTER_AREA)

    @torch.no_grad()
    def features(self, images_u8, batch_size: int = 64) -> torch.Tensor:
        """(N, H, W, 3) uint8 (numpy or torch) at ``image_size`` -> (N, C, h, w) float32,
        computed ``batch_size`` images at a time."""
        x = torch.as_tensor(np.asarray(images_u8))
        w, h = self.image_size
        if x.ndim != 4 or tuple(x.shape[1:]) != (h, w, 3) or x.dtype != torch.uint8:
            raise ValueError(f"expected (N, {h}, {w}, 3) uint8 images, got {tuple(x.shape)} "
                             f"{x.dtype}")
        c, fh, fw = self.feature_shape
        out = torch.empty((len(x), c, fh, fw), dtype=torch.float32)
        for i in range(0, len(x), batch_size):
            chunk = x[i:i + batch_size].permute(0, 3, 1, 2).float().div_(255.0)
            out[i:i + batch_size] = self(chunk).float()
        return out


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_frozen_encoder(path: str | Path, cfg: BackboneConfig, backbone: nn.Module,
                        info: dict | None = None) -> str:
    """Write ``path`` (safetensors, the config in its metadata) and ``path`` .json (the
    config, ``info`` and the file's sha256); returns the sha256."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {f"backbone.{k}": v.detach().contiguous().cpu()
               for k, v in backbone.state_dict().items()}
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    save_file(tensors, tmp, metadata={META_KEY: json.dumps(cfg.to_json(), sort_keys=True)})
    tmp.replace(path)
    sha = file_sha256(path)
    side = {"schema": ENCODER_SCHEMA, "backbone": cfg.to_json(), "sha256": sha, **(info or {})}
    path.with_suffix(".json").write_text(json.dumps(side, indent=1))
    return sha


def _config_of(path: Path, metadata: dict | None) -> BackboneConfig:
    side = path.with_suffix(".json")
    if metadata and META_KEY in metadata:
        return BackboneConfig.from_json(json.loads(metadata[META_KEY]))
    if side.is_file():
        doc = json.loads(side.read_text())
        return BackboneConfig.from_json(doc.get("backbone", doc))
    raise ValueError(
        f"{path}: no encoder config; it is neither a file from `mavp policy pretrain` (config "
        f"in its metadata) nor has a sidecar {side.name}. For your own weights write {side} "
        f"as {{\"backbone\": {{\"arch\": \"resnet18\", \"image_size\": [128, 96]}}}} "
        f"(arch one of {ARCHS})")


def load_frozen_encoder(path: str | Path, config: dict | None = None,
                        sha256: str | None = None) -> FrozenEncoder:
    """Load a frozen encoder file; ``config`` (a ``BackboneConfig`` JSON dict) overrides the
    file's own; ``sha256``: raise unless the file has this hash. Every problem with the file
    is one ``ValueError`` (``FileNotFoundError`` if it is missing) that names it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"frozen encoder {path} does not exist")
    digest = file_sha256(path)
    if sha256 is not None and digest != sha256:
        raise ValueError(f"frozen encoder {path} has sha256 {digest[:16]}..., the run "
                         f"recorded {sha256[:16]}...: the file was changed or replaced")
    try:
        with safe_open(str(path), framework="pt") as f:
            metadata = f.metadata()
        tensors = load_file(path)
    except (SafetensorError, OSError, ValueError) as e:
        raise ValueError(f"{path} is not a safetensors file ({e}); a frozen encoder is "
                         "weights saved with safetensors.torch.save_file") from None
    cfg = BackboneConfig.from_json(config) if config is not None else _config_of(path, metadata)
    backbone = build_backbone(cfg)
    weights = {}
    for k, v in tensors.items():
        for prefix in ("backbone.", "module."):
            k = k.removeprefix(prefix)
        if not k.startswith("fc."):
            weights[k] = v
    expected = backbone.state_dict()
    missing = sorted(set(expected) - set(weights))
    unexpected = sorted(set(weights) - set(expected))
    wrong = sorted(k for k in set(expected) & set(weights)
                   if tuple(expected[k].shape) != tuple(weights[k].shape))
    if missing or unexpected or wrong:
        parts = []
        if missing:
            parts.append(f"missing {len(missing)} (e.g. {missing[:3]})")
        if unexpected:
            parts.append(f"unexpected {len(unexpected)} (e.g. {unexpected[:3]})")
        if wrong:
            parts.append(f"wrong shape {wrong[:3]}: file {[tuple(weights[k].shape) for k in wrong[:3]]}"
                         f", {cfg.arch} {[tuple(expected[k].shape) for k in wrong[:3]]}")
        raise ValueError(f"{path} does not hold {cfg.arch} weights for config "
                         f"{cfg.to_json()}: tensors " + "; ".join(parts))
    backbone.load_state_dict(weights, strict=True)
    return FrozenEncoder(cfg, backbone.float(), digest, str(path))


def frozen_record(frozen: FrozenEncoder) -> dict:
    """What config.json records of a run's frozen encoder (``load_run_encoder`` reads it)."""
    return {"source": str(Path(frozen.source).resolve()), "file": FROZEN_FILE,
            "sha256": frozen.sha256, "key": frozen.key, "backbone": frozen.cfg.to_json(),
            "image_size": list(frozen.image_size),
            "feature_shape": list(frozen.feature_shape)}


def load_run_encoder(run_dir, record: dict) -> FrozenEncoder:
    """The frozen encoder a run recorded: its copy in the run, checked against the sha256."""
    path = Path(run_dir) / record.get("file", FROZEN_FILE)
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} was trained on a frozen encoder but has no "
                                f"{path.name}; copy {record.get('source')} (sha256 "
                                f"{record['sha256'][:16]}...) there")
    return load_frozen_encoder(path, config=record["backbone"], sha256=record["sha256"])


# ------------------------------------------------------------------------------ feature cache
class FeatureCache:
    """Features of image sequences, on disk, keyed by encoder and image content::

        ROOT/<encoder.key>/<sha256 of the uint8 images, 24 hex>.safetensors       "features"
        ROOT/<encoder.key>/src-<sha256 of a source description, 24 hex>.safetensors

    A changed encoder has another key, so its features are recomputed, never mixed up; the
    content hash means any run (or dataset) with the same frames at the same size shares
    them. ``features_of`` keys by where the images come from instead (a video file's recorded
    sha256, the episode's part of it, the size and the decoder), so that a hit decodes
    nothing. ``root`` None keeps nothing on disk."""

    def __init__(self, root: str | Path | None):
        self.root = Path(root) if root is not None else None
        self.hits = self.misses = 0

    def features(self, encoder: FrozenEncoder, images_u8: np.ndarray) -> torch.Tensor:
        """(T, H, W, 3) uint8 at the encoder's size -> (T, C, h, w) float32."""
        images_u8 = np.ascontiguousarray(images_u8)
        if self.root is None:
            self.misses += 1
            return encoder.features(images_u8)
        h = hashlib.sha256(repr(images_u8.shape).encode())
        h.update(memoryview(images_u8).cast("B"))
        path = self.root / encoder.key / f"{h.hexdigest()[:24]}.safetensors"
        hit = self._read(path, len(images_u8), encoder)
        return hit if hit is not None else self._compute(path, encoder, images_u8)

    def features_of(self, encoder: FrozenEncoder, source: str, frames: int,
                    load: Callable[[], np.ndarray]) -> torch.Tensor:
        """The features of the ``frames`` images that ``load()`` returns ((T, H, W, 3) uint8 at
        the encoder's size), keyed by ``source``: a description that names that content
        wherever it lies (e.g. a video file's sha256, the span, the size and the decoder's
        version); ``load`` runs only on a miss. -> (T, C, h, w) float32."""
        if self.root is None:
            self.misses += 1
            return encoder.features(np.ascontiguousarray(load()))
        digest = hashlib.sha256(source.encode()).hexdigest()[:24]
        path = self.root / encoder.key / f"src-{digest}.safetensors"
        hit = self._read(path, frames, encoder)
        if hit is not None:
            return hit
        images_u8 = np.ascontiguousarray(load())
        if len(images_u8) != frames:
            raise ValueError(f"{source}: {len(images_u8)} images, expected {frames}")
        return self._compute(path, encoder, images_u8)

    def _read(self, path: Path, frames: int, encoder: FrozenEncoder) -> torch.Tensor | None:
        if path.is_file():
            try:
                feats = load_file(path)["features"]
                if tuple(feats.shape) == (frames, *encoder.feature_shape):
                    self.hits += 1
                    return feats
            except (SafetensorError, OSError, KeyError):
                pass  # a damaged entry is recomputed
        return None

    def _compute(self, path: Path, encoder: FrozenEncoder, images_u8: np.ndarray) -> torch.Tensor:
        self.misses += 1
        feats = encoder.features(images_u8)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + f".tmp{os.getpid()}")
        save_file({"features": feats.contiguous()}, tmp,
                  metadata={"schema": FEATURES_SCHEMA, "encoder_key": encoder.key,
                            "encoder_sha256": encoder.sha256})
        tmp.replace(path)
        return feats
