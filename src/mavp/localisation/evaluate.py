"""``mavp map evaluate``: localise held-out stereo queries in a map (Table IV's columns).

Queries are stereo pairs sampled (seeded) from episodes that did not build the map. Every
query is localised as the runtime would (robot masked from the joint state, both views
independently, gated). Counted: views localised, consistent pairs (both views accepted and
agreeing within the thresholds), deployable pairs (consistent and the map complete), latency.
On simulated data (ground truth present) the errors against the true camera poses are
measured after an SE(3) fit of the map to the simulator's world on the map's reference images
only, never on the queries. ``wrong_scene``: a dataset of another scene whose queries must be
rejected (their acceptance rate is reported).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mavp.data import Dataset
from mavp.data import features as F
from mavp.geometry import invert, pose2d_from_transform, transform_from_pose2d, umeyama, wrap_angle
from mavp.localisation.config import LocaliserConfig
from mavp.localisation.localiser import Localiser
from mavp.mapping.mapfile import Map, load_map

SCHEMA = "mavp.map_eval/1"


def _same_dataset(a: str | Path, b: str | Path) -> bool:
    try:
        return Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False


def held_out_episodes(map_: Map, dataset: Dataset) -> list[int]:
    """The dataset's readable episodes that did not build the map (all of them when the map
    comes from another dataset)."""
    src = map_.meta.get("source_dataset", {})
    used = set(src.get("episodes", [])) if _same_dataset(src.get("path", ""), dataset.root) else set()
    return [e for e in dataset.episode_indices if e not in used]


def sample_queries(dataset: Dataset, episodes: list[int], count: int, seed: int) -> list[tuple[int, int]]:
    """``count`` distinct (episode, frame) pairs drawn uniformly over the episodes' frames."""
    if not episodes:
        raise ValueError(f"{dataset.root}: no held-out episodes to query (every episode built the map); "
                         "record more demonstrations or pass another QUERY_DATA")
    lengths = [dataset.length(e) for e in episodes]
    offsets = np.cumsum([0] + lengths)
    rng = np.random.default_rng(seed)
    picks = rng.choice(offsets[-1], size=min(count, int(offsets[-1])), replace=False)
    out = []
    for p in np.sort(picks):
        k = int(np.searchsorted(offsets, p, side="right") - 1)
        out.append((episodes[k], int(p - offsets[k])))
    return out


class QueryFrame(NamedTuple):
    """One recorded stereo query with what ``Localiser.localise`` takes besides the images:
    ``left`` / ``right``: (H, W, 3) uint8; ``state``: (18,); ``gt_base_pose``: (3,) the
    simulator's base pose or None; ``odom_pose``: (3,); ``earlier``: ``EarlierFrame``s;
    ``vo_from_cam``: (4, 4) or None."""

    episode: int
    frame: int
    left: np.ndarray
    right: np.ndarray
    state: np.ndarray
    gt_base_pose: np.ndarray | None
    odom_pose: np.ndarray
    earlier: list
    vo_from_cam: np.ndarray | None

    def localise(self, localiser: Localiser):
        """``localiser.localise`` on this query, with everything the query carries."""
        return localiser.localise(self.left, self.right, self.state, self.odom_pose, self.earlier, self.vo_from_cam)


