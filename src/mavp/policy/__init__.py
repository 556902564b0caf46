"""Visuomotor policies: variants, normalisation, pose-noise augmentation, the shared
observation encoder, ACT, Diffusion Policy and Flow Matching (one DiT), training (single
process or torchrun DDP) and the loaded runtime policy.

Public entry points (imported lazily, so that ``import mavp.policy`` loads no torch)::

    train_policy(dataset, out_dir, policy="act" | "dp" | "fm", variant="map-pose",
                 preset="cpu") -> Path
    load_policy(run_dir) -> LoadedPolicy
    VARIANTS, VariantSpec, get_variant, EpisodeArrays, ArrayDataset, TemporalEnsembler
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "train_policy": "mavp.policy.train",
    "load_policy": "mavp.policy.runtime",
    "LoadedPolicy": "mavp.policy.runtime",
    "VARIANTS": "mavp.policy.variants",
    "VariantSpec": "mavp.policy.variants",
    "get_variant": "mavp.policy.variants",
    "EpisodeArrays": "mavp.policy.samples",
    "ArrayDataset": "mavp.policy.samples",
    "Normalizer": "mavp.policy.normalize",
    "PoseNoise": "mavp.policy.augment",
    "TemporalEnsembler": "mavp.policy.ensemble",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'mavp.policy' has no attribute {name!r}")
