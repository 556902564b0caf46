"""Map localisation at run time: a ``PoseSource`` (``mavp.robot.interface``) for the runtime loop (Sec. III-B).

Every control step the runtime reads odometry — the robot's base odometry in its episode-local
``odom`` frame, carried to the head camera with the kinematics (the torso moves the head), or a
visual odometry's camera pose — and every ``every_n_steps`` steps it localises the head stereo
pair against the map. ``MapOdomAligner`` turns accepted localisations into the held
``map_from_odom`` alignment (Eq. 2, smoothed, gated) and reads the base pose in the map frame
(Eq. 3) at every step. Modes (``AlignmentConfig.mode``): ``ongoing`` updates the alignment
throughout; ``initial`` keeps the first accepted one for the session and stops querying the
map (the paper's Q8).

The odometry is the robot's base odometry (``Observation.odom_pose``) carried to the head
camera, or — with ``odometry=`` a ``mavp.odometry`` stereo VO — the head stereo pair tracked
every step with the robot masked out; the VO's ``odom`` frame starts at the base frame of the
first step (z up). Lost tracking is counted (``vo_lost``), not hidden; the VO restarts from its
last pose. In ``initial`` mode nothing could correct what the loss cost, so, as in the paper, a
local-tracking reset ends the session: from that step on ``pose()`` returns None and
``session_ended`` says why, until a new session starts.

Before the first accepted localisation there is no map-frame pose: ``pose()`` returns None and
the runtime's watchdog keeps the base still (the arms hold) while the next queries run. A
rejected or failed localisation keeps the last alignment.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mavp.geometry import invert
from mavp.geometry.planar import pose2d_from_transform, transform_from_pose2d
from mavp.robot.interface import LocalisationCounts, Observation, PoseSource

# The odometry under a run-time pose estimate: the robot's base (wheel) odometry
# (``Observation.odom_pose``) or the head stereo pair's visual odometry, run here.
ODOMETRY = ("wheel", "vo")
_OLD_ODOMETRY = ("sim", "base")  # earlier spellings of "wheel" (mavp eval, mavp serve)


def check_odometry(value: str) -> str:
    """``value`` when it is one of ``ODOMETRY``; else a ValueError naming the valid values."""
    if value in ODOMETRY:
        return value
    renamed = f" ({value!r} is now spelled 'wheel')" if value in _OLD_ODOMETRY else ""
    raise ValueError(f"odometry must be 'wheel' (the robot's base odometry) or 'vo' (stereo visual odometry of the "
                     f"head pair), got {value!r}{renamed}")


@dataclass
class OnlineStats:
    queries: int = 0
    accepted: int = 0
    rejected: int = 0
    latency_ms: list[float] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)
    vo_frames: int = 0
    vo_lost: int = 0

    def to_dict(self) -> dict:
        lat = np.asarray(self.latency_ms, float)
        return {"queries": self.queries, "accepted": self.accepted, "rejected": self.rejected,
                "vo_frames": self.vo_frames, "vo_lost": self.vo_lost,
                "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
                "latency_ms_p95": float(np.percentile(lat, 95)) if lat.size else None,
                "reasons": dict(self.reasons)}

    def counts(self, aligned: bool) -> LocalisationCounts:
        """A snapshot of the counters, for a ``PoseSource.localisation_counts``."""
        return LocalisationCounts(queries=self.queries, accepted=self.accepted, rejected=self.rejected,
                                  reasons=dict(self.reasons), latencies=len(self.latency_ms),
                                  latest_latency_ms=self.latency_ms[-1] if self.latency_ms else None,
                                  aligned=bool(aligned))


def _check_images(obs: Observation, cameras: tuple[str, ...], what: str) -> None:
    missing = [c for c in cameras if c not in obs.images]
    if missing:
        raise ValueError(f"{what} needs the head stereo pair {cameras}; the observation has no {missing} "
                         "(render those cameras)")


class HeadVO:
    """A stereo VO of the head pair, stepped once per observation with the robot masked out
    (arm masks projected from the joint state); its ``odom`` frame is the base frame of the
    first step after ``reset`` (z up, so planar poses in it are meaningful). The camera's motion
    since the previous step by the base odometry and the joint state is the VO's motion prior
    (``motion_prior=False``: purely visual)."""

    def __init__(self, odometry, robot, cameras: tuple[str, str], motion_prior: bool = True):
        from mavp.robot.projection import ArmMaskProjector

        self.odometry = odometry
        self.cameras = tuple(cameras)
        self.motion_prior = bool(motion_prior)
        self._projector = ArmMaskProjector(robot)
        self._started = False
        self._wheelodom_from_cam: np.ndarray | None = None  # the previous step's, by the base odometry

    def reset(self) -> None:
        self._started = False
        self._wheelodom_from_cam = None

    def _prior(self, obs: Observation, base_from_cam: np.ndarray) -> np.ndarray | None:
        """Previous camera from this camera by the base odometry (None: no usable odometry)."""
        odom = np.asarray(obs.odom_pose, float)
        if not self.motion_prior or odom.shape != (3,) or not np.isfinite(odom).all():
            self._wheelodom_from_cam = None
            return None
        wheelodom_from_cam = transform_from_pose2d(odom) @ base_from_cam  # the base odometry's frame, not the VO's
        prev, self._wheelodom_from_cam = self._wheelodom_from_cam, wheelodom_from_cam
        return None if prev is None else invert(prev) @ wheelodom_from_cam

    def odom_from_cam(self, obs: Observation, base_from_cam: np.ndarray, stats: OnlineStats) -> np.ndarray:
        _check_images(obs, self.cameras, "visual odometry")
        if not self._started:
            self.odometry.reset(base_from_cam)
            self._started = True
        keep = ~self._projector.project(obs.state, self.cameras[0], 3)
        prior = self._prior(obs, base_from_cam)
        r = self.odometry.track(obs.time, obs.images[self.cameras[0]], obs.images[self.cameras[1]], keep,
                                motion_prior=prior)
        stats.vo_frames += 1
        stats.vo_lost += bool(r.tracking_lost)
        return np.asarray(r.odom_from_cam, float)


class VisualOdometryPose(PoseSource):
    """The odometry-pose baseline's pose from stereo VO instead of the base odometry: the base
    in the VO's ``odom`` frame (the first step's base frame). ``odometry``: a
    ``mavp.odometry.StereoOdometry``; ``robot``: the ``RobotModel`` (base_from_cam, masks)."""

    frame = "odom"

    def __init__(self, odometry, robot, cameras: tuple[str, str] = ("head_left", "head_right")):
        self.robot = robot
        self.cameras = tuple(cameras)
        self._vo = HeadVO(odometry, robot, self.cameras)
        self.stats = OnlineStats()

    def take_stats(self) -> dict:
        out, self.stats = self.stats.to_dict(), OnlineStats()
        return out

    def localisation_counts(self) -> LocalisationCounts:
        """No map queries (VO frames only, in ``take_stats``); never aligned to a map."""
        return self.stats.counts(aligned=False)

    def reset(self, obs: Observation) -> None:
        self._vo.reset()

    def pose(self, obs: Observation) -> np.ndarray:
        base_from_cam = self.robot.base_from_cam(obs.state, self.cameras[0])
        odom_from_cam = self._vo.odom_from_cam(obs, base_from_cam, self.stats)
        return pose2d_from_transform(odom_from_cam @ np.linalg.inv(base_from_cam))


class MapLocalisedPose(PoseSource):
    """Map-frame base pose from map localisation fused with odometry.

    ``localiser``: a ``mavp.localisation.Localiser`` for the map (with the robot model, so the
    robot is masked out); ``robot``: the ``RobotModel`` giving base_from_cam from the joint
    state; ``alignment``: an ``AlignmentConfig`` (mode ongoing / initial); ``every_n_steps``:
    how often the map is queried (control steps); ``cameras``: the head stereo pair's names in
    ``Observation.images``; ``keep_session``: ``reset()`` between trials keeps the alignment
    (a session of several trials, the odometry not reset either — Q8's initial mode);
    ``odometry``: a ``mavp.odometry.StereoOdometry`` of the head pair, or None for the base
    odometry. When the localiser masks moving regions (``Localiser.moving_masks_mode``), the
    last few steps' head images are kept (``earlier_offsets``) and passed with each query;
    ``reset`` clears them (the scene is reset between trials). With the VO, they carry its
    camera poses, so that the moving masks take the camera's motion from the VO where it
    tracked without a loss since (``LocaliserConfig.moving_ego_motion``)."""

    frame = "map"

    def __init__(self, localiser, robot, alignment=None, every_n_steps: int = 10,
                 cameras: tuple[str, str] = ("head_left", "head_right"), keep_session: bool = False,
                 odometry=None):
        from mavp.localisation.alignment import MapOdomAligner

        if every_n_steps < 1:
            raise ValueError(f"every_n_steps must be >= 1, got {every_n_steps}")
        self.localiser = localiser
        self.robot = robot
        self.aligner = MapOdomAligner(alignment)
        self.every = int(every_n_steps)
        self.cameras = tuple(cameras)
        self.keep_session = keep_session
        self.stats = OnlineStats()
        self._k = 0
        self.odometry = odometry
        self._vo = None if odometry is None else HeadVO(odometry, robot, self.cameras)
        self._offsets = localiser.earlier_offsets()
        self._history: deque = deque(maxlen=max(self._offsets, default=0))  # (EarlierFrame, VO stretch)
        self._vo_stretch = 0  # counts the VO's losses: frames of one stretch were tracked one from the other
        self.session_ended: str | None = None

    def take_stats(self) -> dict:
        """The query counts and latencies since the last call (e.g. one rollout), then clear them."""
        out, self.stats = self.stats.to_dict(), OnlineStats()
        return out

    def localisation_counts(self) -> LocalisationCounts:
        return self.stats.counts(aligned=self.aligner.aligned)

    def reset(self, obs: Observation) -> None:
        if not self.keep_session:
            self.session_ended = None
            self.aligner.reset()
            if self._vo is not None:
                self._vo.reset()
                self._vo_stretch += 1
        self._history.clear()
        self._k = 0

    def _check_images(self, obs: Observation) -> None:
        _check_images(obs, self.cameras, "map localisation")

    def _odom_from_cam(self, obs: Observation, base_from_cam: np.ndarray) -> np.ndarray:
        odom = np.asarray(obs.odom_pose, float)
        if odom.shape != (3,) or not np.all(np.isfinite(odom)):
            raise ValueError(f"odometry pose must be a finite (x, y, yaw), got {obs.odom_pose!r}")
        return transform_from_pose2d(odom) @ base_from_cam

    def _odom_pose(self, obs: Observation) -> np.ndarray | None:
        odom = None if obs.odom_pose is None else np.asarray(obs.odom_pose, float)
        return odom if odom is not None and odom.shape == (3,) and np.isfinite(odom).all() else None

    def _remember(self, obs: Observation, vo_from_cam: np.ndarray | None) -> None:
        """Keep this step's head pair (and the VO's camera pose) for later queries' moving masks."""
        if self._history.maxlen:
            from mavp.localisation.localiser import EarlierFrame

            self._history.append((EarlierFrame(np.array(obs.images[self.cameras[0]]),
                                               np.array(obs.images[self.cameras[1]]),
                                               np.asarray(obs.state, float).copy(), self._odom_pose(obs),
                                               vo_from_cam), self._vo_stretch))

    def _query(self, obs: Observation, vo_from_cam: np.ndarray | None):
        from dataclasses import replace

        self._check_images(obs)
        earlier = [e if stretch == self._vo_stretch else replace(e, vo_from_cam=None)
                   for e, stretch in (self._history[-o] for o in self._offsets if len(self._history) >= o)]
        t0 = time.perf_counter()
        res = self.localiser.localise(obs.images[self.cameras[0]], obs.images[self.cameras[1]], state=obs.state,
                                      odom_pose=self._odom_pose(obs), earlier=earlier, vo_from_cam=vo_from_cam)
        self.stats.latency_ms.append(1e3 * (time.perf_counter() - t0))
        self.stats.queries += 1
        if res.accepted:
            self.stats.accepted += 1
        else:
            self.stats.rejected += 1
            reason = (res.reason or "rejected").split(":")[0]
            self.stats.reasons[reason] = self.stats.reasons.get(reason, 0) + 1
        return res

    def pose(self, obs: Observation) -> np.ndarray | None:
        base_from_cam = self.robot.base_from_cam(obs.state, self.cameras[0])
        if self.odometry is None:
            odom_from_cam = self._odom_from_cam(obs, base_from_cam)
            t = obs.time if obs.odom_time is None else obs.odom_time
        else:
            t = obs.time
            lost = self.stats.vo_lost
            odom_from_cam = self._vo.odom_from_cam(obs, base_from_cam, self.stats)
            self._vo_stretch += self.stats.vo_lost != lost
            if self.stats.vo_lost != lost and self.aligner.config.mode == "initial" and self.aligner.aligned:
                self.session_ended = ("the head VO lost tracking: a local-tracking reset ends a session "
                                      "on its initial alignment")
        if self.session_ended is not None:
            return None
        vo_from_cam = None if self._vo is None else odom_from_cam
        initial_done = self.aligner.config.mode == "initial" and self.aligner.aligned
        loc = None
        if not initial_done and (self._k % self.every == 0 or not self.aligner.aligned):
            loc = self._query(obs, vo_from_cam)
        if not initial_done:
            self._remember(obs, vo_from_cam)
        self._k += 1
        return self.aligner.step(t, odom_from_cam, base_from_cam, localisation=loc)


