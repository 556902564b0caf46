"""Map-odometry alignment and the base pose in the map frame (Sec. III-B, Eqs. 2 and 3).

Odometry tracks the head camera in the continuous, drifting ``odom`` frame at frame rate;
map localisation gives the same camera in the ``map`` frame, now and then. Each accepted
localisation, paired with the odometry pose at its timestamp (interpolated on SE(3)), gives

    map_from_odom = map_from_cam @ inv(odom_from_cam)                              (Eq. 2)

The held alignment moves towards each new one (``smooth_transform``: a fraction per update,
each step capped), after a gate against the pose that odometry and the held alignment
predict. The base pose is then

    map_from_base = map_from_odom_smooth @ odom_from_cam @ inv(base_from_cam)      (Eq. 3)

with base_from_cam from the kinematics (the torso moves the head), projected to (x, y, yaw).

Online, call ``MapOdomAligner.step`` every control step; offline, ``align_episode`` runs the
same filter over a recorded episode.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mavp.geometry import (
    check_transform,
    interpolate_trajectory,
    invert,
    pose2d_from_transform,
    pose_error,
    smooth_transform,
)
from mavp.localisation.config import AlignmentConfig


def alignment_from_fix(map_from_cam, odom_from_cam) -> np.ndarray:
    """Eq. 2: map_from_odom (4, 4) from one camera pose seen in both frames (4, 4 each)."""
    return check_transform(map_from_cam, "map_from_cam") @ invert(check_transform(odom_from_cam, "odom_from_cam"))


def base_pose_in_map(map_from_odom, odom_from_cam, base_from_cam) -> np.ndarray:
    """Eq. 3 projected to the floor: (x m, y m, yaw rad) of map_from_base; batches (..., 4, 4)
    broadcast and give (..., 3)."""
    map_from_base = (check_transform(map_from_odom, "map_from_odom") @ check_transform(odom_from_cam, "odom_from_cam")
                     @ invert(check_transform(base_from_cam, "base_from_cam")))
    return pose2d_from_transform(map_from_base)


@dataclass
class AlignmentStats:
    """Counts of what happened to the localisations offered to the aligner."""

    accepted: int = 0
    rejected_gate: int = 0
    rejected_pairing: int = 0
    ignored_initial_mode: int = 0
    reinitialised: int = 0
    residuals: list[tuple[float, float]] = field(default_factory=list)  # (m, rad) vs prediction

    def to_dict(self) -> dict:
        return {"accepted": self.accepted, "rejected_gate": self.rejected_gate,
                "rejected_pairing": self.rejected_pairing, "ignored_initial_mode": self.ignored_initial_mode,
                "reinitialised": self.reinitialised}


class MapOdomAligner:
    """The held map_from_odom alignment, updated by localisations, read with odometry.

    Odometry poses come as ``odom_from_cam`` (4, 4) of the head camera (the camera that the
    localiser reports) with their time in seconds; localisations as ``map_from_cam`` (4, 4)
    with the time their images were taken. Times must not go backwards."""

    def __init__(self, config: AlignmentConfig | None = None):
        self.config = config or AlignmentConfig()
        self.reset()

    def reset(self) -> None:
        self.map_from_odom: np.ndarray | None = None
        self._times: deque[float] = deque()
        self._poses: deque[np.ndarray] = deque()
        self._rejections_in_row = 0
        self.stats = AlignmentStats()

    @property
    def aligned(self) -> bool:
        return self.map_from_odom is not None

    # --- odometry ------------------------------------------------------------------------

    def add_odometry(self, t: float, odom_from_cam) -> None:
        """Append an odometry sample (t s, odom_from_cam (4, 4)); older than buffer_s is dropped."""
        t = float(t)
        if not np.isfinite(t):
            raise ValueError(f"odometry time must be finite, got {t}")
        T = check_transform(odom_from_cam, "odom_from_cam")
        if self._times and t <= self._times[-1]:
            if t == self._times[-1]:
                self._poses[-1] = T
                return
            raise ValueError(f"odometry time {t} s is before the previous sample {self._times[-1]} s")
        self._times.append(t)
        self._poses.append(T)
        while self._times and self._times[0] < t - self.config.buffer_s:
            self._times.popleft()
            self._poses.popleft()

    def odometry_at(self, t: float) -> np.ndarray | None:
        """odom_from_cam interpolated at t (SE(3)), or None when t is outside the buffer or
        farther than max_pair_gap_s from the nearest sample."""
        if not self._times:
            return None
        times = np.fromiter(self._times, float)
        if t < times[0] - 1e-9 or t > times[-1] + 1e-9:
            return None
        if float(np.min(np.abs(times - t))) > self.config.max_pair_gap_s:
            return None
        return interpolate_trajectory(times, np.stack(self._poses), float(np.clip(t, times[0], times[-1])))

    # --- localisation --------------------------------------------------------------------

    def add_localisation(self, t: float, map_from_cam) -> bool:
        """Offer an accepted localisation taken at t s; returns whether it updated the alignment."""
        c = self.config
        map_from_cam = check_transform(map_from_cam, "map_from_cam")
        if self.map_from_odom is not None and c.mode == "initial":
            self.stats.ignored_initial_mode += 1
            return False
        odom_from_cam = self.odometry_at(float(t))
        if odom_from_cam is None:
            self.stats.rejected_pairing += 1
            return False
        fresh = alignment_from_fix(map_from_cam, odom_from_cam)
        if self.map_from_odom is None:
            self.map_from_odom = fresh
            self.stats.accepted += 1
            self._rejections_in_row = 0
            return True
        predicted = self.map_from_odom @ odom_from_cam
        d_m, d_rad = pose_error(predicted, map_from_cam)
        if d_m > c.gate_m or np.degrees(d_rad) > c.gate_deg:
            self.stats.rejected_gate += 1
            self._rejections_in_row += 1
            if self._rejections_in_row >= c.reinit_after:
                self.map_from_odom = None  # the next localisation starts a new alignment
                self._rejections_in_row = 0
                self.stats.reinitialised += 1
            return False
        self.stats.residuals.append((d_m, d_rad))
        self._rejections_in_row = 0
        self.map_from_odom = smooth_transform(
            self.map_from_odom, fresh, c.smoothing_alpha, c.max_step_m,
            None if c.max_step_deg is None else np.radians(c.max_step_deg), pivot=odom_from_cam[:3, 3])
        self.stats.accepted += 1
        return True

    # --- reading the pose ----------------------------------------------------------------

    def map_from_cam(self, odom_from_cam) -> np.ndarray | None:
        return None if self.map_from_odom is None else self.map_from_odom @ check_transform(odom_from_cam)

    def base_pose(self, odom_from_cam, base_from_cam) -> np.ndarray | None:
        """(x, y, yaw) of the base in the map frame (Eq. 3), or None before the first alignment."""
        if self.map_from_odom is None:
            return None
        return base_pose_in_map(self.map_from_odom, odom_from_cam, base_from_cam)

    def step(self, t: float, odom_from_cam, base_from_cam, localisation=None) -> np.ndarray | None:
        """One control step: record odometry at t, apply a localisation if given (a
        ``(t_image, map_from_cam)`` pair, or a ``LocalisationResult`` taken at t, used only if
        accepted), and return the map-frame base pose (3,) or None while unaligned."""
        self.add_odometry(t, odom_from_cam)
        if localisation is not None:
            if isinstance(localisation, tuple):
                t_loc, pose = localisation
                self.add_localisation(t_loc, pose)
            elif getattr(localisation, "accepted", False):
                self.add_localisation(t, localisation.map_from_cam)
        return self.base_pose(odom_from_cam, base_from_cam)


@dataclass(frozen=True)
class EpisodeAlignment:
    """Offline alignment of one episode. base_pose_map: (T, 3) (x, y, yaw) per frame;
    map_from_odom: (T, 4, 4) the alignment held at each frame; aligned_from: the first frame
    the online filter had an alignment (earlier frames take that first alignment: offline,
    the future is known); stats: the aligner's counts."""

    base_pose_map: np.ndarray
    map_from_odom: np.ndarray
    aligned_from: int
    stats: dict