def query_frames(dataset: Dataset, picks: list[tuple[int, int]], localiser: Localiser | None = None):
    """Yield a ``QueryFrame`` per pick, in their order; its ``earlier``: the ``EarlierFrame``s
    that ``localiser`` asks for (its ``earlier_frames``; none without a localiser or with its
    moving masks off), with the stereo VO's poses where its ``moving_ego_motion`` wants them
    (``earlier_with_vo``)."""

    left_cam, right_cam = _stereo(dataset)
    by_ep: dict[int, list[int]] = {}
    for e, f in picks:
        by_ep.setdefault(e, []).append(f)
    for e, frames in by_ep.items():
        before = {f: localiser.earlier_frames(f) if localiser is not None else [] for f in frames}
        wanted = sorted(set(frames) | {b for bs in before.values() for b in bs})
        idx = np.asarray(wanted)
        L = dict(zip(wanted, dataset.images(e, left_cam, frames=idx), strict=True))
        R = dict(zip(wanted, dataset.images(e, right_cam, frames=idx), strict=True))
        ep = dataset.episode(e)
        state, odom = ep.frames[F.STATE].astype(float), ep.frames[F.ODOM_POSE].astype(float)
        gt = dataset.ground_truth(e)
        track = episode_vo(dataset, e, max(wanted) + 1, localiser)
        for f in frames:
            g = None if gt is None or F.GT_BASE_POSE not in gt else np.asarray(gt[F.GT_BASE_POSE][f], float)
            earlier, vo_now = earlier_with_vo(f, before[f], L, R, state, odom, track)
            yield QueryFrame(episode=e, frame=f, left=L[f], right=R[f], state=state[f], gt_base_pose=g,
                             odom_pose=odom[f], earlier=earlier, vo_from_cam=vo_now)


def episode_vo(dataset: Dataset, episode: int, frames: int, localiser: Localiser | None):
    """The stereo VO over the first ``frames`` frames of a recorded episode, for the moving
    masks' camera motion (``LocaliserConfig.moving_ego_motion``), or None where ``localiser``
    does not use it (no localiser, moving masks off, or "images")."""
    if (localiser is None or not localiser.earlier_offsets()
            or localiser.config.moving_ego_motion != "stereo-vo"):
        return None
    from mavp.odometry.episode import track_episode

    return track_episode(dataset, episode, frames)


def earlier_with_vo(frame: int, before: list[int], left, right, state, odom, track):
    """(earlier frames, the query's VO pose or None) for a query at ``frame`` of a recorded
    episode; an earlier frame carries the VO's pose only when the VO tracked without a loss
    from it to the query (``EpisodeTrack.segments``)."""
    from mavp.localisation.localiser import EarlierFrame

    if track is None:
        return [EarlierFrame(left[b], right[b], state[b], odom[b]) for b in before], None
    seg = track.segments()
    earlier = [EarlierFrame(left[b], right[b], state[b], odom[b],
                            track.odom_from_cam[b] if seg[b] == seg[frame] else None) for b in before]
    return earlier, track.odom_from_cam[frame]


def _stereo(dataset: Dataset) -> tuple[str, str]:
    stereo = (dataset.calibration or {}).get("stereo") or {}
    return stereo.get("left", F.HEAD_LEFT), stereo.get("right", F.HEAD_RIGHT)


def fit_world_from_map(map_: Map) -> tuple[np.ndarray, np.ndarray] | None:
    """SIMULATION ONLY. (world_from_map for positions, rotation (3, 3) for orientations),
    fitted on the map's registered reference cameras against the source dataset's ground
    truth, or None when that dataset or its ground truth is not available."""
    from mavp.mapping.evaluate import ground_truth_world_from_cam

    src = map_.meta.get("source_dataset", {}).get("path")
    if not src or not Path(src).is_dir():
        return None
    ds = Dataset(src)
    cache: dict = {}
    est, true = [], []
    for ref in map_.references["images"]:
        T = map_.map_from_cam(ref["name"])
        if T is None or not ds.has_ground_truth(ref["episode"]):
            continue
        est.append(T)
        true.append(ground_truth_world_from_cam(ds, ref, cache))
    if len(est) < 3:
        return None
    est, true = np.stack(est), np.stack(true)
    R, t, _ = umeyama(est[:, :3, 3], true[:, :3, 3], with_scale=False)
    world_from_map = np.eye(4)
    world_from_map[:3, :3], world_from_map[:3, 3] = R, t
    M = np.einsum("nij,nkj->ik", true[:, :3, :3], est[:, :3, :3])
    U, _, Vt = np.linalg.svd(M)
    R_rot = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return world_from_map, R_rot


