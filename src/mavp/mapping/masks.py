"""Stage 4: the usable-region mask M = (1 - A)(1 - D) (Eq. 1).

``keep`` masks are written as 8-bit PNGs, 255 where features may be used. They are the size
of their image by construction (checked), so COLMAP's silent fallbacks for a missing or
wrong-sized mask never apply: mavp filters the keypoints itself (``features.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mavp.mapping.layout import MapLayout, read_mask, write_mask
from mavp.mapping.progress import progress


def combine_masks(arm: np.ndarray | None, dynamic: np.ndarray | None,
                  shape: tuple[int, int] | None = None) -> np.ndarray:
    """Eq. 1: M(u) = (1 - A(u)) (1 - D(u)). arm (A), dynamic (D): (H, W) bool, True where
    excluded, or None when that mask is not used. Returns (H, W) bool, True where usable."""
    masks = [m for m in (arm, dynamic) if m is not None]
    if not masks:
        if shape is None:
            raise ValueError("combine_masks needs a shape when both masks are None")
        return np.ones(shape, bool)
    keep = np.ones(masks[0].shape, bool)
    for m in masks:
        if m.shape != keep.shape:
            raise ValueError(f"mask shapes differ: {m.shape} vs {keep.shape}")
        keep &= ~m.astype(bool)
    return keep


def build_keep_masks(layout: MapLayout, use_arm: bool, use_dynamic: bool,
                     show_progress: bool = True) -> Path:
    """Write masks/keep/<image name>.png for every reference image."""
    refs = layout.read_references()
    sizes = {role: (c["height"], c["width"]) for role, c in refs["cameras"].items()}
    for r in progress(refs["images"], desc="combined masks", unit="img", enabled=show_progress):
        shape = sizes[r["role"]]
        arm = read_mask(layout.arm_mask_path(r["name"])) if use_arm else None
        dyn = read_mask(layout.dynamic_mask_path(r["name"])) if use_dynamic else None
        keep = combine_masks(arm, dyn, shape)
        if keep.shape != shape:
            raise ValueError(f"{r['name']}: mask is {keep.shape[::-1]}, image is {shape[::-1]}")
        write_mask(layout.keep_mask_path(r["name"]), keep)
    return layout.keep_mask_dir
