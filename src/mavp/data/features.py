"""Dataset feature keys and vector layouts (docs/contract.md). One place that names them.

Every per-frame vector is float32. Poses are (x, y, yaw) in metres and radians, yaw wrapped
to (-pi, pi]. Velocities are body-frame (vx, vy, wz) in m/s and rad/s.
"""

from __future__ import annotations

# Cameras: the head stereo pair (mapping, localisation, odometry) and one camera per wrist.
HEAD_LEFT = "head_left"
HEAD_RIGHT = "head_right"
WRIST_LEFT = "wrist_left"
WRIST_RIGHT = "wrist_right"
CAMERAS = (HEAD_LEFT, HEAD_RIGHT, WRIST_LEFT, WRIST_RIGHT)


def image_key(camera: str) -> str:
    return f"observation.images.{camera}"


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
BASE_VELOCITY = "action.base_velocity"         # (3,)   commanded body-frame velocity
ARM = "action.arm"                             # (14,)  joint position targets, left then right
GRIPPER = "action.gripper"                     # (2,)   0 open .. 1 closed, left then right
TORSO = "action.torso"                         # (2,)   lift (m) and yaw (rad) targets

POSE_NAMES = ["x", "y", "yaw"]
VELOCITY_NAMES = ["vx", "vy", "wz"]

# name -> (dim, names) for every per-frame vector a recorded episode has.
VECTOR_FEATURES: dict[str, tuple[int, list[str]]] = {
    STATE: (STATE_DIM, STATE_NAMES),
    ODOM_POSE: (3, POSE_NAMES),
    BASE_VELOCITY: (3, VELOCITY_NAMES),
    ARM: (2 * ARM_JOINTS, STATE_NAMES[:14]),
    GRIPPER: (2, ["left_gripper", "right_gripper"]),
    TORSO: (2, ["torso_lift", "torso_yaw"]),
}

# Simulator ground truth, stored apart under meta/mavp/ground_truth/ (never read by a stage
# that a real robot runs; evaluation code that reads it says so).
GT_BASE_POSE = "base_pose_world"               # (3,)   true planar base pose in the world
GT_SIM_QPOS = "sim_qpos"                       # (nq,)  full MuJoCo state, for re-rendering
GT_STEPS_DONE = "steps_done"                   # (n_steps,) 0/1 per task step, as it evolves