def world_cameras(fit, robot, camera: str, state, gt_base_pose, map_from_cam: np.ndarray):
    """SIMULATION ONLY. (world_from_cam true, world_from_cam estimated, base_from_cam), each
    (4, 4): the truth from the simulator's base pose (x, y, yaw) and the robot's kinematics at
    ``state``; the estimate is ``map_from_cam`` carried into the world by ``fit``
    (``fit_world_from_map``'s output)."""
    world_from_map, R_rot = fit
    base_from_cam = robot.base_from_cam(state, camera)
    true_cam = transform_from_pose2d(np.asarray(gt_base_pose, float)) @ base_from_cam
    est = np.eye(4)
    est[:3, :3] = R_rot @ map_from_cam[:3, :3]
    est[:3, 3] = world_from_map[:3, :3] @ map_from_cam[:3, 3] + world_from_map[:3, 3]
    return true_cam, est, base_from_cam


def _pct(values, q) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def _localise_rows(loc: Localiser, ds: Dataset, picks, fit, robot, progress: bool) -> list[dict[str, Any]]:
    """Localise each picked stereo pair; per-query rows, with errors when ``fit`` is given."""
    left_cam = _stereo(ds)[0]
    rows = []
    it = query_frames(ds, picks, loc)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(picks), desc="queries", unit="pair")
    for q in it:
        res, state, gt = q.localise(loc), q.state, q.gt_base_pose
        row: dict[str, Any] = {"episode": q.episode, "frame": q.frame, "accepted": res.accepted,
                               "left": res.left.accepted, "right": bool(res.right and res.right.accepted),
                               "reason": res.reason,
                               "left_inliers": res.left.inliers, "right_inliers": res.right.inliers if res.right else 0,
                               "consistency_cm": None if res.consistency_m is None else res.consistency_m * 100,
                               "latency_ms": res.timings_ms["total"]}
        if fit is not None and gt is not None and res.accepted:
            true_cam, est, base_from_cam = world_cameras(fit, robot, left_cam, state, gt, res.map_from_cam)
            est_base = pose2d_from_transform(est @ invert(base_from_cam))
            row["position_error_cm"] = float(np.linalg.norm(est[:3, 3] - true_cam[:3, 3]) * 100)
            row["base_position_error_cm"] = float(np.hypot(*(est_base[:2] - gt[:2])) * 100)
            row["yaw_error_deg"] = float(abs(np.degrees(wrap_angle(est_base[2] - gt[2]))))
        rows.append(row)
    return rows


def _errors(rows) -> dict[str, float | None]:
    pos = [r["position_error_cm"] for r in rows if "position_error_cm" in r]
    base_pos = [r["base_position_error_cm"] for r in rows if "base_position_error_cm" in r]
    yaw = [r["yaw_error_deg"] for r in rows if "yaw_error_deg" in r]
    return {"median_position_error_cm": _pct(pos, 50), "median_yaw_error_deg": _pct(yaw, 50),
            "p95_position_error_cm": _pct(pos, 95), "p95_yaw_error_deg": _pct(yaw, 95),
            "max_position_error_cm": max(pos) if pos else None,
            "median_base_position_error_cm": _pct(base_pos, 50), "p95_base_position_error_cm": _pct(base_pos, 95)}