# ---------------------------------------------------------------------------- constructions
# What a deployment (``mavp serve``) and a simulated rollout (``mavp eval``) both build from a
# training run: the robot model of the run's dataset, the head VO, the map pose source.
def run_dataset_path(run_config: dict) -> str | None:
    """The dataset folder a run was trained on (its calibration and robot model), or None."""
    ref = run_config.get("dataset") or {}
    return ref.get("path") if isinstance(ref, dict) else ref


def robot_model_for_run(run_config: dict):
    """The ``RobotModel`` (kinematics, cameras) of the run's dataset; a clear error without one."""
    from mavp.data import Dataset
    from mavp.robot.kinematics import RobotModel

    path = run_dataset_path(run_config)
    if not path or not Path(path).is_dir():
        raise ValueError(f"map localisation and visual odometry need the run's dataset (its calibration and robot "
                         f"model); {path!r} is not a folder")
    return RobotModel.from_dataset(Dataset(path))


def head_vo(robot, cameras: tuple[str, str] = ("head_left", "head_right")):
    """The CPU stereo VO (``mavp.odometry``, stereo-klt) of the head pair of ``robot``."""
    from mavp.odometry import make_odometry

    cl, cr = robot.camera(cameras[0]), robot.camera(cameras[1])
    right_from_left = np.linalg.inv(cr.link_from_cam) @ cl.link_from_cam
    return make_odometry("stereo-klt", cl.K(), right_from_left, (cl.width, cl.height), K_right=cr.K())


