"""``build_map``: the shared static map of a task's scene from its demonstrations (Sec. III-A).

The pipeline reads as the paper's: sample stereo references, mask the robot (A) and dynamic
regions (D), keep M = (1 - A)(1 - D), extract and match features over temporal, retrieval and
stereo pairs, verify and reconstruct with COLMAP at metric scale, and express the result in a
gravity-aligned map frame. Each stage writes files into the map folder and a marker with the
settings it ran with; a rerun skips every stage whose settings (and upstream stages) are
unchanged.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

from mavp.mapping.config import MapConfig, get_variant
from mavp.mapping.layout import MapLayout, run_stage, settings_key, sha256_file
from mavp.mapping.mapfile import FORMAT, FORMAT_VERSION, mavp_version, write_meta

log = logging.getLogger(__name__)


def _dataset(data):
    from mavp.data import Dataset

    return data if isinstance(data, Dataset) else Dataset(data)


def build_map(data, out: str | Path, variant: str = "full", config: MapConfig | None = None,
              progress: bool = True, colmap_log: bool = False, skip_unreadable: bool = False) -> Path:
    """Build the map of dataset ``data`` (a path or ``mavp.data.Dataset``) into folder ``out``.

    ``variant``: one of ``mavp.mapping.VARIANTS`` (the paper's Table IV rows). ``progress``:
    tqdm bars on stderr; ``colmap_log``: let COLMAP log its INFO lines (off: errors only).
    Returns the map folder; ``load_map(out)`` opens it. The map is written even when it is
    incomplete (``meta.json`` quality.complete tells); errors in the inputs raise ValueError.
    ``out`` must be new, empty, or a map folder (``is_map_folder``): a rerun resumes it. With the
    default episodes, an unreadable episode is an error unless ``skip_unreadable``.
    """
    from mavp.io_safety import claim_output_dir
    from mavp.mapping.reconstruction import colmap_log_level

    claim_output_dir(out, is_map_folder, f"map (meta.json of format {FORMAT!r}, or stage markers in stages/)")
    with colmap_log_level(quiet=not colmap_log):
        return _build_map(data, out, variant, config, progress, skip_unreadable)


def is_map_folder(root: str | Path) -> bool:
    """Whether ``root`` holds a map, finished (meta.json of the map format) or not (stage markers)."""
    from mavp.io_safety import json_field

    layout = MapLayout(root)
    return json_field(layout.meta_path, "format") == FORMAT or any(layout.stage_dir.glob("*.json"))


def _processes(num_threads: int) -> int:
    """Worker processes for the per-demonstration stages: ``num_threads``, or the cores for -1."""
    return max(1, os.cpu_count() or 1) if num_threads == -1 else num_threads


def _build_map(data, out: str | Path, variant: str, config: MapConfig | None,
               progress: bool, skip_unreadable: bool = False) -> Path:
    from mavp.mapping import (
        arm_masks,
        dynamic_masks,
        features,
        map_frame,
        masks,
        matching,
        pairs,
        reconstruction,
        retrieval,
        sampling,
    )
    from mavp.robot.cameras import stereo_cameras
    from mavp.robot.kinematics import RobotModel

    t_start = time.perf_counter()
    config = config or MapConfig()
    var = get_variant(variant)
    dataset = _dataset(data)
    episodes = _episodes(dataset, config, skip_unreadable)
    layout = MapLayout(out)
    layout.root.mkdir(parents=True, exist_ok=True)
    model = RobotModel.from_dataset(dataset)
    left, right = stereo_cameras(dataset.calibration)
    if model.camera(left).parent_link != model.camera(right).parent_link:
        raise ValueError(f"the stereo cameras {left!r} and {right!r} hang on different links; "
                         "a fixed stereo rig needs one parent link")
    fingerprint = sampling.dataset_fingerprint(dataset, episodes)
    urdf = dataset.mavp_file_path((dataset.calibration.get("robot") or {}).get("urdf",
                                                                               "robot.urdf"))
    c = config
    timings: dict[str, float] = {}
    cpu: dict[str, float | None] = {}
    skipped: list[str] = []

    def stage(name: str, settings: dict[str, Any], outputs: list[Path], fn) -> str:
        before = layout.read_marker(name)
        timings[name] = round(run_stage(layout, name, settings, outputs, fn, log.info), 3)
        after = layout.read_marker(name)
        cpu[name] = after.get("cpu_seconds")
        if before and before.get("key") == after.get("key") and before.get("finished"):
            skipped.append(name)
        return settings_key(settings)

    # 1. reference sampling
    k_sample = stage("sampling", {"dataset": fingerprint, "episodes": episodes,
                                  "pairs_per_episode": c.pairs_per_episode,
                                  "max_turn_deg": c.max_turn_deg, "cameras": [left, right]},
                     [layout.references_path, layout.image_dir],
                     lambda: sampling.sample_references(dataset, layout, model, episodes,
                                                        c.pairs_per_episode, c.max_turn_deg,
                                                        progress))
    # 2. robot-arm masks A (always made: the dynamic masks and the overlays use them)
    k_arm = stage("arm_masks", {"up": k_sample, "dilate_px": c.arm_mask_dilate_px,
                                "urdf": sha256_file(urdf)},
                  [layout.arm_mask_dir],
                  lambda: arm_masks.build_arm_masks(layout, model, c.arm_mask_dilate_px,
                                                    show_progress=progress))
    # 3. dynamic-region masks D (kept in every variant, as in the paper)
    masker = dynamic_masks.make_masker(c.dynamic_masks, c.dynamic_residual_px,
                                       c.dynamic_dilate_px, c.vggt4d_entry)
    k_dyn = stage("dynamic_masks", {"up": k_arm, "method": c.dynamic_masks,
                                    "version": dynamic_masks.VERSION,
                                    "gap_frames": c.dynamic_gap_frames,
                                    "residual_px": c.dynamic_residual_px,
                                    "dilate_px": c.dynamic_dilate_px,
                                    "entry": c.vggt4d_entry, "ego_motion": c.dynamic_ego_motion},
                  [layout.dynamic_mask_dir],
                  lambda: dynamic_masks.build_dynamic_masks(dataset, layout, model, masker,
                                                            c.dynamic_gap_frames, progress,
                                                            c.dynamic_ego_motion, _processes(c.num_threads)))
    # 4. M = (1 - A)(1 - D), Eq. 1; the no-arm-mask variant drops A
    k_keep = stage("combined_masks", {"up": [k_arm, k_dyn], "arm": var.arm_mask},
                   [layout.keep_mask_dir],
                   lambda: masks.build_keep_masks(layout, var.arm_mask, True, progress))
    # 5. local features inside M
    extractor = features.make_extractor(c.features, c.max_keypoints, c.superpoint_weights)
    k_feat = stage("features", {"up": k_keep, "features": c.features,
                                "max_keypoints": c.max_keypoints},
                   [layout.features_path],
                   lambda: features.build_features(layout, extractor, progress))
    feats = features.load_features(layout.features_path)

    # 6. global descriptors and pairs
    def make_pairs():
        gd = retrieval.build_global_descriptors(feats, c.vocabulary_words, c.seed)
        gd.save(layout.global_descriptors_path)
        chosen = pairs.select_pairs(layout.read_references(), gd, var.temporal_pairs,
                                    var.retrieval_pairs, var.stereo_pairs, c.temporal_window,
                                    c.retrieval_top_k)
        pairs.write_pairs(layout, chosen)

    k_pairs = stage("pairs", {"up": k_feat, "temporal": var.temporal_pairs,
                              "retrieval": var.retrieval_pairs, "stereo": var.stereo_pairs,
                              "window": c.temporal_window, "top_k": c.retrieval_top_k,
                              "words": c.vocabulary_words, "seed": c.seed},
                    [layout.global_descriptors_path, layout.pairs_path, layout.pairs_info_path],
                    make_pairs)
    # 7a. matching and two-view verification
    matcher_name = var.matcher(c)
    matcher = matching.make_matcher(matcher_name, c.ratio_threshold, c.lightglue_weights)
    match_stats: dict[str, Any] = {}

    def make_matches():
        match_stats.update(reconstruction.build_database(
            layout, feats, pairs.read_pairs(layout), matcher, progress, c.min_num_matches,
            c.verify_max_trials, c.seed))
        (layout.root / "work").mkdir(exist_ok=True)
        _write_small_json(layout.root / "work" / "matching.json", match_stats)

    k_match = stage("matching", {"up": k_pairs, "matcher": matcher_name,
                                 "ratio": c.ratio_threshold, "min_inliers": c.min_num_matches,
                                 "max_trials": c.verify_max_trials, "seed": c.seed},
                    [layout.database_path], make_matches)
    if not match_stats:
        match_stats = _read_small_json(layout.root / "work" / "matching.json")
    # 7b. incremental mapping with fixed intrinsics and rig
    recon_info: dict[str, Any] = {}

    def make_model():
        recon_info.update(reconstruction.reconstruct(
            layout, reconstruction.ReconstructionSettings(c.min_num_matches, c.num_threads,
                                                          c.seed, c.min_frame_links,
                                                          c.max_moving_view_fraction,
                                                          c.odometry_tolerance_cm, c.odometry_tolerance_deg),
            progress))
        _write_small_json(layout.root / "work" / "reconstruction.json", recon_info)

    stage("reconstruction", {"up": k_match, "min_num_matches": c.min_num_matches,
                             "seed": c.seed, "min_frame_links": c.min_frame_links,
                             "max_moving_view_fraction": c.max_moving_view_fraction,
                             "odometry_tolerance": [c.odometry_tolerance_cm, c.odometry_tolerance_deg],
                             # re-seat a frame apart from its demo from the odometry, else drop (4: no
                             # re-seat tried after MAX_FAILED_RESEATS that failed)
                             "odometry_repair": 4,
                             "rebundle_after_moving": 2,  # 2: with the point filters after it
                             # frames left out after the checks: the mapper continued from the
                             # checked model, up to this many times; triangulation seeded too
                             "reregister_rounds": reconstruction.REREGISTER_ROUNDS},
          [layout.sparse_dir], make_model)
    if not recon_info:
        recon_info = _read_small_json(layout.root / "work" / "reconstruction.json")

    # 8. quality and the map frame
    t0 = time.perf_counter()
    refs = layout.read_references()
    rec = reconstruction.read_reconstruction(layout.sparse_dir)
    import numpy as np

    right_from_left = np.asarray(refs["right_from_left"])
    map_from_colmap, frame_diag = np.eye(4), {"up_source": "none (no reconstruction)"}
    odometry = None
    if rec is not None and rec.num_reg_images() > 0:
        bases = map_frame.reference_base_poses(refs, reconstruction.colmap_from_cams(rec))
        map_from_colmap, frame_diag = map_frame.fit_map_frame(np.stack([T for _, T in bases]))
        frame_diag["origin_image"] = bases[0][0]["name"]
        if c.odometry_tolerance_cm is not None:
            tol = (c.odometry_tolerance_cm, c.odometry_tolerance_deg)
            odometry = {"residuals": reconstruction.odometry_residuals(rec, refs, *tol),
                        "outliers": reconstruction.odometry_outliers(rec, refs, *tol)}
    quality = reconstruction.quality_report(
        rec, len(refs["images"]), recon_info.get("components", []),
        {"reprojection": c.max_mean_reprojection_error_px,
         "track_length": c.min_mean_track_length, "points": c.min_points,
         "floor_residual_cm": c.max_floor_residual_cm, "base_tilt_deg": c.max_base_tilt_deg},
        right_from_left, frame_diag, recon_info.get("weak_images"),
        recon_info.get("moving_landmarks_removed"), odometry, recon_info.get("odometry_outliers"),
        recon_info.get("reregistered"))
    timings["map_frame"] = round(time.perf_counter() - t0, 3)
    timings["total"] = round(time.perf_counter() - t_start, 3)
    info = pairs.read_pairs(layout)
    by_source: dict[str, int] = {}
    for srcs in info.values():
        for s in srcs:
            by_source[s] = by_source.get(s, 0) + 1
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "mavp_version": mavp_version(),
        "source_dataset": {"path": str(Path(dataset.root).resolve()), "sha256": fingerprint,
                           "episodes": episodes},
        "variant": var.name, "variant_description": var.description,
        "build_config": c.to_dict(),
        "features": c.features, "matcher": matcher_name,
        "dynamic_masks": c.dynamic_masks,
        "map_from_colmap": map_from_colmap.tolist(),
        "map_frame": frame_diag,
        "quality": quality,
        "pairs": {"pairs": len(info), "by_source": by_source},
        "matching": match_stats,
        "timings_s": timings,
        "cpu_s": cpu,
        "skipped_stages": skipped,
    }
    write_meta(layout, meta)
    log.info("map %s: %s, %d/%d images registered, %d points", layout.root,
             "complete" if quality["complete"] else "INCOMPLETE",
             quality["registered_images"], quality["selected_images"], quality["points"])
    return layout.root


def _episodes(dataset, config: MapConfig, skip_unreadable: bool = False) -> list[int]:
    from mavp.data import readable_episodes

    available = dataset.episode_indices
    if config.episodes is None:
        available = readable_episodes(dataset, skip_unreadable, "map build")
        if not available:
            raise ValueError(f"{dataset.root}: no readable episodes to build a map from")
        return list(available)
    missing = [e for e in config.episodes if e not in available]
    if missing:
        raise ValueError(f"{dataset.root}: episodes {missing} are not readable episodes of "
                         f"the dataset (readable: {available})")
    return list(config.episodes)


def _write_small_json(path: Path, obj) -> None:
    from mavp.mapping.layout import write_json

    write_json(path, obj)


def _read_small_json(path: Path) -> dict[str, Any]:
    import json

    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}