def align_episode(times, odom_from_cam, base_from_cam, localisations, config: AlignmentConfig | None = None
                  ) -> EpisodeAlignment:
    """Run the aligner over a recorded episode.

    times: (T,) s; odom_from_cam, base_from_cam: (T, 4, 4); localisations: {frame index:
    map_from_cam (4, 4)} of the accepted localisations (taken at that frame's time). Raises
    ValueError when no localisation could be used (the episode cannot be put in the map)."""
    times = np.asarray(times, float)
    odom_from_cam = check_transform(odom_from_cam, "odom_from_cam")
    base_from_cam = check_transform(base_from_cam, "base_from_cam")
    T = len(times)
    if odom_from_cam.shape != (T, 4, 4) or base_from_cam.shape != (T, 4, 4):
        raise ValueError(f"odom_from_cam and base_from_cam must have shape ({T}, 4, 4), got "
                         f"{odom_from_cam.shape} and {base_from_cam.shape}")
    aligner = MapOdomAligner(config)
    held = np.full((T, 4, 4), np.nan)
    first = -1
    for k in range(T):
        aligner.add_odometry(times[k], odom_from_cam[k])
        if k in localisations:
            aligner.add_localisation(times[k], localisations[k])
        if aligner.aligned:
            held[k] = aligner.map_from_odom
            if first < 0:
                first = k
        elif first >= 0:  # re-initialising: hold the last alignment until a new one exists
            held[k] = held[k - 1]
    if first < 0:
        raise ValueError(f"no usable localisation in the episode ({len(localisations)} offered); "
                         "it cannot be placed in the map")
    held[:first] = held[first]
    poses = base_pose_in_map(held, odom_from_cam, base_from_cam)
    return EpisodeAlignment(poses.astype(float), held, first, aligner.stats.to_dict())
