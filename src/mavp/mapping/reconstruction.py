"""Stage 7: matching into a COLMAP database, two-view verification, incremental mapping.

The database holds the two head cameras (PINHOLE, calibrated), the stereo rig (right camera
fixed at its calibrated pose relative to the left one; each time step is one rig frame), the
masked keypoints and the raw matches of the selected pairs. COLMAP verifies every pair
(RANSAC on E/F/H), then the incremental mapper registers frames and triangulates points with
bundle adjustment that keeps intrinsics and the rig fixed, so the map has the metric scale
of the calibrated baseline.
"""

from __future__ import annotations

import shutil
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavp.mapping.features import Features
from mavp.mapping.layout import MapLayout, read_mask
from mavp.mapping.progress import progress

VERIFY_MAX_ERROR_PX = 2.0


@contextmanager
def colmap_log_level(quiet: bool):
    """While active, COLMAP logs errors only (quiet) or as configured; restored after."""
    pc = _pycolmap()
    before = pc.logging.minloglevel
    if quiet:
        pc.logging.minloglevel = max(before, 2)
    try:
        yield
    finally:
        pc.logging.minloglevel = before


def _pycolmap():
    import cv2  # noqa: F401  (before pycolmap: see mavp/mapping/__init__.py)
    import pycolmap

    return pycolmap


def build_database(layout: MapLayout, features: dict[str, Features],
                   pairs: dict[tuple[str, str], list[str]], matcher,
                   show_progress: bool = True, min_num_inliers: int = 15,
                   max_trials: int = 10_000) -> dict[str, Any]:
    """Write database.db (cameras, rig, images, keypoints, raw matches) and verify the pairs.
    Returns match statistics."""
    pc = _pycolmap()
    refs = layout.read_references()
    path = layout.database_path
    if path.exists():
        path.unlink()
    db = pc.Database.open(str(path))
    try:
        cam_ids = {}
        for role, c in refs["cameras"].items():
            cam = pc.Camera(model="PINHOLE", width=c["width"], height=c["height"],
                            params=np.asarray(c["params"], float))
            cam_ids[role] = db.write_camera(cam)
        image_ids = {}
        for r in refs["images"]:
            img = pc.Image(name=r["name"], camera_id=cam_ids[r["role"]])
            image_ids[r["name"]] = db.write_image(img)
            kp = features[r["name"]].keypoints.astype(np.float32).reshape(-1, 2)
            db.write_keypoints(image_ids[r["name"]], kp)
        right_from_left = np.asarray(refs["right_from_left"], float)
        rig = pc.RigConfig(cameras=[
            pc.RigConfigCamera(ref_sensor=True, image_prefix="left/", cam_from_rig=pc.Rigid3d()),
            pc.RigConfigCamera(image_prefix="right/",
                               cam_from_rig=pc.Rigid3d(right_from_left[:3, :4])),
        ])
        pc.apply_rig_config([rig], db)
        sizes = {role: (c["width"], c["height"]) for role, c in refs["cameras"].items()}
        role = {r["name"]: r["role"] for r in refs["images"]}
        raw = []
        for a, b in progress(list(pairs), desc=f"matching ({matcher.name})", unit="pair",
                             enabled=show_progress):
            m = matcher.match(features[a], features[b], sizes[role[a]], sizes[role[b]])
            db.write_matches(image_ids[a], image_ids[b], np.ascontiguousarray(m, np.uint32))
            raw.append(len(m))
    finally:
        db.close()
    opts = pc.TwoViewGeometryOptions()
    opts.min_num_inliers = min_num_inliers
    opts.detect_watermark = False  # rendered / camera images carry no watermark
    opts.ransac.max_error = VERIFY_MAX_ERROR_PX
    opts.ransac.max_num_trials = max_trials
    pc.verify_matches(str(path), str(layout.pairs_path), options=opts)
    db = pc.Database.open(str(path))
    try:
        _, geometries = db.read_two_view_geometries()
        inliers = [len(g.inlier_matches) for g in geometries]
    finally:
        db.close()
    verified = [n for n in inliers if n >= min_num_inliers]
    return {"pairs": len(raw), "raw_matches_mean": float(np.mean(raw)) if raw else 0.0,
            "verified_pairs": len(verified),
            "inliers_mean": float(np.mean(verified)) if verified else 0.0}


