"""One construction of the runtime for a trained run, shared by ``mavp eval`` and ``mavp serve``.

``assemble(run, RuntimeOptions(...))`` loads the run's policy, chooses the pose source its
variant needs (``choose_pose_source``: a map-frame variant localises in the map, or takes the
simulator's true pose; an odometry-frame variant the odometry), refuses a source the variant
cannot use with an error that says what to pass instead, and builds that source. The
``Runtime`` it returns gives the ``RuntimeConfig`` of the runtime loop for a control period.
Only what lies around it differs: the simulator and its rollouts (``mavp.eval.rollout``), or
the websocket transport (``mavp.serve``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mavp.control.base_controller import MODES as CONTROLLERS
from mavp.control.base_controller import BaseControllerConfig
from mavp.control.runtime import RuntimeConfig, check_pose_noise
from mavp.localisation.config import LOCALISATION_MODES
from mavp.localisation.online import ODOMETRY, check_odometry
from mavp.policy.ensemble import check_ensemble_newest
from mavp.robot.interface import PoseSource

# auto: map for a map-frame variant, the odometry otherwise; ground-truth: SIMULATION ONLY
POSE_SOURCES = ("auto", "map", "odometry", "ground-truth")
ACT_REPLAN_EVERY = 10  # control steps an ACT chunk runs before the next query (DP / FM: their action_steps)


@dataclass(frozen=True)
class RuntimeOptions:
    """How a trained run is run. ``pose_source``: one of ``POSE_SOURCES``; ``odometry``: one of
    ``ODOMETRY``, under the pose estimate: wheel (the robot's ``odom_pose``) | vo (the head
    stereo pair's visual odometry); ``map``: the map folder (None: the run's); ``localisation``:
    the alignment mode (``LOCALISATION_MODES``); ``localise_every``: control steps between map
    queries; ``controller``: ff | ff+fb; ``replan_every``: control steps run from a chunk (None:
    ACT ``ACT_REPLAN_EVERY``, DP / FM their ``action_steps``); ``temporal_ensemble``: query
    every step, ACT's ensembling; ``ensemble_newest``: the action parts that take the newest
    chunk's value instead of the ensemble's average (e.g. ``("base",)``: a velocity variant's
    body-frame command, ``mavp.policy.ensemble``); ``pose_noise`` / ``pose_noise_model`` / ``pose_noise_sigma``:
    Q4's pose-input noise (``mavp.control.runtime.check_pose_noise``); ``max_speed_xy`` (m/s),
    ``max_yaw_rate`` (rad/s): the caps of the base command; ``policy_seed``: the policy's
    sampler's (DP / FM); ``park_hold_m``: the runtime's park hold (``RuntimeConfig.park_hold_m``;
    0: off)."""

    pose_source: str = "auto"
    odometry: str = "wheel"
    map: str | None = None
    localisation: str = "ongoing"
    localise_every: int = 10
    controller: str = "ff+fb"
    replan_every: int | None = None
    temporal_ensemble: bool = False
    ensemble_newest: tuple[str, ...] = ()
    pose_noise: str = "none"
    pose_noise_model: str = "fresh"
    pose_noise_sigma: tuple[float, float, float] | None = None
    max_speed_xy: float = BaseControllerConfig.max_speed_xy
    max_yaw_rate: float = BaseControllerConfig.max_yaw_rate
    policy_seed: int = 0
    park_hold_m: float = 0.0

    def __post_init__(self):
        if self.pose_source not in POSE_SOURCES:
            raise ValueError(f"pose_source must be one of {list(POSE_SOURCES)}, got {self.pose_source!r}")
        check_odometry(self.odometry)
        if self.localisation not in LOCALISATION_MODES:
            raise ValueError(f"localisation must be one of {list(LOCALISATION_MODES)}, got {self.localisation!r}")
        if self.localise_every < 1:
            raise ValueError(f"localise_every must be >= 1, got {self.localise_every}")
        if not self.park_hold_m >= 0:
            raise ValueError(f"park_hold_m must be >= 0 (0: off), got {self.park_hold_m}")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {list(CONTROLLERS)} (feedforward, with pose-error "
                             f"feedback), got {self.controller!r}")
        if self.replan_every is not None and self.replan_every < 1:
            raise ValueError(f"replan_every must be >= 1 or None, got {self.replan_every}")
        # a list (from JSON or YAML) becomes a tuple (of part names: "base,arm" too; of floats)
        object.__setattr__(self, "ensemble_newest", check_ensemble_newest(self.ensemble_newest,
                                                                          self.temporal_ensemble))
        object.__setattr__(self, "pose_noise_sigma",
                           check_pose_noise(self.pose_noise, self.pose_noise_model, self.pose_noise_sigma))
        for name in ("max_speed_xy", "max_yaw_rate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


def choose_pose_source(spec, options: RuntimeOptions) -> str:
    """The pose source a variant (``spec``: its ``VariantSpec``) runs with, "map", "odometry" or
    "ground-truth"; a ValueError, saying what to choose instead, for one it cannot use, or for
    ``odometry="vo"`` where there is no pose estimate for the VO to feed."""
    frame, requested = spec.pose_frame, options.pose_source
    if requested == "auto":
        kind = "map" if frame == "map" else "odometry"
    elif requested in ("map", "ground-truth") and frame != "map":
        raise ValueError(f"this variant works in the {'odometry' if frame == 'odom' else 'body'} frame and needs no "
                         f"map-frame pose; run it with pose source 'odometry' (or 'auto')")
    elif requested == "odometry" and frame == "map":
        raise ValueError("this variant needs a map-frame base pose; run it with pose source 'map' (or 'auto')")
    else:
        kind = requested
    if options.odometry == "vo" and not (kind == "map" or (kind == "odometry" and frame == "odom")):
        raise ValueError("odometry 'vo' replaces the odometry under a pose estimate: run a map-frame variant with "
                         "pose source 'map' (map localisation fused with the VO), or an odometry-pose variant")
    return kind


@dataclass(frozen=True)
class Runtime:
    """A loaded run ready for the runtime loop. ``policy``: the ``LoadedPolicy``; ``source``: its
    ``PoseSource``; ``pose_source``: what ``choose_pose_source`` chose; ``map``: the map folder
    localised in (None unless ``pose_source`` is "map")."""

    policy: object
    source: PoseSource
    pose_source: str
    map: str | None
    options: RuntimeOptions

    @property
    def cameras(self) -> list[str]:
        """The cameras the policy and the pose source read, the policy's first."""
        cameras = list(self.policy.cameras)
        return cameras + [c for c in self.source.cameras if c not in cameras]

    @property
    def replan_every(self) -> int:
        o = self.options
        if o.temporal_ensemble:
            return 1
        if o.replan_every is not None:
            return o.replan_every
        return int(self.policy.action_steps) if self.policy.policy in ("dp", "fm") else ACT_REPLAN_EVERY

    def config(self, dt: float) -> RuntimeConfig:
        """The runtime loop's config at a control period of ``dt`` seconds."""
        o = self.options
        return RuntimeConfig(replan_every=self.replan_every, temporal_ensemble=o.temporal_ensemble,
                             pose_noise=o.pose_noise, pose_noise_model=o.pose_noise_model,
                             pose_noise_sigma=o.pose_noise_sigma, park_hold_m=o.park_hold_m,
                             controller=BaseControllerConfig(mode=o.controller, dt=dt, max_speed_xy=o.max_speed_xy,
                                                             max_yaw_rate=o.max_yaw_rate))


