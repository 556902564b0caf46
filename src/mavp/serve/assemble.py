"""Assemble what ``mavp serve`` runs: a loaded policy, its pose source and runtime config.

The pieces are those of ``mavp eval`` (``mavp.eval.rollout``): a map-frame variant localises
against the map with ``MapLocalisedPose`` fused with odometry (the same construction as
``mavp eval --pose-source map``), an odometry-frame variant uses the odometry pose, and
``ground-truth`` (simulation only) takes the simulator's base pose from each observation's
``privileged`` field. Only the transport (``mavp.serve.server``) differs from a rollout.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavp.serve.protocol import ObservationSpec

POSE_SOURCES = ("auto", "map", "odometry", "ground-truth")


@dataclass(frozen=True)
class ServeConfig:
    """``pose_source``: auto (map for map-frame variants, else odometry) | map | odometry |
    ground-truth (simulation only); ``odometry``: base (the observation's ``odom_pose``) | vo (the
    head stereo pair's visual odometry, run on the server, as ``mavp eval --odometry vo``); ``map``:
    map folder (default: the run's config); ``control_hz``:
    None = the run's dataset rate; ``observation_timeout_s``: an observation gap longer than this
    stops the base and resets the runner; ``future_tolerance_s``: how far the robot's clock may
    run ahead of the server's since the episode's first observation; ``image_sizes``: check image
    sizes against the run's dataset calibration."""

    pose_source: str = "auto"
    odometry: str = "base"  # base: the observation's odom_pose; vo: stereo VO of the head pair, on the server
    map: str | None = None
    localisation: str = "ongoing"
    localise_every: int = 10
    controller: str = "ff+fb"
    replan_every: int | None = None
    temporal_ensemble: bool = False
    control_hz: float | None = None
    seed: int = 0
    dry_run: bool = False
    observation_timeout_s: float = 0.5
    future_tolerance_s: float = 0.5
    image_sizes: bool = True
    max_speed_xy: float = 0.5  # m/s: caps of the base command (pose variants: the controller's; velocity: a clip)
    max_yaw_rate: float = 1.0  # rad/s

    def __post_init__(self):
        if self.pose_source not in POSE_SOURCES:
            raise ValueError(f"pose_source must be one of {list(POSE_SOURCES)}, got {self.pose_source!r}")
        if self.odometry not in ("base", "vo"):
            raise ValueError(f"odometry must be 'base' (the robot's odom_pose) or 'vo' (stereo VO of the head "
                             f"pair), got {self.odometry!r}")
        if self.controller not in ("ff", "ff+fb"):
            raise ValueError(f"controller must be 'ff' or 'ff+fb', got {self.controller!r}")
        if self.localisation not in ("ongoing", "initial"):
            raise ValueError(f"localisation must be 'ongoing' or 'initial', got {self.localisation!r}")
        if self.localise_every < 1:
            raise ValueError(f"localise_every must be >= 1, got {self.localise_every}")
        if self.control_hz is not None and not self.control_hz > 0:
            raise ValueError(f"control_hz must be > 0, got {self.control_hz}")
        for name in ("observation_timeout_s", "future_tolerance_s", "max_speed_xy", "max_yaw_rate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


@dataclass
class ServedPolicy:
    """Everything a serving session needs; ``metadata`` is what a client receives on connect."""

    policy: object
    source: object
    runtime: object  # mavp.control.runtime.RuntimeConfig
    spec: ObservationSpec
    config: ServeConfig
    control_hz: float
    metadata: dict


def _camera_sizes(run_config: dict, cameras: list[str]) -> dict[str, tuple[int, int] | None]:
    """camera -> (H, W) from the run's dataset (what calibration and training saw), else None."""
    from mavp.localisation.online import run_dataset_path

    path = run_dataset_path(run_config)
    shapes = {}
    if path and Path(path).is_dir():
        from mavp.data import Dataset

        shapes = Dataset(path).camera_shapes
    return {c: (tuple(int(v) for v in shapes[c]) if c in shapes else None) for c in cameras}


def choose_pose_source(spec, requested: str) -> str:
    """The pose source a variant is served with, or ValueError for one that does not fit it."""
    frame = spec.pose_frame
    if requested == "auto":
        return "map" if frame == "map" else "odometry"
    if requested in ("map", "ground-truth") and frame != "map":
        raise ValueError(f"this variant works in the {'odometry' if frame == 'odom' else 'body'} frame and needs no "
                         f"map-frame pose; serve it with --pose-source odometry (or auto)")
    if requested == "odometry" and frame == "map":
        raise ValueError("this variant needs a map-frame base pose; serve it with --pose-source map (or auto)")
    return requested


def build_served_policy(run: str | Path, cfg: ServeConfig) -> ServedPolicy:
    """Load ``run`` and build its pose source and runtime config; errors say how to fix the call."""
    from mavp.control.base_controller import BaseControllerConfig
    from mavp.control.runtime import GroundTruthPose, OdometryPose, RuntimeConfig
    from mavp.localisation.online import (
        VisualOdometryPose,
        head_vo,
        map_pose_source,
        resolve_run_map,
        robot_model_for_run,
    )
    from mavp.policy import load_policy

    policy = load_policy(run, temporal_ensemble_m=0.01 if cfg.temporal_ensemble else None, seed=cfg.seed)
    kind = choose_pose_source(policy.spec, cfg.pose_source)
    cameras = list(policy.cameras)
    map_path = None
    # the same constructions `mavp eval --pose-source map [--odometry vo]` rolls out with
    if kind == "map":
        robot = robot_model_for_run(policy.config)
        map_path = resolve_run_map(policy.config, cfg.map, str(run))
        source = map_pose_source(map_path, robot, cfg.localisation, cfg.localise_every, cfg.odometry)
    elif cfg.odometry == "vo":
        if kind != "odometry" or policy.spec.pose_frame != "odom":
            raise ValueError("--odometry vo replaces the odometry under a pose estimate: serve a map-frame variant "
                             "with --pose-source map, or an odometry-pose variant")
        robot = robot_model_for_run(policy.config)
        source = VisualOdometryPose(head_vo(robot), robot)
    elif kind == "ground-truth":
        source = GroundTruthPose()
    else:
        source = OdometryPose()
    cameras += [c for c in source.cameras if c not in cameras]
    hz = float(cfg.control_hz or policy.config.get("fps") or 10.0)
    replan = cfg.replan_every or (int(policy.action_steps) if policy.policy in ("dp", "fm") else 10)
    runtime = RuntimeConfig(replan_every=1 if cfg.temporal_ensemble else replan,
                            temporal_ensemble=cfg.temporal_ensemble,
                            controller=BaseControllerConfig(mode=cfg.controller, dt=1.0 / hz,
                                                            max_speed_xy=cfg.max_speed_xy,
                                                            max_yaw_rate=cfg.max_yaw_rate))
    sizes = _camera_sizes(policy.config, cameras) if cfg.image_sizes else {c: None for c in cameras}
    spec = ObservationSpec(cameras=sizes, privileged=kind == "ground-truth")
    metadata = {
        "run": str(run), "policy": policy.policy, "variant": policy.variant, "pose_source": kind,
        "odometry": cfg.odometry,
        "pose_frame": source.frame, "controller": cfg.controller if policy.spec.base_is_pose else "none",
        "control_hz": hz, "replan_every": runtime.replan_every, "dry_run": cfg.dry_run,
        "max_speed_xy": cfg.max_speed_xy, "max_yaw_rate": cfg.max_yaw_rate,
        "observation_timeout_s": cfg.observation_timeout_s, "future_tolerance_s": cfg.future_tolerance_s,
        "map": map_path,
        "observation": spec.to_dict(),
        "command": {"base_velocity": "(3,) float64 body-frame vx m/s, vy m/s, wz rad/s",
                    "torso": "(2,) float64 lift m, yaw rad", "arm": "(14,) float64 joint targets rad, left then right",
                    "gripper": "(2,) float64 0 open .. 1 closed"},
    }
    return ServedPolicy(policy, source, runtime, spec, cfg, hz, metadata)


def runner_rng(seed: int) -> np.random.Generator:
    """The runner's generator for an episode started with ``seed`` (pose-input noise draws)."""
    return np.random.default_rng(seed)
