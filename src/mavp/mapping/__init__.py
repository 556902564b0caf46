"""Shared static map construction from demonstrations (the paper's Sec. III-A).

    build_map(data, out, variant="full", config=MapConfig()) -> Path   the map folder
    load_map(path) -> Map                                              verified on load
    show_map(map, out_dir) -> list[Path]                               PNGs (+ rerun)
    evaluate_reference_poses(map, dataset) -> dict                     SIMULATION ONLY

Stages, one module each: ``sampling`` -> ``arm_masks`` (A) -> ``dynamic_masks`` (D) ->
``masks`` (M, Eq. 1) -> ``features`` -> ``retrieval`` + ``pairs`` -> ``matching`` +
``reconstruction`` (COLMAP) -> ``map_frame``. ``VARIANTS`` are the rows of Table IV.
Heavy dependencies (pycolmap, torch for learned features) are imported where they are used.
Nothing here imports the simulator: the mask metrics against its segmentation are
``mavp.eval.segmentation``.
"""

import sys

if "pycolmap" in sys.modules and "cv2" not in sys.modules:
    # pycolmap 4.2.1 exports its own zlib; loaded before OpenCV it breaks OpenCV's (and
    # Pillow's) PNG encoder with a heap corruption that aborts the process.
    raise ImportError("import mavp.mapping (or cv2) before pycolmap: pycolmap's bundled zlib, "
                      "loaded first, makes OpenCV's PNG writer abort the process")
import cv2  # noqa: E402,F401  (must be loaded before pycolmap, see above)

from mavp.mapping.config import VARIANTS, MapConfig, Variant, get_variant  # noqa: E402
from mavp.mapping.mapfile import Map, MapError, load_map  # noqa: E402


def build_map(*args, **kwargs):
    from mavp.mapping.pipeline import build_map as _build_map

    return _build_map(*args, **kwargs)


def show_map(*args, **kwargs):
    from mavp.mapping.show import show_map as _show_map

    return _show_map(*args, **kwargs)


def evaluate_reference_poses(*args, **kwargs):
    from mavp.mapping.evaluate import evaluate_reference_poses as _evaluate

    return _evaluate(*args, **kwargs)


build_map.__doc__ = "See mavp.mapping.pipeline.build_map."
show_map.__doc__ = "See mavp.mapping.show.show_map."
evaluate_reference_poses.__doc__ = "SIMULATION ONLY. See mavp.mapping.evaluate."

__all__ = ["VARIANTS", "Map", "MapConfig", "MapError", "Variant", "build_map",
           "evaluate_reference_poses", "get_variant", "load_map", "show_map"]
