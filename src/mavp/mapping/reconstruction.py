"""Stage 7: matching into a COLMAP database, two-view verification, incremental mapping.

The database holds the two head cameras (PINHOLE, calibrated), the stereo rig (right camera
fixed at its calibrated pose relative to the left one; each time step is one rig frame), the
masked keypoints and the raw matches of the selected pairs. COLMAP verifies every pair
(RANSAC on E/F/H), then the incremental mapper registers frames and triangulates points with
bundle adjustment that keeps intrinsics and the rig fixed, so the map has the metric scale
of the calibrated baseline.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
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


@contextmanager
def _keep_log_level(pc):
    """Around a pycolmap call that resets COLMAP's log level: ``bundle_adjustment`` sets it
    back to INFO (its option manager re-initialises glog's flags) and logs at INFO before it
    returns. Afterwards the level is the caller's again; while that level hides INFO, the
    call's stderr (file descriptor 2) goes to a temporary file and every line but glog's
    INFO lines is passed on after it, so warnings and errors still show."""
    level = pc.logging.minloglevel
    if level < 1:
        try:
            yield
        finally:
            pc.logging.minloglevel = level
        return
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            pc.logging.minloglevel = level
            held.seek(0)
            shown = [line for line in held.read().decode(errors="replace").splitlines(keepends=True)
                     if not (line[:1] == "I" and line[1:5].isdigit())]  # glog INFO: I<yyyymmdd> ...
            if shown:
                sys.stderr.write("".join(shown))
                sys.stderr.flush()


def _pycolmap():
    import cv2  # noqa: F401  (before pycolmap: see mavp/mapping/__init__.py)
    import pycolmap

    return pycolmap


def build_database(layout: MapLayout, features: dict[str, Features],
                   pairs: dict[tuple[str, str], list[str]], matcher,
                   show_progress: bool = True, min_num_inliers: int = 15,
                   max_trials: int = 10_000, seed: int = 0) -> dict[str, Any]:
    """Write database.db (cameras, rig, images, keypoints, raw matches) and verify the pairs
    (RANSAC seeded with ``seed``: COLMAP's default draws a new seed each run, and the maps of
    two runs differed). Returns match statistics."""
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
    opts.ransac.random_seed = int(seed)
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
    odometry_tolerance_cm: float | None = 10.0
    odometry_tolerance_deg: float = 3.0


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


# Odometry may disagree with a correct map by this fraction of the distance (or turn) it
# measured between two reference frames, on top of the absolute tolerances (the simulator's
# odometry has a per-episode scale error of 1 %, one sigma).
ODOMETRY_RELATIVE_TOLERANCE = 0.05
# Each reference frame is compared with up to this many registered frames either side of it.
ODOMETRY_WINDOW = 2


def _base_poses_by_frame(rec, refs: dict[str, Any]) -> dict[int, tuple[int, int, np.ndarray, np.ndarray]]:
    """Registered rig frame id -> (episode, frame index, colmap_from_base (4, 4), odom_from_base
    (4, 4)), from the left image of each frame (any image when the left one is missing);
    frames whose odometry is missing or not finite are left out."""
    from mavp.geometry import transform_from_pose2d
    from mavp.mapping.map_frame import reference_base_poses

    frame_of = {im.name: im.frame_id for im in rec.images.values()}
    out: dict[int, tuple[int, int, np.ndarray, np.ndarray]] = {}
    for r, colmap_from_base in reference_base_poses(refs, colmap_from_cams(rec)):
        fid = frame_of[r["name"]]
        odom = np.asarray(r.get("odom_pose", [np.nan] * 3), float)
        if (fid in out and r.get("role") != "left") or odom.shape != (3,) or not np.isfinite(odom).all():
            continue
        out[fid] = (int(r["episode"]), int(r["frame"]), colmap_from_base, transform_from_pose2d(odom))
    return out


def _odometry_pairs(rec, refs: dict[str, Any], tolerance_cm: float, tolerance_deg: float
                    ) -> dict[int, tuple[list[int], dict[tuple[int, int], tuple[float, float, float]]]]:
    """Episode -> (its registered frame ids in time order, {(i, j) positions in that list, at
    most ``ODOMETRY_WINDOW`` apart: (disagreement / tolerance, position cm, rotation deg)})."""
    from mavp.geometry import invert

    poses = _base_poses_by_frame(rec, refs)
    episodes: dict[int, list[int]] = {}
    for fid, (ep, _, _, _) in sorted(poses.items(), key=lambda kv: kv[1][:2]):
        episodes.setdefault(ep, []).append(fid)
    out = {}
    for ep, fids in episodes.items():
        pairs: dict[tuple[int, int], tuple[float, float, float]] = {}
        for i in range(len(fids)):
            for j in range(i + 1, min(len(fids), i + ODOMETRY_WINDOW + 1)):
                _, _, Ci, Oi = poses[fids[i]]
                _, _, Cj, Oj = poses[fids[j]]
                rel_map, rel_odom = invert(Ci) @ Cj, invert(Oi) @ Oj
                dp = float(np.linalg.norm(rel_map[:3, 3] - rel_odom[:3, 3]))
                dR = rel_map[:3, :3] @ rel_odom[:3, :3].T  # the odometry is planar: any tilt counts too
                drot = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0))))
                dist = float(np.linalg.norm(rel_odom[:3, 3]))
                turn = float(np.degrees(abs(np.arctan2(rel_odom[1, 0], rel_odom[0, 0]))))
                ratio = max(dp / (tolerance_cm / 100 + ODOMETRY_RELATIVE_TOLERANCE * dist),
                            drot / (tolerance_deg + ODOMETRY_RELATIVE_TOLERANCE * turn))
                pairs[(i, j)] = (ratio, dp * 100, drot)
        out[ep] = (fids, pairs)
    return out


def odometry_residuals(rec, refs: dict[str, Any], tolerance_cm: float, tolerance_deg: float
                       ) -> dict[int, dict[str, float]]:
    """How far each registered reference frame's map pose disagrees with the wheel odometry.

    For every frame and each of up to ``ODOMETRY_WINDOW`` registered frames before and after
    it in the same episode, the base's motion between the two as the map has it (colmap_from_base
    of both, metric because the rig is fixed) is compared with the motion the odometry
    measured. A disagreement is divided by its tolerance, ``tolerance_cm`` (or ``tolerance_deg``
    for the angle of the rotation between the two) plus ``ODOMETRY_RELATIVE_TOLERANCE`` of the
    distance (turn) travelled; a frame's residual is the median over its neighbours. Episodes
    with fewer than 3 registered frames are not judged. Returns frame id -> {"residual":
    tolerances, "position_cm", "rotation_deg"} (the medians of the raw disagreements)."""
    out: dict[int, dict[str, float]] = {}
    for fids, pairs in _odometry_pairs(rec, refs, tolerance_cm, tolerance_deg).values():
        if len(fids) < 3:
            continue
        for i, fid in enumerate(fids):
            mine = np.array([pairs[(min(i, j), max(i, j))]
                             for j in range(max(0, i - ODOMETRY_WINDOW), min(len(fids), i + ODOMETRY_WINDOW + 1))
                             if j != i])
            med = np.median(mine, axis=0)
            out[fid] = {"residual": float(med[0]), "position_cm": float(med[1]), "rotation_deg": float(med[2])}
    return out


def _root(parent: list[int], k: int) -> int:
    """Union-find: the root of ``k`` (compressing the path)."""
    while parent[k] != k:
        parent[k] = parent[parent[k]]
        k = parent[k]
    return k


def odometry_outliers(rec, refs: dict[str, Any], tolerance_cm: float, tolerance_deg: float) -> set[int]:
    """The registered frames the odometry puts apart from the rest of their episode.

    Frames of an episode are linked where their pair (``odometry_residuals``' comparison, up to
    ``ODOMETRY_WINDOW`` frames apart) is within tolerance; the largest linked group is taken as
    right (the earliest on a tie), every other frame of that episode is an outlier. One
    misplaced frame is a group of its own, and the frames on either side stay linked past it;
    a model folded in two keeps its larger part. Episodes with fewer than 3 registered frames
    are not judged."""
    outliers: set[int] = set()
    for fids, pairs in _odometry_pairs(rec, refs, tolerance_cm, tolerance_deg).values():
        if len(fids) < 3:
            continue
        parent = list(range(len(fids)))
        for (a, b), (ratio, _, _) in pairs.items():
            if ratio <= 1.0:
                parent[_root(parent, b)] = _root(parent, a)
        groups: dict[int, list[int]] = {}
        for k in range(len(fids)):
            groups.setdefault(_root(parent, k), []).append(k)
        keep = max(groups.values(), key=lambda g: (len(g), -g[0]))
        outliers |= {fids[k] for k in range(len(fids)) if k not in keep}
    return outliers


# Re-seat tries that may fail before the rest of a model's odometry outliers are deregistered
# without one (``repair_odometry_outliers``).
MAX_FAILED_RESEATS = 3


def _reseat_frame(rec, frame_id: int, colmap_from_base: np.ndarray, base_from_cam: np.ndarray,
                  left_name: str) -> None:
    """Put rig frame ``frame_id`` where its base pose is ``colmap_from_base`` (4, 4)."""
    pc = _pycolmap()
    frame = rec.frames[frame_id]
    image = next(im for im in rec.images.values() if im.name == left_name)
    cam_from_world = np.eye(4)
    cam_from_world[:3, :4] = image.cam_from_world().matrix()
    rig_from_world = np.eye(4)
    rig_from_world[:3, :4] = frame.rig_from_world.matrix()
    cam_from_rig = cam_from_world @ np.linalg.inv(rig_from_world)
    new_rig_from_world = np.linalg.inv(cam_from_rig) @ np.linalg.inv(colmap_from_base @ base_from_cam)
    frame.rig_from_world = pc.Rigid3d(pc.Rotation3d(new_rig_from_world[:3, :3]), new_rig_from_world[:3, 3])


def repair_odometry_outliers(rec, refs: dict[str, Any], tolerance_cm: float | None,
                             tolerance_deg: float, num_threads: int = -1):
    """Re-seat, or failing that deregister, the reference frames the wheel odometry puts apart
    from the rest of their demo (``odometry_outliers``), worst ``odometry_residuals`` first,
    judging again after each.

    A frame that sees mostly distant structure can be registered by PnP in the wrong place with
    a low reprojection error (a demo's first frame, 1 m from the table, put 64 cm forward onto
    the next frame's spot): no reprojection, track or floor check sees it, but the odometry
    between it and its neighbours does. Such a frame is first moved, in a copy of the model, to
    where the odometry puts it from its nearest consistent frame in the same demo, and the copy
    bundle-adjusted (``rebundle``). The copy is kept when that frame is then no outlier and no
    other frame became one; otherwise the frame is deregistered from the model instead. Each
    try costs a global bundle adjustment, so every outlier is deregistered without one after
    ``num_reg_frames // 10`` tries (at least 2), or after ``MAX_FAILED_RESEATS`` tries that did
    not hold: then the model is wrong, not one of its frames, and more tries would only spend
    bundle adjustments (docs/results/mapping_history.md, "Map stage version 6"). Returns (the repaired
    model: ``rec`` itself or a copy of it, {"reseated": image names moved and kept, "removed":
    image names deregistered}); ``tolerance_cm`` None: no check, ``rec`` unchanged."""
    import copy

    from mavp.geometry import invert

    out: dict[str, list[str]] = {"reseated": [], "removed": []}
    if tolerance_cm is None:
        return rec, out
    by_name = {r["name"]: r for r in refs["images"]}
    tried: set[int] = set()
    failed = 0
    max_reseats = max(2, rec.num_reg_frames() // 10)
    for _ in range(2 * rec.num_reg_frames()):
        bad = odometry_outliers(rec, refs, tolerance_cm, tolerance_deg)
        if not bad:
            break
        res = odometry_residuals(rec, refs, tolerance_cm, tolerance_deg)
        worst = max(bad, key=lambda f: res[f]["residual"])
        names = sorted(im.name for im in rec.images.values() if im.frame_id == worst)
        poses = _base_poses_by_frame(rec, refs)
        ep, frame, _, odom_from_base = poses[worst]
        anchors = [(abs(f - frame), fid) for fid, (e, f, _, _) in poses.items()
                   if e == ep and fid not in bad]
        if worst not in tried and anchors and len(tried) < max_reseats and failed < MAX_FAILED_RESEATS:
            tried.add(worst)
            left = next((n for n in names if by_name[n].get("role") == "left"), names[0])
            _, _, colmap_from_anchor, odom_from_anchor = poses[min(anchors)[1]]
            trial = copy.deepcopy(rec)
            _reseat_frame(trial, worst, colmap_from_anchor @ invert(odom_from_anchor) @ odom_from_base,
                          np.asarray(by_name[left]["base_from_cam"], float), left)
            rebundle(trial, num_threads)
            after = odometry_outliers(trial, refs, tolerance_cm, tolerance_deg)
            if worst in set(trial.reg_frame_ids()) - after and after <= bad:
                rec = trial
                out["reseated"] += names
                continue
            failed += 1
        rec.deregister_frame(worst)
        out["removed"] += names
    registered = {im.name for im in rec.images.values() if im.has_pose}
    out["reseated"] = sorted(n for n in out["reseated"] if n in registered)
    out["removed"] = sorted(out["removed"])
    return rec, out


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


def _pipeline_options(settings: ReconstructionSettings):
    """COLMAP's incremental mapping options: fixed intrinsics and rig, every random choice seeded."""
    pc = _pycolmap()
    opts = pc.IncrementalPipelineOptions()
    opts.min_num_matches = settings.min_num_matches
    opts.num_threads = settings.num_threads
    opts.random_seed = settings.seed
    # Fixed calibration: intrinsics and the stereo rig stay as calibrated, so the map's
    # scale is the baseline's (docs/platform_notes.md, "pycolmap").
    opts.ba_refine_focal_length = False
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = False
    opts.ba_refine_sensor_from_rig = False
    opts.mapper.abs_pose_refine_focal_length = False
    opts.mapper.abs_pose_refine_extra_params = False
    opts.mapper.num_threads = settings.num_threads
    opts.mapper.random_seed = settings.seed
    opts.triangulation.random_seed = settings.seed  # its own seed: unset, it draws one each run
    opts.extract_colors = True
    return opts


def _check_model(rec, layout: MapLayout, settings: ReconstructionSettings) -> dict[str, Any]:
    """The checks after the mapper, in place on ``rec`` (or a repaired copy, returned as "model"):
    moving landmarks deleted (and the model bundle-adjusted again without them), weakly linked
    frames and the frames the odometry contradicts re-seated or deregistered."""
    moving = drop_moving_landmarks(rec, lambda name: read_mask(layout.dynamic_mask_path(name)),
                                   settings.max_moving_view_fraction)
    rebundle_s = rebundle_filtered = None
    if moving:
        # The mapper's bundle adjustments ran with those points; without them the frames
        # that leaned on them move back (docs/results/mapping_history.md: the conveyor's belt).
        t0 = time.perf_counter()
        rebundle_filtered = rebundle(rec, settings.num_threads)
        rebundle_s = round(time.perf_counter() - t0, 2)
    weak = prune_weak_frames(rec, settings.min_frame_links)
    rec, off_odometry = repair_odometry_outliers(
        rec, layout.read_references(), settings.odometry_tolerance_cm,
        settings.odometry_tolerance_deg, settings.num_threads)
    if off_odometry["removed"]:
        # The mapper placed the other frames with these; without them they settle back.
        rebundle(rec, settings.num_threads)
    if off_odometry["removed"] or off_odometry["reseated"]:
        weak += [n for n in prune_weak_frames(rec, settings.min_frame_links) if n not in weak]
    return {"model": rec, "weak": weak, "odometry": off_odometry, "moving": moving,
            "rebundle_s": rebundle_s, "rebundle_filtered": rebundle_filtered}


def _registered_names(rec) -> set[str]:
    return {im.name for im in rec.images.values() if im.has_pose}


def continue_mapping(layout: MapLayout, rec, settings: ReconstructionSettings, work: Path):
    """COLMAP's incremental mapper continued from ``rec`` (its registered frames as the start):
    it tries every frame ``rec`` lacks again, against all of ``rec``'s points, then triangulates
    and bundle-adjusts as in mapping. Returns the continued model, or None when the mapper gave
    none back."""
    pc = _pycolmap()
    start, end = work / "continue_in", work / "continue_out"
    for d in (start, end):
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
    rec.write_binary(str(start))
    opts = _pipeline_options(settings)
    opts.multiple_models = False  # the frames join this model or none
    models = pc.incremental_mapping(str(layout.database_path), str(layout.image_dir), str(end),
                                    options=opts, input_path=str(start))
    shutil.rmtree(start)
    if not models:
        return None
    return max(models.values(), key=lambda r: r.num_reg_images())


def reconstruct(layout: MapLayout, settings: ReconstructionSettings,
                show_progress: bool = True) -> dict[str, Any]:
    """Incremental mapping with fixed intrinsics and rig, the checks after it (``_check_model``),
    and, where frames are left out, up to ``REREGISTER_ROUNDS`` continuations of the mapper from
    the checked model (``continue_mapping``) that are kept when they register more frames after
    the same checks; writes the largest model to sparse/. Returns {"components": [registered
    images per model, largest first], ...}."""
    pc = _pycolmap()
    work = layout.root / "work" / "models"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    opts = _pipeline_options(settings)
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
    checked = {"weak": [], "odometry": {"reseated": [], "removed": []}, "moving": 0, "rebundle_s": None,
               "rebundle_filtered": None}
    rounds: list[dict[str, Any]] = []
    first: dict[str, Any] = {}
    components = [int(r.num_reg_images()) for r in ranked]
    if ranked:
        checked = _check_model(ranked[0], layout, settings)
        best = checked["model"]
        first = {"registered": len(_registered_names(best)), "weak": list(checked["weak"]),
                 "odometry_removed": list(checked["odometry"]["removed"])}
        n_images = len(layout.read_references()["images"])
        for _ in range(REREGISTER_ROUNDS):
            before = _registered_names(best)
            if len(before) >= n_images:
                break
            t0 = time.perf_counter()
            again = continue_mapping(layout, best, settings, work / "continue")
            row: dict[str, Any] = {"registered_before": len(before)}
            if again is not None:
                retry = _check_model(again, layout, settings)
                after = _registered_names(retry["model"])
                row |= {"registered_after": len(after), "joined": sorted(after - before),
                        "lost": sorted(before - after)}
                if len(after) > len(before):
                    best, retry["weak"] = retry["model"], sorted(set(checked["weak"]) - after | set(retry["weak"]))
                    for k in ("reseated", "removed"):
                        retry["odometry"][k] = sorted(set(checked["odometry"][k]) - (after if k == "removed"
                                                                                      else set())
                                                      | set(retry["odometry"][k]))
                    retry["moving"] += checked["moving"]
                    checked = retry
            row["seconds"] = round(time.perf_counter() - t0, 1)
            rounds.append(row)
            if not row.get("joined"):
                break
        ranked[0] = best
        # a model of the mapper's whose images all lie in the final one is no separate component
        final = _registered_names(best)
        components = [int(best.num_reg_images())] + [int(r.num_reg_images()) for r in ranked[1:]
                                                     if not _registered_names(r) <= final]
        best.write_binary(str(layout.sparse_dir))
    shutil.rmtree(work)
    reregistered = sorted(set().union(*[r.get("joined", []) for r in rounds]) & _registered_names(ranked[0])) \
        if ranked else []
    return {"components": components, "weak_images": checked["weak"],
            "odometry_outliers": checked["odometry"],
            "moving_landmarks_removed": checked["moving"], "rebundle_s": checked["rebundle_s"],
            "rebundle_filtered_observations": checked["rebundle_filtered"],
            "reregistered": reregistered, "reregister_rounds": rounds, "before_reregistering": first}


# Continuations of the mapper (``continue_mapping``) tried while frames are left out of the map.
REREGISTER_ROUNDS = 2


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
    with _keep_log_level(pc):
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
                   moving_landmarks_removed: int | None = None,
                   odometry: dict[str, Any] | None = None,
                   odometry_outliers: dict[str, list[str]] | None = None,
                   reregistered: list[str] | None = None) -> dict[str, Any]:
    """The map's quality block (docs/contract.md): complete = one connected model that registers
    every selected image and passes every check. ``floor``: the map-frame fit's residuals
    (``map_frame.fit_map_frame``); every base pose lies on the floor, so a distorted map shows
    there without any ground truth. ``weak_images``: images dropped as weakly linked;
    ``moving_landmarks_removed``: points dropped by ``drop_moving_landmarks``; ``odometry``: the
    registered frames' {"residuals": ``odometry_residuals``, "outliers": ``odometry_outliers``}
    (None: not checked), ``odometry_outliers``:
    ``repair_odometry_outliers``'s output; ``reregistered``: images the mapper's continuation
    (``continue_mapping``) added after the checks had left them out."""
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
    if odometry is not None:
        # frames the odometry puts apart from their demo; the worst frame's figures beside it
        res, bad = odometry["residuals"], odometry["outliers"]
        worst = max(res.values(), key=lambda r: r["residual"], default={})
        checks["odometry_consistency"] = {"value": len(bad), "threshold": 0, "passed": not bad,
                                          "worst_residual": worst.get("residual"),
                                          "worst_position_cm": worst.get("position_cm"),
                                          "worst_rotation_deg": worst.get("rotation_deg")}
    if baseline_err is not None:
        # The rig is held fixed, so this only fails if COLMAP did not honour it.
        checks["stereo_baseline_mm"] = {"value": baseline_err, "threshold": 1.0,
                                        "passed": baseline_err <= 1.0}
    return {"complete": all(c["passed"] for c in checks.values()),
            "components": len(components), "component_sizes": components,
            "selected_images": selected, "registered_images": registered, "points": points,
            "mean_reprojection_error_px": reproj, "mean_track_length": track,
            "weakly_linked_images_removed": list(weak_images or []),
            "moving_landmarks_removed": int(moving_landmarks_removed or 0),
            "odometry_outliers_reseated": list((odometry_outliers or {}).get("reseated", [])),
            "odometry_outliers_removed": list((odometry_outliers or {}).get("removed", [])),
            "reregistered": list(reregistered or []), "checks": checks}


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