def assemble(run: str | Path, options: RuntimeOptions) -> Runtime:
    """Load ``run``, choose its pose source (``choose_pose_source``) and build it; errors say how
    to fix the call (a missing or changed map, a run without its dataset for the robot model)."""
    from mavp.control.runtime import GroundTruthPose, OdometryPose
    from mavp.localisation.online import (
        VisualOdometryPose,
        head_vo,
        map_pose_source,
        resolve_run_map,
        robot_model_for_run,
    )
    from mavp.policy import load_policy

    policy = load_policy(run, temporal_ensemble_m=0.01 if options.temporal_ensemble else None, seed=options.policy_seed,
                         ensemble_newest=options.ensemble_newest)
    kind = choose_pose_source(policy.spec, options)
    map_path = None
    if kind == "map":
        robot = robot_model_for_run(policy.config)
        map_path = resolve_run_map(policy.config, options.map, str(run))
        source = map_pose_source(map_path, robot, options.localisation, options.localise_every, options.odometry)
    elif kind == "odometry" and options.odometry == "vo":
        robot = robot_model_for_run(policy.config)
        source = VisualOdometryPose(head_vo(robot), robot)
    elif kind == "ground-truth":
        source = GroundTruthPose()
    else:
        source = OdometryPose()
    return Runtime(policy=policy, source=source, pose_source=kind, map=map_path, options=options)


__all__ = ["ACT_REPLAN_EVERY", "ODOMETRY", "POSE_SOURCES", "Runtime", "RuntimeOptions", "assemble",
           "choose_pose_source"]
