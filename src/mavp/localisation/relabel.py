"""Relabelling demonstrations into the map frame (``mavp relabel``, Sec. III-B/C).

``relabel_with_map``: every ``every_n_frames``-th frame of every demonstration is localised in
the map (robot masked, stereo-gated); the accepted fixes align the episode's odometry to the
map (Eq. 2, smoothed and gated, ``align_episode``), and every frame gets its map-frame base
pose b_t (Eq. 3) in ``observation.base_pose_map``; ``observation.odom_pose`` is kept for the
odometry baselines. The localisation-noise covariance Sigma = diag(sx^2, sy^2, syaw^2) is
estimated from the spread of the single-fix base poses about the aligned trajectory and
stored in ``meta/mavp/localisation_noise.json`` for the pose-noise augmentation (Eqs. 6-7);
``meta/mavp/map.json`` records the map (path and the sha256 of its meta.json, which holds the
checksums of every map file).

``relabel_ground_truth`` is the early gate's stand-in for map localisation: SIMULATION ONLY,
it copies the simulator's true base pose into ``observation.base_pose_map`` (the map frame is
then the simulator's world frame) and marks the dataset's ``meta/mavp/map.json`` with
``source: simulator-ground-truth`` so that no result can pass it off as localised.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavp.data import Dataset, DatasetError, derive_dataset
from mavp.data import features as F
from mavp.geometry import invert, pose2d_from_transform, transform_from_pose2d, wrap_angle

GROUND_TRUTH_SOURCE = "simulator-ground-truth"
MAP_SOURCE = "map-localisation"
NOISE_SCHEMA = "mavp.localisation_noise/1"


def _check_out(out: str | Path) -> None:
    from mavp.io_safety import require_new_dir

    require_new_dir(out, "relabelling writes a new dataset: choose a new folder (or delete this one)")


def relabel_ground_truth(data: str | Path, out: str | Path, skip_unreadable: bool = False) -> Path:
    from mavp.data import readable_episodes

    _check_out(out)
    src = Dataset(data)
    new = {}
    episodes = readable_episodes(src, skip_unreadable, "relabel")
    for i in episodes:
        gt = src.ground_truth(i)
        if gt is None or F.GT_BASE_POSE not in gt:
            raise DatasetError(f"{src.root}: episode {i} has no simulator ground truth "
                               f"({F.GT_BASE_POSE}); relabel a real dataset with --map MAP")
        new[i] = {F.BASE_POSE_MAP: np.asarray(gt[F.GT_BASE_POSE], np.float32)}
    meta = {"map": {"source": GROUND_TRUTH_SOURCE, "path": None, "sha256": None},
            "localisation_noise": None}
    meta = {k: v for k, v in meta.items() if v is not None}
    return derive_dataset(src, out, new, {F.BASE_POSE_MAP: (3, F.POSE_NAMES)}, mavp_meta=meta,
                          episodes=episodes)


@dataclass(frozen=True)
class RelabelConfig:
    """``every_n_frames``: localise one frame in n (1: every frame); ``localiser`` and
    ``alignment``: see ``LocaliserConfig`` / ``AlignmentConfig``; ``min_noise_samples``: fewer
    accepted fixes than this give no Sigma estimate (None in the meta)."""

    every_n_frames: int = 1
    localiser: Any = None
    alignment: Any = None
    min_noise_samples: int = 10

    def __post_init__(self):
        from mavp.fields import build_config
        from mavp.localisation.config import AlignmentConfig, LocaliserConfig

        if not (isinstance(self.every_n_frames, int) and self.every_n_frames >= 1):
            raise ValueError(f"RelabelConfig: every_n_frames must be an int >= 1, got {self.every_n_frames!r}")
        if self.localiser is None or isinstance(self.localiser, dict):
            object.__setattr__(self, "localiser", build_config(LocaliserConfig, self.localiser, "localiser"))
        if self.alignment is None or isinstance(self.alignment, dict):
            object.__setattr__(self, "alignment", build_config(AlignmentConfig, self.alignment, "alignment"))

    def to_dict(self) -> dict[str, Any]:
        return {"every_n_frames": self.every_n_frames, "localiser": self.localiser.to_dict(),
                "alignment": self.alignment.to_dict(), "min_noise_samples": self.min_noise_samples}


@dataclass
class EpisodeLabels:
    """One episode's relabelling: base_pose_map (T, 3); fixes: frame -> single-fix base pose
    (3,) from the localisation alone; counts of localisations tried / accepted."""

    base_pose_map: np.ndarray
    fixes: dict[int, np.ndarray]
    tried: int
    accepted: int
    alignment: dict = field(default_factory=dict)


def localise_episode(localiser, dataset: Dataset, episode: int, robot, config: RelabelConfig,
                     progress: bool = False) -> EpisodeLabels:
    """Localise every n-th frame of one episode and align its odometry to the map."""
    from mavp.localisation.alignment import align_episode
    from mavp.localisation.evaluate import earlier_with_vo, episode_vo
    from mavp.robot.cameras import stereo_cameras

    left, right = stereo_cameras(dataset.calibration)
    ep = dataset.episode(episode)
    states = ep.frames[F.STATE].astype(float)
    odom = ep.frames[F.ODOM_POSE].astype(float)
    if not (np.isfinite(odom).all() and np.isfinite(states).all()):
        raise DatasetError(f"{dataset.root}: episode {episode} has NaN odometry or joint states")
    base_from_cam = np.stack([robot.base_from_cam(s, left) for s in states])
    odom_from_cam = transform_from_pose2d(odom) @ base_from_cam
    frames = np.arange(0, ep.length, config.every_n_frames)
    # moving masks (LocaliserConfig.moving_masks) look back at earlier frames of the episode
    before = {int(f): localiser.earlier_frames(int(f)) for f in frames}
    wanted = sorted({int(f) for f in frames} | {b for bs in before.values() for b in bs})
    L = dict(zip(wanted, dataset.images(episode, left, frames=np.asarray(wanted)), strict=True))
    R = dict(zip(wanted, dataset.images(episode, right, frames=np.asarray(wanted)), strict=True))
    track = episode_vo(dataset, episode, max(wanted) + 1, localiser)
    fixes_cam: dict[int, np.ndarray] = {}
    it = range(len(frames))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"episode {episode}", unit="pair", leave=False)
    for k in it:
        f = int(frames[k])
        earlier, vo = earlier_with_vo(f, before[f], L, R, states, odom, track)
        res = localiser.localise(L[f], R[f], states[f], odom[f], earlier, vo)
        if res.accepted:
            fixes_cam[f] = res.map_from_cam
    if not fixes_cam:
        raise DatasetError(f"{dataset.root}: no frame of episode {episode} localised in the map "
                           f"({len(frames)} tried); is it the same scene? (see 'mavp map evaluate')")
    aligned = align_episode(ep.frames["timestamp"], odom_from_cam, base_from_cam, fixes_cam, config.alignment)
    fixes = {f: pose2d_from_transform(T @ invert(base_from_cam[f])) for f, T in fixes_cam.items()}
    return EpisodeLabels(aligned.base_pose_map, fixes, len(frames), len(fixes_cam), aligned.stats)


def estimate_noise(labels: list[EpisodeLabels], min_samples: int = 10) -> dict[str, Any] | None:
    """Sigma = diag(sx^2, sy^2, syaw^2) from the residuals of single-fix base poses about the
    aligned trajectory (metres, radians; yaw wrapped). None with fewer than ``min_samples``."""
    res = [np.r_[fix[:2] - lab.base_pose_map[f, :2], wrap_angle(fix[2] - lab.base_pose_map[f, 2])]
           for lab in labels for f, fix in lab.fixes.items()]
    if len(res) < min_samples:
        return None
    r = np.asarray(res)
    # Robust spread (1.4826 MAD about the median): a few gated-but-wrong fixes must not set Sigma.
    med = np.median(r, axis=0)
    sig = 1.4826 * np.median(np.abs(r - med), axis=0)
    std = r.std(axis=0)
    return {"schema": NOISE_SCHEMA, "sigma_x_m": float(sig[0]), "sigma_y_m": float(sig[1]),
            "sigma_yaw_rad": float(sig[2]), "samples": len(r),
            "std_x_m": float(std[0]), "std_y_m": float(std[1]), "std_yaw_rad": float(std[2]),
            "method": "1.4826 * MAD of single-localisation base poses about the aligned trajectory, in the "
                      "map frame's x and y axes"}


class _Relabeller:
    """Localises one episode at a time; made once per process (the map and the localiser load
    once), so worker processes can each hold one."""

    def __init__(self, root: str, map_dir: str, config: RelabelConfig, loaded=None):
        from mavp.localisation.localiser import Localiser
        from mavp.mapping.mapfile import load_map
        from mavp.robot.kinematics import RobotModel

        self.dataset = Dataset(root)
        self.map = loaded if loaded is not None else load_map(map_dir)
        self.robot = RobotModel.from_dataset(self.dataset)
        self.localiser = Localiser(self.map, config.localiser, robot=self.robot)
        self.config = config

    def __call__(self, episode: int, progress: bool = False) -> EpisodeLabels:
        return localise_episode(self.localiser, self.dataset, episode, self.robot, self.config, progress)


_WORKER: _Relabeller | None = None


def _init_worker(root: str, map_dir: str, config: RelabelConfig) -> None:
    global _WORKER
    import cv2

    cv2.setNumThreads(1)  # one process per core
    _WORKER = _Relabeller(root, map_dir, config)


def _relabel_in_worker(episode: int) -> tuple[int, EpisodeLabels]:
    return episode, _WORKER(episode)


def relabel_with_map(data: str | Path | Dataset, map_dir: str | Path, out: str | Path,
                     config: RelabelConfig | None = None,
                     progress: bool = False, workers: int = 1, skip_unreadable: bool = False) -> Path:
    """Write ``out``: ``data`` with ``observation.base_pose_map`` from map localisation and
    aligned odometry, plus map.json, localisation_noise.json and relabel_report.json.
    ``workers`` > 1: that many processes, one episode each at a time (the same labels).
    An unreadable episode is an error unless ``skip_unreadable``."""
    from mavp.data import readable_episodes
    from mavp.mapping.layout import sha256_file
    from mavp.mapping.mapfile import load_map

    config = config or RelabelConfig()
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    _check_out(out)
    src = data if isinstance(data, Dataset) else Dataset(data)
    m = load_map(map_dir)
    episodes = readable_episodes(src, skip_unreadable, "relabel")
    workers = min(workers, len(episodes))
    labels: dict[int, EpisodeLabels] = {}
    if workers <= 1:
        one = _Relabeller(str(src.root), str(map_dir), config, loaded=m)
        for i in episodes:
            labels[i] = one(i, progress)
    else:
        from tqdm import tqdm

        from mavp.parallel import worker_pool

        with worker_pool(workers, _init_worker, (str(src.root), str(map_dir), config)) as pool:
            for i, lab in tqdm(pool.imap_unordered(_relabel_in_worker, episodes), total=len(episodes),
                               desc="relabel", unit="episode", disable=not progress):
                labels[i] = lab
    labels = {i: labels[i] for i in episodes}
    report = [{"episode": i, "localisations_tried": lab.tried, "localisations_accepted": lab.accepted,
               "alignment": lab.alignment} for i, lab in labels.items()]
    noise = estimate_noise(list(labels.values()), config.min_noise_samples)
    new = {i: {F.BASE_POSE_MAP: lab.base_pose_map.astype(np.float32)} for i, lab in labels.items()}
    meta = {"map": {"source": MAP_SOURCE, "path": str(Path(m.path).resolve()),
                    "sha256": sha256_file(m.layout.meta_path)},
            "relabel_report": {"schema": "mavp.relabel_report/1", "config": config.to_dict(), "episodes": report}}
    if noise is not None:
        meta["localisation_noise"] = noise
    return derive_dataset(src, out, new, {F.BASE_POSE_MAP: (3, F.POSE_NAMES)}, mavp_meta=meta,
                          episodes=episodes)


__all__ = ["GROUND_TRUTH_SOURCE", "MAP_SOURCE", "EpisodeLabels", "RelabelConfig", "estimate_noise",
           "localise_episode", "relabel_ground_truth", "relabel_with_map"]
