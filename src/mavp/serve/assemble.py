"""Assemble what ``mavp serve`` runs: a loaded policy, its pose source and runtime config.

The runtime is ``mavp eval``'s: ``mavp.deploy.assemble`` chooses and builds the pose source
and the runtime config for both, with the same options spelled the same (a map-frame variant
localises against the map with ``MapLocalisedPose`` fused with odometry, an odometry-frame
variant uses the odometry pose, and ``ground-truth`` (simulation only) takes the simulator's
base pose from each observation's ``privileged`` field). Only the transport
(``mavp.serve.server``) differs from a rollout.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavp.deploy.assemble import RuntimeOptions
from mavp.serve.protocol import ObservationSpec


@dataclass(frozen=True)
class ServeConfig:
    """``pose_source``: auto (map for map-frame variants, else odometry) | map | odometry |
    ground-truth (simulation only); ``odometry``: wheel (the observation's ``odom_pose``) | vo
    (the head stereo pair's visual odometry, run on the server, as ``mavp eval --odometry vo``);
    ``map``: map folder (default: the run's config); the rest of the runtime's options as
    ``mavp.deploy.assemble.RuntimeOptions`` (``seed``: its ``policy_seed``, and the runner's
    generator); ``control_hz``: None = the run's dataset rate; ``observation_timeout_s``: an
    observation gap longer than this stops the base and resets the runner;
    ``future_tolerance_s``: how far the robot's clock may run ahead of the server's since the
    episode's first observation; ``image_sizes``: check image sizes against the run's dataset
    calibration."""

    pose_source: str = RuntimeOptions.pose_source
    odometry: str = RuntimeOptions.odometry
    map: str | None = None
    localisation: str = RuntimeOptions.localisation
    localise_every: int = RuntimeOptions.localise_every
    controller: str = RuntimeOptions.controller
    replan_every: int | None = None
    temporal_ensemble: bool = False
    ensemble_newest: tuple[str, ...] = ()  # action parts taken from the newest chunk (RuntimeOptions)
    control_hz: float | None = None
    seed: int = 0
    dry_run: bool = False
    observation_timeout_s: float = 0.5
    future_tolerance_s: float = 0.5
    image_sizes: bool = True
    # caps of the base command (pose variants: the controller's; velocity: a clip)
    max_speed_xy: float = RuntimeOptions.max_speed_xy  # m/s
    max_yaw_rate: float = RuntimeOptions.max_yaw_rate  # rad/s

    def __post_init__(self):
        # checks the options the runtime shares with mavp eval (a list or "base,arm" -> a tuple)
        object.__setattr__(self, "ensemble_newest", self.runtime_options().ensemble_newest)
        if self.control_hz is not None and not self.control_hz > 0:
            raise ValueError(f"control_hz must be > 0, got {self.control_hz}")
        for name in ("observation_timeout_s", "future_tolerance_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")

    def runtime_options(self) -> RuntimeOptions:
        return RuntimeOptions(pose_source=self.pose_source, odometry=self.odometry, map=self.map,
                              localisation=self.localisation, localise_every=self.localise_every,
                              controller=self.controller, replan_every=self.replan_every,
                              temporal_ensemble=self.temporal_ensemble, ensemble_newest=self.ensemble_newest,
                              max_speed_xy=self.max_speed_xy,
                              max_yaw_rate=self.max_yaw_rate, policy_seed=self.seed)


@dataclass
class ServedPolicy:
    """Everything a serving session needs; ``metadata`` is what a client receives on connect."""

    policy: object
    source: object  # a mavp.robot.interface.PoseSource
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


def build_served_policy(run: str | Path, cfg: ServeConfig) -> ServedPolicy:
    """Load ``run`` and build its pose source and runtime config; errors say how to fix the call."""
    from mavp.deploy.assemble import assemble

    rt = assemble(run, cfg.runtime_options())
    policy, source, kind = rt.policy, rt.source, rt.pose_source
    cameras = rt.cameras
    hz = float(cfg.control_hz or policy.config.get("fps") or 10.0)
    runtime = rt.config(1.0 / hz)
    sizes = _camera_sizes(policy.config, cameras) if cfg.image_sizes else {c: None for c in cameras}
    spec = ObservationSpec(cameras=sizes, privileged=kind == "ground-truth")
    metadata = {
        "run": str(run), "policy": policy.policy, "variant": policy.variant, "pose_source": kind,
        "odometry": cfg.odometry,
        "pose_frame": source.frame, "controller": cfg.controller if policy.spec.base_is_pose else "none",
        "control_hz": hz, "replan_every": runtime.replan_every, "dry_run": cfg.dry_run,
        "max_speed_xy": cfg.max_speed_xy, "max_yaw_rate": cfg.max_yaw_rate,
        "observation_timeout_s": cfg.observation_timeout_s, "future_tolerance_s": cfg.future_tolerance_s,
        "map": rt.map,
        "observation": spec.to_dict(),
        "command": {"base_velocity": "(3,) float64 body-frame vx m/s, vy m/s, wz rad/s",
                    "torso": "(2,) float64 lift m, yaw rad", "arm": "(14,) float64 joint targets rad, left then right",
                    "gripper": "(2,) float64 0 open .. 1 closed"},
    }
    return ServedPolicy(policy, source, runtime, spec, cfg, hz, metadata)


def runner_rng(seed: int) -> np.random.Generator:
    """The runner's generator for an episode started with ``seed`` (pose-input noise draws)."""
    return np.random.default_rng(seed)