def evaluate_localisation(map_, query_data, queries: int = 100, seed: int = 0,
                          config: LocaliserConfig | None = None, wrong_scene=None,
                          wrong_scene_queries: int | None = None, progress: bool = False) -> dict[str, Any]:
    """Localise ``queries`` held-out stereo pairs of ``query_data`` in ``map_``; returns the
    ``mavp.map_eval/1`` JSON object (docs/contract.md). Errors (cm, deg) only on simulated data.
    ``wrong_scene``: a dataset recorded in another scene; its acceptance rate is reported (and,
    when it shares the simulator's world, the errors of what was accepted)."""
    from mavp.robot.kinematics import RobotModel

    m = map_ if isinstance(map_, Map) else load_map(map_)
    ds = query_data if isinstance(query_data, Dataset) else Dataset(query_data)
    cfg = config or LocaliserConfig()
    robot = RobotModel.from_dataset(ds)
    loc = Localiser(m, cfg, robot=robot)
    picks = sample_queries(ds, held_out_episodes(m, ds), queries, seed)
    fit = fit_world_from_map(m) if all(ds.has_ground_truth(e) for e, _ in picks) else None
    rows = _localise_rows(loc, ds, picks, fit, robot, progress)
    n = len(rows)
    consistent = sum(r["accepted"] for r in rows)
    errors = _errors(rows)
    lat = [r["latency_ms"] for r in rows]
    out: dict[str, Any] = {
        "schema": SCHEMA, "map": str(m.path), "query_data": str(ds.root), "queries": n, "seed": seed,
        "query_episodes": sorted({e for e, _ in picks}),
        "localised_left": sum(r["left"] for r in rows), "localised_right": sum(r["right"] for r in rows),
        "consistent_pairs": consistent, "consistent_fraction": consistent / n if n else 0.0,
        "map_complete": m.complete,
        "deployable_pairs": consistent if m.complete else 0,
        "deployable_fraction": (consistent / n if n else 0.0) if m.complete else 0.0,
        **errors,
        "ground_truth": "simulator (SE(3) fit on the map's reference images)"
        if errors["median_position_error_cm"] is not None else None,
        "latency_ms_per_stereo_query": {"p50": _pct(lat, 50), "p95": _pct(lat, 95),
                                        "mean": float(np.mean(lat)) if lat else None},
        "thresholds": {"consistency_cm": cfg.consistency_cm, "consistency_deg": cfg.consistency_deg,
                       "min_inliers": cfg.min_inliers, "min_inlier_ratio": cfg.min_inlier_ratio,
                       "max_reprojection_error_px": cfg.max_reprojection_error_px,
                       "ransac_threshold_px": cfg.ransac_threshold_px,
                       "max_position_sigma_cm": cfg.max_position_sigma_cm},
        "moving_masks": loc.moving_masks_mode, "moving_masks_requested": cfg.moving_masks,
        "moving_ego_motion": cfg.moving_ego_motion if loc.moving_masks_mode != "off" else None,
        "rejections": _reasons(rows),
        "per_query": rows,
    }
    if wrong_scene is not None:
        ws = wrong_scene if isinstance(wrong_scene, Dataset) else Dataset(wrong_scene)
        wpicks = sample_queries(ws, ws.episode_indices, wrong_scene_queries or queries, seed + 1)
        wrobot = RobotModel.from_dataset(ws)
        wfit = fit if all(ws.has_ground_truth(e) for e, _ in wpicks) else None
        wrows = _localise_rows(Localiser(m, cfg, robot=wrobot), ws, wpicks, wfit, wrobot, progress)
        acc = sum(r["accepted"] for r in wrows)
        werr = _errors(wrows)
        out["wrong_scene"] = {"data": str(ws.root), "queries": len(wrows), "accepted": acc,
                              "accepted_fraction": acc / len(wrows) if wrows else 0.0,
                              "rejections": _reasons(wrows),
                              "accepted_median_position_error_cm": werr["median_position_error_cm"],
                              "accepted_max_position_error_cm": werr["max_position_error_cm"]}
    return out


_REASONS = ("keypoints", "no matches", "PnP found no pose", "inlier fraction", "inliers <", "reprojection error",
            "position sigma", "stereo inconsistent", "no right image")


def _reasons(rows) -> dict[str, int]:
    """Rejected queries counted by the first gate named in their reason."""
    out: dict[str, int] = {}
    for r in rows:
        if r["reason"]:
            key = next((k for k in _REASONS if k in r["reason"]), "other")
            out[key] = out.get(key, 0) + 1
    return out
