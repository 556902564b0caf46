"""The robot interface that the simulator and a real robot implement, and the pose sources
that the runtime loop reads.

The runtime loop (``mavp.control``) only sees these types: it reads an ``Observation``, asks a
``PoseSource`` for the base pose, and sends a ``Command`` at the control rate. Everything
simulator-specific (ground truth) lives in ``Observation.privileged``, which no
deployment-side component reads.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from mavp.data import features as F


@dataclass
class Command:
    """One control step. ``base_velocity``: body-frame (vx, vy, wz) in m/s, rad/s;
    ``torso``: (lift m, yaw rad) targets; ``arm``: 14 joint targets (rad), left then right;
    ``gripper``: 2 commands in [0 open, 1 closed]."""

    base_velocity: np.ndarray
    torso: np.ndarray
    arm: np.ndarray
    gripper: np.ndarray

    def __post_init__(self):
        for name, dim in (("base_velocity", 3), ("torso", 2), ("arm", 14), ("gripper", 2)):
            v = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if v.shape != (dim,):
                raise ValueError(f"Command.{name} must have {dim} values, got shape {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"Command.{name} contains NaN or inf: {v}")
            setattr(self, name, v)

    def as_features(self) -> dict[str, np.ndarray]:
        """The command as the dataset's `action` feature: (21,) float32, `features.ACTION_NAMES`."""
        return {F.ACTION: F.join_action({F.BASE_VELOCITY: self.base_velocity, F.TORSO: self.torso,
                                         F.ARM: self.arm, F.GRIPPER: self.gripper})}


@dataclass
class Observation:
    """What the robot reports at one control step. ``images``: camera -> (H, W, 3) uint8;
    ``state``: (18,) in ``features.STATE_NAMES`` order; ``odom_pose``: (x, y, yaw) of the base in
    the episode-local odometry frame; ``odom_time``: when that odometry pose was measured (s, on
    the same clock as ``time``; None: with this observation), so the runtime can tell stale
    odometry; ``privileged``: simulator ground truth, empty on a robot."""

    time: float
    images: dict[str, np.ndarray]
    state: np.ndarray
    odom_pose: np.ndarray
    privileged: dict[str, np.ndarray] = field(default_factory=dict)
    odom_time: float | None = None


class Robot(Protocol):
    """What a robot (simulated or real) offers the runtime loop."""

    control_hz: float

    def observe(self) -> Observation: ...

    def apply(self, command: Command) -> None:
        """Send one command and advance one control period."""
        ...


@dataclass(frozen=True)
class LocalisationCounts:
    """A snapshot of a map-localising pose source's counters since its last ``take_stats``:
    map ``queries``, ``accepted`` and ``rejected`` ones, the rejections by ``reasons`` (first
    word of the reason -> count), how many query latencies were measured (``latencies``) and the
    latest (``latest_latency_ms``, ms), and whether the odometry is ``aligned`` to the map now.
    Two snapshots around a step say what that step did."""

    queries: int
    accepted: int
    rejected: int
    reasons: dict[str, int]
    latencies: int
    latest_latency_ms: float | None
    aligned: bool


class PoseSource(Protocol):
    """Where the runtime loop's base-pose estimate comes from: the simulator's true pose (the
    early gate), the odometry, or map localisation (``mavp.localisation.online``).

    ``frame``: the frame of ``pose()``, "map" or "odom"; ``cameras``: the images the source
    reads from ``Observation.images`` (the runtime asks the robot for them); ``keep_session``:
    set by the runtime before each ``reset``: True when the next trial continues a session
    (Q8), so ``reset`` keeps what the source estimated; a source without such state ignores it.
    ``session_ended``: why the source can give no estimate for the rest of the session (e.g. a
    local-tracking reset under an initial-only alignment), or None; a new session clears it.
    A class that subclasses ``PoseSource`` gets the defaults written here."""

    frame: str = "map"
    cameras: tuple[str, ...] = ()
    keep_session: bool = False
    session_ended: str | None = None

    def reset(self, obs: Observation) -> None:
        """A new trial starts with ``obs``."""

    def pose(self, obs: Observation) -> np.ndarray | None:
        """(3,) base pose (x, y, yaw) in ``frame``, metres and radians; None when there is no
        usable estimate (the runtime's watchdog then stops the base)."""
        ...

    def take_stats(self) -> dict | None:
        """What the source counted since the last call (localisation queries, acceptances,
        latencies: ``OnlineStats.to_dict``), then cleared; None for a source that counts nothing."""
        return None

    def localisation_counts(self) -> LocalisationCounts | None:
        """Its counters now, without clearing them; None for a source that counts nothing."""
        return None
