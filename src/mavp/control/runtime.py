"""The runtime loop: policy at its chunk rate, base controller at the control rate.

One loop runs a loaded policy on anything that implements ``mavp.robot.interface.Robot``.
Per control step it reads an observation, obtains the base pose estimate from a
``PoseSource`` (``mavp.robot.interface``: simulator ground truth for the early gate, odometry for the odometry-pose
baseline, map localisation fused with odometry later), queries the policy when the current
chunk is used up, and turns the active action into a ``Command``: velocity variants send the
predicted base velocity directly, pose variants go through the feedforward + feedback
controller (Sec. III). Pose-input noise (Q4) perturbs only what the policy sees.

Watchdogs: odometry older than ``odom_timeout_s`` (``Observation.odom_time``), or a pose source
with no usable estimate (None, NaN), stops the base for that step — the arms, torso and grippers
hold their last command — and the reason is logged in ``StepLog.watchdog``; the loop resumes by
itself once fresh data arrives. Whether a rejected localisation keeps the last alignment is the
pose source's business (see ``mavp.localisation``); this loop only sees its estimate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mavp.control.base_controller import BaseController, BaseControllerConfig
from mavp.data.features import GT_BASE_POSE, STATE_SLICES
from mavp.geometry import se2_difference, wrap_angle
from mavp.robot.interface import Command, Observation, PoseSource

# Q4 pose-input noise levels (paper Sec. IV-C): (sigma_xy m, sigma_yaw rad)
POSE_NOISE_LEVELS = {
    "none": (0.0, 0.0),
    "low": (0.01, np.radians(0.5)),
    "medium": (0.02, np.radians(1.0)),
    "high": (0.04, np.radians(2.0)),
}
# How the noise is drawn: "fresh" at every policy query (white noise), or "held": one offset per
# rollout (reset), like a localisation bias that persists over a trial.
POSE_NOISE_MODELS = ("fresh", "held")


def check_pose_noise(level: str, model: str, sigma=None) -> tuple[float, float, float] | None:
    """Validate a pose-input noise setting: ``level`` of ``POSE_NOISE_LEVELS``, ``model`` of
    ``POSE_NOISE_MODELS``, and ``sigma``, an explicit (x m, y m, yaw rad) std in place of the
    level (None: the level's). Returns ``sigma`` as a tuple of floats (or None)."""
    if level not in POSE_NOISE_LEVELS:
        raise ValueError(f"pose_noise must be one of {list(POSE_NOISE_LEVELS)}, got {level!r}")
    if model not in POSE_NOISE_MODELS:
        raise ValueError(f"pose_noise_model must be one of {list(POSE_NOISE_MODELS)}, got {model!r}")
    if sigma is None:
        return None
    values = np.asarray(sigma, float).ravel()
    if values.shape != (3,) or not (np.isfinite(values).all() and (values >= 0).all()):
        raise ValueError(f"pose_noise_sigma must be three finite values >= 0 (x m, y m, yaw rad), got {sigma!r}")
    if level != "none":
        raise ValueError(f"give either a pose_noise level or pose_noise_sigma, not both (got {level!r} and {sigma!r})")
    return tuple(float(v) for v in values)


def pose_noise_std(level: str, sigma=None) -> np.ndarray:
    """(3,) std (x m, y m, yaw rad) of the pose-input noise: ``sigma`` when given, else the level's."""
    if sigma is not None:
        return np.asarray(sigma, float)
    s_xy, s_yaw = POSE_NOISE_LEVELS[level]
    return np.array([s_xy, s_xy, s_yaw])


@dataclass(frozen=True)
class RuntimeConfig:
    """``replan_every``: control steps executed from a chunk before the policy is queried
    again (1 with temporal ensembling); ``temporal_ensemble``: query every step and average
    overlapping chunks (ACT); ``pose_noise``: a level of ``POSE_NOISE_LEVELS``;
    ``pose_noise_model``: one of ``POSE_NOISE_MODELS``; ``pose_noise_sigma``: an explicit
    (x m, y m, yaw rad) std in place of the level (``check_pose_noise``)."""

    replan_every: int = 10
    temporal_ensemble: bool = False
    pose_noise: str = "none"
    pose_noise_model: str = "fresh"
    pose_noise_sigma: tuple[float, float, float] | None = None
    controller: BaseControllerConfig = field(default_factory=BaseControllerConfig)
    # Target hysteresis: a new base target replaces the active one only when it differs by
    # more than this, so a parked base does not creep on the policy's regression noise.
    target_deadband_m: float = 0.01
    target_deadband_rad: float = float(np.radians(1.0))
    # Park hold (0: off): once the active target has stood for park_hold_steps control steps,
    # a new one replaces it only when it differs by more than park_hold_m / park_hold_rad, so a
    # base parked for the arms does not creep on targets that drift slowly while they work.
    park_hold_m: float = 0.0
    park_hold_rad: float = float(np.radians(3.0))
    park_hold_steps: int = 5
    # The same for velocity variants: predicted velocities below this are sent as zero.
    velocity_deadband_m_s: float = 0.01
    velocity_deadband_rad_s: float = float(np.radians(1.0))
    # Watchdog: odometry older than this (s) stops the base.
    odom_timeout_s: float = 0.5

    def __post_init__(self):
        if not self.odom_timeout_s > 0:
            raise ValueError(f"odom_timeout_s must be > 0, got {self.odom_timeout_s}")
        if self.park_hold_steps < 1:
            raise ValueError(f"park_hold_steps must be >= 1, got {self.park_hold_steps}")
        for name in ("target_deadband_m", "target_deadband_rad", "velocity_deadband_m_s", "velocity_deadband_rad_s",
                     "park_hold_m", "park_hold_rad"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.replan_every < 1:
            raise ValueError(f"replan_every must be >= 1, got {self.replan_every}")
        object.__setattr__(self, "pose_noise_sigma",
                           check_pose_noise(self.pose_noise, self.pose_noise_model, self.pose_noise_sigma))


class GroundTruthPose(PoseSource):
    """SIMULATION ONLY: the simulator's true base pose stands in for map localisation (the
    early gate); the map frame is then the simulator's world frame."""

    frame = "map"

    def pose(self, obs: Observation) -> np.ndarray:
        return np.asarray(obs.privileged[GT_BASE_POSE], float)


class OdometryPose(PoseSource):
    """The episode-local odometry pose (the odometry-pose baseline's frame)."""

    frame = "odom"

    def pose(self, obs: Observation) -> np.ndarray:
        return np.asarray(obs.odom_pose, float)


@dataclass
class StepLog:
    time: float
    pose: np.ndarray | None
    target: np.ndarray | None
    command: np.ndarray
    watchdog: str | None = None  # why the base was stopped this step, if it was


class PolicyRunner:
    """Turns observations into commands with a loaded policy (``mavp.policy.load_policy``)."""

    def __init__(self, policy, pose_source: PoseSource, config: RuntimeConfig, rng: np.random.Generator):
        self.policy = policy
        self.spec = policy.spec
        self.source = pose_source
        self.config = config
        self.rng = rng
        self.controller = BaseController(config.controller)
        self.chunk: dict[str, np.ndarray] | None = None
        self.k = 0
        self.active_target: np.ndarray | None = None
        self._held_steps = 0  # control steps the active target has stood (the park hold)
        self.latencies_ms: list[float] = []
        self.last_command: Command | None = None
        self.watchdog_stops = 0
        self._last_raw_target: np.ndarray | None = None
        self._pose_offset: np.ndarray | None = None

    def reset(self, obs: Observation) -> None:
        self.policy.reset()
        self.source.reset(obs)
        self.controller.reset()
        self.chunk = None
        self.k = 0
        self.active_target = None
        self._held_steps = 0
        self.last_command = None
        self._last_raw_target = None
        self._pose_offset = None  # a held pose-noise offset is drawn again for every rollout

    def _watchdog(self, obs: Observation, pose: np.ndarray | None) -> str | None:
        if obs.odom_time is not None and obs.time - obs.odom_time > self.config.odom_timeout_s:
            return f"odometry is {obs.time - obs.odom_time:.2f} s old (timeout {self.config.odom_timeout_s} s)"
        needs_pose = self.spec.has_pose_input or self.spec.base_is_pose
        if needs_pose and (pose is None or not np.all(np.isfinite(pose))):
            return "no usable base-pose estimate" if pose is None else f"base-pose estimate is not finite: {pose}"
        return None

    def _stop(self, obs: Observation, pose, reason: str) -> tuple[Command, StepLog]:
        """Base at rest; everything else holds its last command (or the measured state)."""
        self.watchdog_stops += 1
        self.controller.reset()
        self._last_raw_target = None
        self.chunk = None  # replan from fresh data once the watchdog clears
        last = self.last_command
        if last is None:
            st = np.asarray(obs.state, float)
            arm = np.concatenate([st[STATE_SLICES["left_arm"]], st[STATE_SLICES["right_arm"]]])
            torso, grip = st[STATE_SLICES["torso"]], st[STATE_SLICES["gripper"]]
        else:
            torso, arm, grip = last.torso, last.arm, last.gripper
        cmd = Command(np.zeros(3), torso, arm, grip)
        p = None if pose is None else np.asarray(pose, float).copy()
        return cmd, StepLog(obs.time, p, None, cmd.base_velocity, watchdog=reason)

    def _select_target(self, candidate: np.ndarray, following: np.ndarray | None):
        """(active target, next target for feedforward or None to hold)."""
        cfg = self.config
        if self.active_target is not None:
            d = float(np.hypot(*(candidate[:2] - self.active_target[:2])))
            dyaw = abs(float(wrap_angle(candidate[2] - self.active_target[2])))
            parked = cfg.park_hold_m > 0 and self._held_steps >= cfg.park_hold_steps
            radius, radius_yaw = ((cfg.park_hold_m, cfg.park_hold_rad) if parked
                                  else (cfg.target_deadband_m, cfg.target_deadband_rad))
            if d <= radius and dyaw <= radius_yaw:
                self._held_steps += 1
                return self.active_target, None
        self.active_target = np.asarray(candidate, float).copy()
        self._held_steps = 0
        return self.active_target, following

    def _velocity(self, v: np.ndarray) -> np.ndarray:
        cfg = self.config
        v = np.asarray(v, float).copy()
        if np.hypot(v[0], v[1]) < cfg.velocity_deadband_m_s:
            v[:2] = 0.0
        if abs(v[2]) < cfg.velocity_deadband_rad_s:
            v[2] = 0.0
        # the controller's speed caps hold for velocity variants too (they bypass the controller)
        speed, cap = float(np.hypot(v[0], v[1])), cfg.controller.max_speed_xy
        if speed > cap:
            v[:2] *= cap / speed
        v[2] = float(np.clip(v[2], -cfg.controller.max_yaw_rate, cfg.controller.max_yaw_rate))
        return v

    def _policy_pose(self, pose: np.ndarray | None) -> np.ndarray | None:
        if not self.spec.has_pose_input:
            return None
        if pose is None:
            raise RuntimeError("the policy needs a base pose but the pose source has none")
        std = pose_noise_std(self.config.pose_noise, self.config.pose_noise_sigma)
        if not std.any():
            return pose
        held = self.config.pose_noise_model == "held"
        if not held or self._pose_offset is None:
            self._pose_offset = self.rng.normal(0.0, 1.0, 3) * std
        noisy = pose + self._pose_offset
        noisy[2] = wrap_angle(noisy[2])
        return noisy

    def act(self, obs: Observation) -> tuple[Command, StepLog]:
        pose = self.source.pose(obs)
        reason = self._watchdog(obs, pose)
        if reason is not None:
            return self._stop(obs, pose, reason)
        need = self.chunk is None or self.k >= min(self.config.replan_every, len(self.chunk["arm"]))
        if not (self.config.temporal_ensemble or need) and getattr(self.policy, "n_obs_steps", 1) > 1:
            # a policy with an observation history (DP / FM, 2 steps) sees every frame
            self.policy.observe({"images": obs.images, "state": obs.state, "base_pose": self._policy_pose(pose)})
        if self.config.temporal_ensemble or need:
            t0 = time.perf_counter()
            inputs = {"images": obs.images, "state": obs.state, "base_pose": self._policy_pose(pose)}
            if self.config.temporal_ensemble:
                a = self.policy.step(inputs)
                self.chunk = {k: np.asarray(v)[None] for k, v in a.items()}
            else:
                self.chunk = self.policy.predict(inputs)
            self.latencies_ms.append(1000 * (time.perf_counter() - t0))
            self.k = 0
        k = self.k
        c = self.chunk
        target = None
        if self.spec.base_is_pose:
            nxt = c["base"][k + 1] if k + 1 < len(c["base"]) else None
            if nxt is None and self.config.temporal_ensemble and self._last_raw_target is not None:
                # one ensembled target per step: the feedforward follows its rate of change
                prev = self._last_raw_target
                nxt = np.asarray(c["base"][k], float) + se2_difference(c["base"][k], prev)
            self._last_raw_target = np.asarray(c["base"][k], float).copy()
            target, nxt = self._select_target(c["base"][k], nxt)
            base_v = self.controller.command(target, nxt, pose)
        else:
            base_v = self._velocity(c["base"][k])
        cmd = Command(base_v, c["torso"][k], c["arm"][k], np.clip(c["gripper"][k], 0.0, 1.0))
        self.k += 1
        self.last_command = cmd
        return cmd, StepLog(obs.time, None if pose is None else pose.copy(),
                            None if target is None else np.asarray(target).copy(), cmd.base_velocity)


def run_episode(robot, runner: PolicyRunner, obs: Observation, max_steps: int, stop=None) -> list[StepLog]:
    """Run until ``stop(obs)`` is true or ``max_steps`` control steps have passed."""
    runner.reset(obs)
    log: list[StepLog] = []
    for _ in range(max_steps):
        cmd, entry = runner.act(obs)
        log.append(entry)
        robot.apply(cmd)
        obs = robot.observe()
        if stop is not None and stop(obs):
            break
    return log
