"""Sessions of trials without resetting the robot: the paper's Q8 protocol in the simulator.

The paper's ``initial alignment only`` keeps the local-to-map alignment of the first accepted
localisation for a whole deployment session, while odometry runs on across policy restarts;
``ongoing map localisation`` keeps correcting it. A session here runs ``trials`` trials back
to back from one ``SimEnv.reset``:

1. trial 1 starts as any rollout; trial k > 1 starts where the robot parked after trial k-1;
2. between trials the grippers open, the arms and torso go to the demonstrations' start
   posture and the base drives back to a start pose of the demonstrations (the map-frame base
   pose of a demo's first frame, chosen by the next trial's seed) with the feedforward +
   feedback controller on the session's own pose estimate — nothing is teleported, so in
   ``initial`` mode the odometry drift of the whole session is in that estimate;
3. then a person resets the scene (``SimEnv.reset_scene``: objects only) and the policy
   restarts (the runner is reset; the pose source keeps its alignment and odometry).

Both modes run the same sessions, so the comparison differs only in the alignment mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavp.control.base_controller import BaseController, BaseControllerConfig
from mavp.data import features as F
from mavp.geometry import se2_difference
from mavp.geometry.planar import pose2d_from_transform, transform_from_pose2d
from mavp.robot.interface import Command


@dataclass(frozen=True)
class ReturnConfig:
    """How the base drives back between trials: within ``tolerance_m`` / ``tolerance_deg`` of
    the start pose (by the robot's own estimate) for ``settle_steps`` steps, or at most
    ``max_duration_s``."""

    tolerance_m: float = 0.03
    tolerance_deg: float = 3.0
    settle_steps: int = 5
    max_duration_s: float = 30.0


class StartArea:
    """Where trials start: the map-frame base pose and the state of each demonstration's first
    frame (from the relabelled dataset the policy was trained on)."""

    def __init__(self, poses: np.ndarray, states: np.ndarray):
        self.poses = np.asarray(poses, float).reshape(-1, 3)
        self.states = np.asarray(states, float).reshape(len(self.poses), -1)
        if not len(self.poses):
            raise ValueError("a start area needs at least one demonstration start")

    @classmethod
    def from_dataset(cls, path) -> StartArea:
        from mavp.data import Dataset

        ds = Dataset(path)
        poses, states = [], []
        for i in ds.episode_indices:
            ep = ds.episode(i)
            if F.BASE_POSE_MAP not in ep.frames:
                raise ValueError(f"{path}: episode {i} has no {F.BASE_POSE_MAP} (relabel the dataset first); "
                                 "sessions drive back to the demonstrations' map-frame start poses")
            poses.append(ep.frames[F.BASE_POSE_MAP][0])
            states.append(ep.frames[F.STATE][0])
        return cls(np.stack(poses), np.stack(states))

    def pick(self, seed: int) -> tuple[np.ndarray, np.ndarray]:
        k = int(np.random.default_rng(np.random.SeedSequence([seed, 7])).integers(len(self.poses)))
        return self.poses[k].copy(), self.states[k].copy()


def drive_back(env, source, goal: np.ndarray, state: np.ndarray, config: ReturnConfig = ReturnConfig(),
               on_step=None) -> dict:
    """Drive the base to ``goal`` (map frame, by ``source``'s estimate) with the grippers open
    and the arms / torso commanded to ``state``'s posture; returns what happened."""
    s = F.STATE_SLICES
    torso = np.asarray(state[s["torso"]], float)
    arm = np.concatenate([state[s["left_arm"]], state[s["right_arm"]]]).astype(float)
    controller = BaseController(BaseControllerConfig(mode="ff+fb", dt=env.dt))
    tol_rad = math.radians(config.tolerance_deg)
    max_steps = int(round(config.max_duration_s * env.control_hz))
    obs = env.observe()
    settled, steps, err = 0, 0, None
    while steps < max_steps:
        steps += 1
        pose = source.pose(obs)
        if pose is None or not np.all(np.isfinite(pose)):
            v = np.zeros(3)  # no estimate: stand still (the pose source keeps trying)
            settled = 0
        else:
            err = se2_difference(goal, pose)
            close = np.hypot(*err[:2]) < config.tolerance_m and abs(err[2]) < tol_rad
            settled = settled + 1 if close else 0
            v = np.zeros(3) if settled >= config.settle_steps else controller.command(goal, None, pose)
        env.apply(Command(v, torso, arm, np.zeros(2)))
        obs = env.observe()
        if on_step is not None:
            on_step(obs)
        if settled >= config.settle_steps:
            break
    return {"steps": steps, "duration_s": steps * env.dt, "reached": settled >= config.settle_steps,
            "estimate_error_cm": None if err is None else float(100 * np.hypot(*err[:2])),
            "obs": obs}


def map_from_world_planar(source) -> np.ndarray | None:
    """SIMULATION ONLY: the planar transform from the simulator's world to the map frame of a
    ``MapLocalisedPose`` (fitted on the map's reference images against the mapping demos'
    ground truth), to measure the pose estimate against the truth; None where unavailable."""
    from mavp.localisation.evaluate import fit_world_from_map
    from mavp.localisation.online import MapLocalisedPose

    if not isinstance(source, MapLocalisedPose):
        return None
    fit = fit_world_from_map(source.localiser.map)
    if fit is None:
        return None
    world_from_map, rot = fit
    T = world_from_map.copy()
    T[:3, :3] = rot
    return np.linalg.inv(T)


def true_pose_in_map(map_from_world: np.ndarray | None, world_pose: np.ndarray) -> np.ndarray:
    """The true base pose in the estimate's frame (the world itself when no map is involved)."""
    if map_from_world is None:
        return np.asarray(world_pose, float)
    return pose2d_from_transform(map_from_world @ transform_from_pose2d(np.asarray(world_pose, float)))


def session_seeds(seeds: list[int], trials: int) -> list[list[int]]:
    """Consecutive seeds grouped into sessions of ``trials`` (the last may be shorter)."""
    if trials < 1:
        raise ValueError(f"session trials must be >= 1, got {trials}")
    return [seeds[i:i + trials] for i in range(0, len(seeds), trials)]


__all__ = ["ReturnConfig", "StartArea", "drive_back", "map_from_world_planar", "session_seeds", "true_pose_in_map"]
