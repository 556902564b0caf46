"""Map localisation at run time: a ``PoseSource`` for ``mavp.control.runtime`` (Sec. III-B).

Every control step the runtime reads odometry — the robot's base odometry in its episode-local
``odom`` frame, carried to the head camera with the kinematics (the torso moves the head), or a
visual odometry's camera pose — and every ``every_n_steps`` steps it localises the head stereo
pair against the map. ``MapOdomAligner`` turns accepted localisations into the held
``map_from_odom`` alignment (Eq. 2, smoothed, gated) and reads the base pose in the map frame
(Eq. 3) at every step. Modes (``AlignmentConfig.mode``): ``ongoing`` updates the alignment
throughout; ``initial`` keeps the first accepted one for the session and stops querying the
map (the paper's Q8).

Before the first accepted localisation there is no map-frame pose: ``pose()`` returns None and
the runtime's watchdog keeps the base still (the arms hold) while the next queries run. A
rejected or failed localisation keeps the last alignment.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mavp.control.runtime import PoseSource
from mavp.geometry.planar import transform_from_pose2d
from mavp.robot.interface import Observation


@dataclass
class OnlineStats:
    queries: int = 0
    accepted: int = 0
    rejected: int = 0
    latency_ms: list[float] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        lat = np.asarray(self.latency_ms, float)
        return {"queries": self.queries, "accepted": self.accepted, "rejected": self.rejected,
                "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
                "latency_ms_p95": float(np.percentile(lat, 95)) if lat.size else None,
                "reasons": dict(self.reasons)}


class MapLocalisedPose(PoseSource):
    """Map-frame base pose from map localisation fused with odometry.

    ``localiser``: a ``mavp.localisation.Localiser`` for the map (with the robot model, so the
    robot is masked out); ``robot``: the ``RobotModel`` giving base_from_cam from the joint
    state; ``alignment``: an ``AlignmentConfig`` (mode ongoing / initial); ``every_n_steps``:
    how often the map is queried (control steps); ``cameras``: the head stereo pair's names in
    ``Observation.images``; ``keep_session``: ``reset()`` between trials keeps the alignment
    (a session of several trials, the odometry not reset either — Q8's initial mode)."""

    frame = "map"

    def __init__(self, localiser, robot, alignment=None, every_n_steps: int = 10,
                 cameras: tuple[str, str] = ("head_left", "head_right"), keep_session: bool = False):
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

    def take_stats(self) -> dict:
        """The query counts and latencies since the last call (e.g. one rollout), then clear them."""
        out, self.stats = self.stats.to_dict(), OnlineStats()
        return out

    def reset(self, obs: Observation) -> None:
        if not self.keep_session:
            self.aligner.reset()
        self._k = 0

    def _odom_from_cam(self, obs: Observation, base_from_cam: np.ndarray) -> np.ndarray:
        odom = np.asarray(obs.odom_pose, float)
        if odom.shape != (3,) or not np.all(np.isfinite(odom)):
            raise ValueError(f"odometry pose must be a finite (x, y, yaw), got {obs.odom_pose!r}")
        return transform_from_pose2d(odom) @ base_from_cam

    def _query(self, obs: Observation):
        missing = [c for c in self.cameras if c not in obs.images]
        if missing:
            raise ValueError(f"map localisation needs the head stereo pair {self.cameras}; the observation has no "
                             f"{missing} (render those cameras)")
        t0 = time.perf_counter()
        res = self.localiser.localise(obs.images[self.cameras[0]], obs.images[self.cameras[1]], state=obs.state)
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
        odom_from_cam = self._odom_from_cam(obs, base_from_cam)
        t = obs.time if obs.odom_time is None else obs.odom_time
        initial_done = self.aligner.config.mode == "initial" and self.aligner.aligned
        loc = None
        if not initial_done and (self._k % self.every == 0 or not self.aligner.aligned):
            loc = self._query(obs)
        self._k += 1
        return self.aligner.step(t, odom_from_cam, base_from_cam, localisation=loc)
