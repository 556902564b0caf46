"""What a task is: a static scene, per-episode randomisation, ordered steps with physical
success checks, and a scripted demonstration."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Step:
    """One ordered task step. ``tolerance_m`` / ``tolerance_deg`` document the base-placement
    tolerance tau that the step's physics implies (grasp radius, receptacle clearance)."""

    name: str
    description: str
    tolerance_m: float = 0.03
    tolerance_deg: float = 3.0


class Task:
    name: str = ""
    description: str = ""
    steps: tuple[Step, ...] = ()
    nominal_start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_duration_s: float = 60.0
    initially_active_welds: tuple[str, ...] = ()
    home_torso: tuple[float, float] = (0.05, 0.0)
    # Bumped when the task's scene or demonstration changes, so that recordings of another
    # revision are told apart: written to meta/mavp/sim.json, keyed into the bench's record
    # units, and a recording of another revision cannot be resumed.
    revision: int = 0

    # ---------------------------------------------------------------- scene
    def build_scene(self, builder) -> None:
        raise NotImplementedError

    def reset(self, env, rng: np.random.Generator) -> dict:
        """Place the task's objects for a new episode; returns what was randomised."""
        return {}

    def home_posture(self) -> dict:
        """Arms folded in front of the chest, grippers pointing down: joint angles (rad)."""
        # IK solution for the pinch points at (0.5, +-0.22, 0.9) m in the base frame
        left = [-1.148, 0.032, -0.008, -1.357, 0.034, 2.504, 0.001]
        right = [-1.148, -0.032, 0.008, -1.357, -0.034, 2.504, -0.001]
        return {"arm": np.array(left + right), "torso": np.array(self.home_torso)}

    # ---------------------------------------------------------------- dynamics hooks
    def before_physics(self, env, h: float) -> None:
        """Called before every physics step (moving scenery, e.g. a conveyor)."""

    def after_control_step(self, env) -> None:
        """Called after every control step (attachments that follow physics)."""

    def on_grasp(self, env, side: str, obj: str) -> None:
        """A gripper grasped ``obj``."""

    def on_release(self, env, side: str, obj: str) -> None:
        """A gripper released ``obj``."""

    def release_target(self, env, obj: str) -> tuple[str, np.ndarray] | None:
        """(name, world point) where ``obj`` should be let go, for the release events
        (``SimEnv.releases``); None where the task names none (e.g. anywhere inside a drawer)."""
        return None

    # ---------------------------------------------------------------- success
    def step_done(self, env, k: int) -> bool:
        raise NotImplementedError

    # ---------------------------------------------------------------- demonstration
    def demonstration(self, env, op) -> Iterator:
        raise NotImplementedError


def work_pose(target_xy, approach_yaw: float, standoff: float) -> np.ndarray:
    """A base pose facing ``approach_yaw`` whose centre is ``standoff`` metres behind the point."""
    x, y = target_xy
    return np.array([x - standoff * math.cos(approach_yaw), y - standoff * math.sin(approach_yaw), approach_yaw])


def inside_box(p, center, half_xy, z_range, yaw: float = 0.0) -> bool:
    """Whether point ``p`` lies in an upright box region (world frame, yaw-rotated)."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = p[0] - center[0], p[1] - center[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    return abs(lx) <= half_xy[0] and abs(ly) <= half_xy[1] and z_range[0] <= p[2] <= z_range[1]