def resolve_run_map(run_config: dict, override: str | None = None, run: str = "the run") -> str:
    """The map folder to localise in: ``override``, else the run's config; a missing folder, or a
    map that changed since training (sha256 of its meta.json), is a clear error."""
    from mavp.mapping.layout import sha256_file
    from mavp.mapping.mapfile import load_map

    rec = run_config.get("map") or {}
    path = override or rec.get("path")
    if not path:
        raise ValueError(f"{run}: the policy was not trained on map-relabelled data (config map.source "
                         f"{rec.get('source')!r}) and no map was given")
    if not Path(path).is_dir():
        raise ValueError(f"map folder {path} does not exist")
    m = load_map(path)
    want = rec.get("sha256")
    if want and override is None and sha256_file(m.layout.meta_path) != want:
        raise ValueError(f"map {path} changed since the policy was trained (sha256 differs from the run's config)")
    return str(path)


def map_pose_source(map_path: str, robot, mode: str = "ongoing", every_n_steps: int = 10,
                    odometry: str = "wheel", localiser=None) -> MapLocalisedPose:
    """``MapLocalisedPose`` in ``map_path`` for ``robot``: alignment ``mode`` ongoing | initial,
    ``odometry`` one of ``ODOMETRY``: wheel (the robot's odom pose) | vo (the head stereo VO);
    ``localiser``: a ``LocaliserConfig`` (None: the defaults)."""
    from mavp.localisation import Localiser
    from mavp.localisation.config import AlignmentConfig

    check_odometry(odometry)
    return MapLocalisedPose(Localiser(map_path, localiser, robot=robot), robot, AlignmentConfig(mode=mode),
                            every_n_steps=every_n_steps, odometry=head_vo(robot) if odometry == "vo" else None)