@dataclass(frozen=True)
class ReconstructionSettings:
    min_num_matches: int = 15
    num_threads: int = -1
    seed: int = 0
    min_frame_links: int = 50
    max_moving_view_fraction: float = 0.2


def frame_links(rec) -> dict[int, int]:
    """Registered rig frame -> number of its 3-D points that another frame also observes.
    A frame held only by the points its own stereo pair triangulated can drift anywhere."""
    frame_of = {i: im.frame_id for i, im in rec.images.items()}
    links = dict.fromkeys(rec.reg_frame_ids(), 0)
    for point in rec.points3D.values():
        frames = {frame_of[el.image_id] for el in point.track.elements}
        if len(frames) > 1:
            for f in frames:
                links[f] = links.get(f, 0) + 1
    return links


def prune_weak_frames(rec, min_links: int) -> list[str]:
    """Deregister frames with fewer than ``min_links`` shared points; their image names."""
    links = frame_links(rec)
    weak = [f for f, n in links.items() if n < min_links]
    names = sorted(im.name for im in rec.images.values() if im.frame_id in weak)
    for f in weak:
        rec.deregister_frame(f)
    return names


def moving_view_fraction(points: np.ndarray, views) -> np.ndarray:
    """For each point (N, 3, world frame): the fraction of the views that see its position (in
    front of the camera, projecting inside the image) whose dynamic mask covers its
    projection; 0 where no view sees it. ``views``: iterable of (project, cam_from_world (3, 4),
    mask (H, W) bool), ``project`` mapping (M, 3) camera-frame points to (M, 2) pixels in
    COLMAP's convention (pixel centres at +0.5)."""
    points = np.asarray(points, float).reshape(-1, 3)
    seen = np.zeros(len(points))
    covered = np.zeros(len(points))
    for project, cam_from_world, mask in views:
        cam_from_world = np.asarray(cam_from_world, float)
        Xc = points @ cam_from_world[:, :3].T + cam_from_world[:, 3]
        front = np.where(Xc[:, 2] > 1e-3)[0]
        if not len(front):
            continue
        uv = np.asarray(project(Xc[front]), float)
        h, w = mask.shape
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        idx, uv = front[inside], uv[inside]
        seen[idx] += 1
        covered[idx] += mask[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    return np.divide(covered, seen, out=np.zeros_like(covered), where=seen > 0)


def drop_moving_landmarks(rec, dynamic_mask, max_fraction: float) -> int:
    """Delete the 3-D points of ``rec`` whose position lies in a dynamic mask in more than
    ``max_fraction`` of the registered images that see it (``moving_view_fraction``).

    A feature is never taken inside a mask, but the masks miss a moving thing in some
    frames (a belt's slats where the flow check fails); a landmark triangulated there sits
    where the masks of the other images that view it keep reporting motion. ``dynamic_mask``:
    image name -> (H, W) bool. Returns the number of points deleted."""
    if max_fraction >= 1.0 or rec.num_points3D() == 0:
        return 0
    ids = np.array(sorted(rec.points3D), dtype=np.int64)
    xyz = np.stack([rec.points3D[int(i)].xyz for i in ids])
    views = ((rec.cameras[im.camera_id].img_from_cam, im.cam_from_world().matrix(),
              dynamic_mask(im.name)) for im in rec.images.values() if im.has_pose)
    drop = ids[moving_view_fraction(xyz, views) > max_fraction]
    for i in drop:
        rec.delete_point3D(int(i))
    return int(len(drop))


def reconstruct(layout: MapLayout, settings: ReconstructionSettings,
                show_progress: bool = True) -> dict[str, Any]:
    """Incremental mapping with fixed intrinsics and rig; writes the largest model to sparse/.
    Returns {"components": [registered images per model, largest first]}."""
    pc = _pycolmap()
    work = layout.root / "work" / "models"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    opts = pc.IncrementalPipelineOptions()
    opts.min_num_matches = settings.min_num_matches
    opts.num_threads = settings.num_threads
    opts.random_seed = settings.seed
    # Fixed calibration: intrinsics and the stereo rig stay as calibrated, so the map's
    # scale is the baseline's (FINDINGS.md: scale error <= 0.13 %).
    opts.ba_refine_focal_length = False
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = False
    opts.ba_refine_sensor_from_rig = False
    opts.mapper.abs_pose_refine_focal_length = False
    opts.mapper.abs_pose_refine_extra_params = False
    opts.mapper.num_threads = settings.num_threads
    opts.mapper.random_seed = settings.seed
    opts.extract_colors = True
    bar = None
    if show_progress:
        from tqdm import tqdm

        n = len(layout.read_references()["frames"])  # COLMAP registers rig frames
        bar = tqdm(total=n, desc="reconstruction", unit="frame", leave=False)

    def next_image():
        if bar is not None:
            bar.update(1)

    models = pc.incremental_mapping(str(layout.database_path), str(layout.image_dir), str(work),
                                    options=opts, next_image_callback=next_image)
    if bar is not None:
        bar.close()
    ranked = sorted(models.values(), key=lambda r: r.num_reg_images(), reverse=True)
    if layout.sparse_dir.exists():
        shutil.rmtree(layout.sparse_dir)
    layout.sparse_dir.mkdir(parents=True)
    weak: list[str] = []
    moving = 0
    rebundle_s = rebundle_filtered = None
    if ranked:
        moving = drop_moving_landmarks(
            ranked[0], lambda name: read_mask(layout.dynamic_mask_path(name)),
            settings.max_moving_view_fraction)
        if moving:
            # The mapper's bundle adjustments ran with those points; without them the frames
            # that leaned on them move back (conveyor_picking: reference cameras at the belt
            # 2-9 cm off before this, at most 2.3 cm after).
            t0 = time.perf_counter()
            rebundle_filtered = rebundle(ranked[0], settings.num_threads)
            rebundle_s = round(time.perf_counter() - t0, 2)
        weak = prune_weak_frames(ranked[0], settings.min_frame_links)
        ranked[0].write_binary(str(layout.sparse_dir))
    shutil.rmtree(work)
    return {"components": [int(r.num_reg_images()) for r in ranked], "weak_images": weak,
            "moving_landmarks_removed": moving, "rebundle_s": rebundle_s,
            "rebundle_filtered_observations": rebundle_filtered}


def rebundle(rec, num_threads: int = -1) -> int:
    """Global bundle adjustment of ``rec`` in place, intrinsics and stereo rig held fixed as
    in mapping (the map keeps the baseline's metric scale), then COLMAP's mapper filters
    (reprojection error over 4 px, triangulation angle under 1.5 deg, negative depth: a
    two-view point can end up behind its cameras). Returns the observations filtered."""
    pc = _pycolmap()
    opts = pc.BundleAdjustmentOptions()
    opts.refine_focal_length = False
    opts.refine_principal_point = False
    opts.refine_extra_params = False
    opts.refine_sensor_from_rig = False
    opts.print_summary = False
    if num_threads > 0:
        opts.ceres.solver_options.num_threads = num_threads
    pc.bundle_adjustment(rec, opts)
    mapper = pc.IncrementalPipelineOptions().mapper
    filtered = int(pc.ObservationManager(rec).filter_all_points3D(mapper.filter_max_reproj_error,
                                                                  mapper.filter_min_tri_angle))
    rec.update_point_3d_errors()
    return filtered


def read_reconstruction(sparse_dir: Path):
    """The COLMAP model in sparse/ (pycolmap.Reconstruction), or None when it is empty."""
    pc = _pycolmap()
    if not (sparse_dir / "images.bin").exists():
        return None
    return pc.Reconstruction(str(sparse_dir))


def colmap_from_cams(rec) -> dict[str, np.ndarray]:
    """Registered image name -> colmap_from_cam (4, 4)."""
    out = {}
    for image in rec.images.values():
        if not image.has_pose:
            continue
        cam_from_world = np.eye(4)
        cam_from_world[:3, :4] = image.cam_from_world().matrix()
        out[image.name] = np.linalg.inv(cam_from_world)
    return out


def quality_report(rec, selected: int, components: list[int], thresholds: dict[str, float],
                   right_from_left: np.ndarray, floor: dict[str, float] | None = None,
                   weak_images: list[str] | None = None,
                   moving_landmarks_removed: int | None = None) -> dict[str, Any]:
    """The map's quality block (CONTRACT.md): complete = one connected model that registers
    every selected image and passes every check. ``floor``: the map-frame fit's residuals
    (``map_frame.fit_map_frame``); every base pose lies on the floor, so a distorted map shows
    there without any ground truth. ``weak_images``: images dropped as weakly linked;
    ``moving_landmarks_removed``: points dropped by ``drop_moving_landmarks``."""
    registered = int(rec.num_reg_images()) if rec is not None else 0
    points = int(rec.num_points3D()) if rec is not None else 0
    reproj = float(rec.compute_mean_reprojection_error()) if points else float("nan")
    track = float(rec.compute_mean_track_length()) if points else 0.0
    baseline_err = _baseline_error_mm(rec, right_from_left) if rec is not None else None
    checks = {
        "single_component": {"value": len(components), "threshold": 1,
                             "passed": len(components) == 1},
        "all_registered": {"value": registered, "threshold": selected,
                           "passed": registered == selected},
        "reprojection": {"value": reproj, "threshold": thresholds["reprojection"],
                         "passed": bool(np.isfinite(reproj)
                                        and reproj <= thresholds["reprojection"])},
        "track_length": {"value": track, "threshold": thresholds["track_length"],
                         "passed": track >= thresholds["track_length"]},
        "points": {"value": points, "threshold": thresholds["points"],
                   "passed": points >= thresholds["points"]},
    }
    if floor is not None and "floor_residual_rms_m" in floor:
        checks["floor_residual_cm"] = {
            "value": floor["floor_residual_rms_m"] * 100,
            "threshold": thresholds["floor_residual_cm"],
            "passed": floor["floor_residual_rms_m"] * 100 <= thresholds["floor_residual_cm"]}
        checks["base_tilt_deg"] = {
            "value": floor["base_tilt_rms_deg"], "threshold": thresholds["base_tilt_deg"],
            "passed": floor["base_tilt_rms_deg"] <= thresholds["base_tilt_deg"]}
    if baseline_err is not None:
        # The rig is held fixed, so this only fails if COLMAP did not honour it.
        checks["stereo_baseline_mm"] = {"value": baseline_err, "threshold": 1.0,
                                        "passed": baseline_err <= 1.0}
    return {"complete": all(c["passed"] for c in checks.values()),
            "components": len(components), "component_sizes": components,
            "selected_images": selected, "registered_images": registered, "points": points,
            "mean_reprojection_error_px": reproj, "mean_track_length": track,
            "weakly_linked_images_removed": list(weak_images or []),
            "moving_landmarks_removed": int(moving_landmarks_removed or 0), "checks": checks}


def _baseline_error_mm(rec, right_from_left: np.ndarray) -> float | None:
    poses = colmap_from_cams(rec)
    expected = float(np.linalg.norm(right_from_left[:3, 3]))
    errs = []
    for name, T in poses.items():
        if name.startswith("left/"):
            other = poses.get("right/" + name[len("left/"):])
            if other is not None:
                errs.append(abs(np.linalg.norm(T[:3, 3] - other[:3, 3]) - expected))
    return float(np.max(errs) * 1000) if errs else None
