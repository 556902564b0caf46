"""Dataset feature keys and vector layouts (docs/contract.md). One place that names them.

Every per-frame vector is float32. Poses are (x, y, yaw) in metres and radians, yaw wrapped
to (-pi, pi]. Velocities are body-frame (vx, vy, wz) in m/s and rad/s.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

# Cameras: the head stereo pair (mapping, localisation, odometry) and one camera per wrist.
HEAD_LEFT = "head_left"
HEAD_RIGHT = "head_right"
WRIST_LEFT = "wrist_left"
WRIST_RIGHT = "wrist_right"
CAMERAS = (HEAD_LEFT, HEAD_RIGHT, WRIST_LEFT, WRIST_RIGHT)


def image_key(camera: str) -> str:
    """The feature key of a camera's images. A camera of a dataset written by another tool
    whose key does not start with "observation.images." is named by its whole key."""
    return camera if camera.startswith("observation.") else f"observation.images.{camera}"


def camera_of_key(key: str) -> str:
    """Inverse of `image_key`."""
    return key.removeprefix("observation.images.")


# observation.state layout: arm joints, grippers, torso (docs/contract.md order).
ARM_JOINTS = 7
STATE_NAMES = (
    [f"left_arm_j{i}" for i in range(1, ARM_JOINTS + 1)]
    + [f"right_arm_j{i}" for i in range(1, ARM_JOINTS + 1)]
    + ["left_gripper", "right_gripper", "torso_lift", "torso_yaw"]
)
STATE_DIM = len(STATE_NAMES)  # 18
STATE_SLICES = {
    "left_arm": slice(0, 7),
    "right_arm": slice(7, 14),
    "gripper": slice(14, 16),
    "torso": slice(16, 18),
}

STATE = "observation.state"                    # (18,)  see STATE_NAMES; gripper 0 open .. 1 closed
ODOM_POSE = "observation.odom_pose"            # (3,)   episode-local odom frame, identity at start
BASE_POSE_MAP = "observation.base_pose_map"    # (3,)   after relabel: map-frame base pose
ACTION = "action"                              # (21,)  the commanded action, ACTION_NAMES

POSE_NAMES = ["x", "y", "yaw"]
VELOCITY_NAMES = ["vx", "vy", "wz"]

# The parts of `action`, each named as it was stored before format 2 (one column per part):
# commanded body-frame base velocity, arm joint position targets (left then right), gripper
# targets (0 open .. 1 closed, left then right), torso lift (m) and yaw (rad) targets.
BASE_VELOCITY = "action.base_velocity"         # (3,)
ARM = "action.arm"                             # (14,)
GRIPPER = "action.gripper"                     # (2,)
TORSO = "action.torso"                         # (2,)
ACTION_PART_NAMES: dict[str, list[str]] = {
    BASE_VELOCITY: [f"base_{name}" for name in VELOCITY_NAMES],
    ARM: STATE_NAMES[:14],
    GRIPPER: ["left_gripper", "right_gripper"],
    TORSO: ["torso_lift", "torso_yaw"],
}
ACTION_NAMES = [name for names in ACTION_PART_NAMES.values() for name in names]
ACTION_DIM = len(ACTION_NAMES)  # 21
ACTION_PARTS: dict[str, slice] = {}
_start = 0
for _key, _names in ACTION_PART_NAMES.items():
    ACTION_PARTS[_key] = slice(_start, _start + len(_names))
    _start += len(_names)
del _start, _key, _names

# name -> (dim, names) for every per-frame vector a recorded episode has.
VECTOR_FEATURES: dict[str, tuple[int, list[str]]] = {
    STATE: (STATE_DIM, STATE_NAMES),
    ODOM_POSE: (3, POSE_NAMES),
    ACTION: (ACTION_DIM, ACTION_NAMES),
}


def join_action(parts: Mapping[str, np.ndarray]) -> np.ndarray:
    """(T, 21) float32 `action` from its parts: `BASE_VELOCITY`, `ARM`, `GRIPPER`, `TORSO`
    -> (T, 3), (T, 14), (T, 2), (T, 2)."""
    missing = [key for key in ACTION_PARTS if key not in parts]
    if missing:
        raise KeyError(f"join_action: missing parts {missing}")
    return np.concatenate([np.asarray(parts[key], np.float32) for key in ACTION_PARTS], axis=-1)


def action_part(frames: Mapping[str, np.ndarray], part: str) -> np.ndarray:
    """One part of `frames[ACTION]` (a view): `BASE_VELOCITY`, `ARM`, `GRIPPER` or `TORSO`."""
    if ACTION not in frames:
        raise KeyError(f"frames have no {ACTION!r} feature (they have {sorted(frames)})")
    return np.asarray(frames[ACTION])[..., ACTION_PARTS[part]]

# Simulator ground truth, stored apart under meta/mavp/ground_truth/ (never read by a stage
# that a real robot runs; evaluation code that reads it says so).
GT_BASE_POSE = "base_pose_world"               # (3,)   true planar base pose in the world
GT_SIM_QPOS = "sim_qpos"                       # (nq,)  full MuJoCo state, for re-rendering
GT_STEPS_DONE = "steps_done"                   # (n_steps,) 0/1 per task step, as it evolves
