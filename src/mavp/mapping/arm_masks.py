"""Stage 2: robot-arm masks A (Sec. III-A).

The robot model is projected into every reference image from its recorded joint state
(``mavp.robot.projection``: the convex hulls of its visual primitives, clipped at the camera's
near plane). The filled hulls, dilated by a few pixels, form A (255 = robot, 0 = scene).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mavp.mapping.layout import MapLayout, read_mask, write_mask
from mavp.mapping.progress import progress
from mavp.robot.kinematics import RobotModel
from mavp.robot.projection import ArmMaskProjector


def build_arm_masks(layout: MapLayout, model: RobotModel, dilate_px: int,
                    links: tuple[str, ...] | None = None, show_progress: bool = True) -> Path:
    """Write masks/arm/<image name>.png (255 = robot) for every reference image; returns the
    mask folder. Masks already written are kept (a rerun skips finished work)."""
    refs = layout.read_references()
    projector = ArmMaskProjector(model, links)
    for ref in progress(refs["images"], desc="arm masks", unit="img", enabled=show_progress):
        path = layout.arm_mask_path(ref["name"])
        if path.exists():
            continue
        mask = projector.project(np.asarray(ref["state"]), ref["camera"], dilate_px)
        write_mask(path, mask)
    return layout.arm_mask_dir


def arm_mask_coverage(layout: MapLayout) -> float:
    """Mean fraction of reference-image pixels covered by A."""
    refs = layout.read_references()["images"]
    return float(np.mean([read_mask(layout.arm_mask_path(r["name"])).mean() for r in refs]))


__all__ = ["arm_mask_coverage", "build_arm_masks"]
