"""The paper's six control variants (Table II) and the action-chunk labels they train on.

A variant fixes two things: which base pose, if any, the policy sees as input, and how the
base part of each predicted action is expressed (a body-frame velocity, or a pose target in
the odom or map frame). Everything else (images, arm/gripper/torso state and targets) is the
same for all six.

Physical action layout of one chunk step (Eq. 4), ``ACTION_DIM = 21`` floats::

    [ base (3) | torso (2) | arm (14) | gripper (2) ]

``base`` is (vx, vy, wz) in m/s, rad/s for velocity variants and (x, y, yaw) in m, rad for
pose-target variants. Networks never see raw yaw: ``normalize.Normalizer`` encodes it as
(cos, sin).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mavp.data import features as F

BASE_SLICE = slice(0, 3)
TORSO_SLICE = slice(3, 5)
ARM_SLICE = slice(5, 19)
GRIPPER_SLICE = slice(19, 21)
ACTION_DIM = 21
ACTION_PARTS = {"base": BASE_SLICE, "torso": TORSO_SLICE, "arm": ARM_SLICE,
                "gripper": GRIPPER_SLICE}

POSE_INPUTS = ("none", "odom", "map")
BASE_ACTIONS = ("velocity", "odom-pose", "map-pose")
_POSE_KEY = {"odom": F.ODOM_POSE, "map": F.BASE_POSE_MAP}


@dataclass(frozen=True)
class VariantSpec:
    """What a variant feeds the policy and what it asks it to predict.

    pose_input: "none" | "odom" | "map"  — the base pose the policy sees, (x, y, yaw).
    base_action: "velocity" | "odom-pose" | "map-pose" — the base part of each action.
    pose_noise: add Gaussian noise to the pose input during training (Eq. 6-7).
    relative_targets: the network learns each pose target as an SE(2) offset from the pose
      input it was given (``target_from_pose``); outputs are decoded back into absolute
      targets in the same frame, so the controller always tracks map-frame (or odom-frame)
      targets. Same targets, easier regression: a base that should stay put is an offset of
      zero rather than an absolute coordinate reproduced to the centimetre. With pose noise,
      labels are taken relative to the perturbed input, so the absolute targets stay as
      demonstrated (Eq. 7).
    """

    name: str
    pose_input: str
    base_action: str
    pose_noise: bool = False
    relative_targets: bool = False

    def __post_init__(self):
        if self.pose_input not in POSE_INPUTS:
            raise ValueError(f"variant {self.name!r}: pose_input must be one of {POSE_INPUTS},"
                             f" got {self.pose_input!r}")
        if self.base_action not in BASE_ACTIONS:
            raise ValueError(f"variant {self.name!r}: base_action must be one of "
                             f"{BASE_ACTIONS}, got {self.base_action!r}")
        if self.pose_noise and self.pose_input == "none":
            raise ValueError(f"variant {self.name!r}: pose_noise needs a pose input; set "
                             "pose_input to 'odom' or 'map', or pose_noise to False")
        same_frame = self.base_action.removesuffix("-pose") == self.pose_input
        if self.relative_targets and not (self.base_is_pose and same_frame):
            raise ValueError(f"variant {self.name!r}: relative_targets needs pose targets in "
                             "the frame of the pose input; set relative_targets to False")

    @property
    def has_pose_input(self) -> bool:
        return self.pose_input != "none"

    @property
    def base_is_pose(self) -> bool:
        return self.base_action != "velocity"

    @property
    def pose_frame(self) -> str | None:
        """The frame of the base pose the variant needs at run time: "odom", "map", or None
        (a velocity variant without pose input needs no pose)."""
        if "odom" in (self.pose_input, self.base_action.removesuffix("-pose")):
            return "odom"
        return "map" if self.has_pose_input or self.base_is_pose else None

    @property
    def pose_input_key(self) -> str | None:
        """Dataset key of the pose series the policy sees, or None."""
        return _POSE_KEY.get(self.pose_input)

    @property
    def base_label_key(self) -> str:
        """Dataset key of the series the base part of the action is read from: the velocity
        part of the `action` feature (``F.BASE_VELOCITY``) or a pose feature."""
        if self.base_action == "velocity":
            return F.BASE_VELOCITY
        return _POSE_KEY[self.base_action.removesuffix("-pose")]

    @property
    def required_keys(self) -> tuple[str, ...]:
        """The episode features the variant reads (the velocity comes out of `action`)."""
        keys = [F.STATE, F.ACTION]
        if self.base_label_key != F.BASE_VELOCITY:
            keys.append(self.base_label_key)
        if self.pose_input_key is not None:
            keys.append(self.pose_input_key)
        return tuple(dict.fromkeys(keys))

    @property
    def action_angle_dims(self) -> tuple[int, ...]:
        """Indices of the physical action vector that are angles (yaw of a pose target)."""
        return (2,) if self.base_is_pose else ()


VARIANTS: dict[str, VariantSpec] = {
    v.name: v
    for v in (
        VariantSpec("velocity", pose_input="none", base_action="velocity"),
        VariantSpec("odometry-pose", pose_input="odom", base_action="odom-pose"),
        VariantSpec("map-pose-no-input", pose_input="none", base_action="map-pose"),
        VariantSpec("velocity-with-pose", pose_input="map", base_action="velocity"),
        VariantSpec("map-pose", pose_input="map", base_action="map-pose"),
        VariantSpec("map-pose-aug", pose_input="map", base_action="map-pose", pose_noise=True),
    )
}


def get_variant(name: str, **changes) -> VariantSpec:
    """The named variant, optionally with fields changed (e.g. ``pose_input="none"``)."""
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; choose one of {sorted(VARIANTS)}")
    if changes.get("pose_input") == "none" and "relative_targets" not in changes:
        changes["relative_targets"] = False  # no pose input: nothing to be relative to
    return dataclasses.replace(VARIANTS[name], **changes) if changes else VARIANTS[name]


def check_frames(frames: dict[str, np.ndarray], spec: VariantSpec, where: str = "") -> None:
    """Raise a KeyError naming what a variant needs and the episode lacks."""
    missing = [k for k in spec.required_keys if k not in frames]
    if missing:
        hint = (" (map-frame poses come from `mavp relabel DATA --map MAP`)"
                if F.BASE_POSE_MAP in missing else "")
        raise KeyError(f"variant {spec.name!r} needs episode features {missing}{where}{hint}")


def per_frame_actions(frames: dict[str, np.ndarray], spec: VariantSpec) -> np.ndarray:
    """(T, ACTION_DIM) float32 physical action label of every frame of one episode.

    Read from the episode's `action` feature (and a pose feature for pose targets): the base
    part of frame j is the commanded velocity at j, or, for pose targets, the pose
    at frame j + 1 (where the base should be after action j), the last pose repeated at the
    episode end.
    """
    check_frames(frames, spec)
    if spec.base_is_pose:
        base = np.asarray(frames[spec.base_label_key], dtype=np.float32)
        base = np.concatenate([base[1:], base[-1:]], axis=0)
    else:
        base = F.action_part(frames, F.BASE_VELOCITY)
    parts = [F.action_part(frames, key) for key in (F.TORSO, F.ARM, F.GRIPPER)]
    out = np.concatenate([base, *parts], axis=1).astype(np.float32)
    if out.shape[1] != ACTION_DIM:
        raise ValueError(f"action layout has {out.shape[1]} dims, expected {ACTION_DIM}")
    return out


def targets_relative_to(targets: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(..., H, 3) absolute pose targets -> offsets in the frame of ``pose`` (..., 3)."""
    from mavp.geometry import se2_relative

    return se2_relative(np.asarray(pose)[..., None, :], targets)


def targets_from_relative(offsets: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Inverse of ``targets_relative_to``: offsets (..., H, 3) -> absolute targets."""
    from mavp.geometry import se2_compose

    return se2_compose(np.broadcast_to(np.asarray(pose)[..., None, :], offsets.shape), offsets)


def chunk_indices(t: np.ndarray, horizon: int, length: int) -> np.ndarray:
    """(B, H) frame indices of the chunk steps t .. t+H-1, clamped at the episode end."""
    return np.minimum(np.asarray(t)[:, None] + np.arange(horizon)[None, :], length - 1)


def target_chunk(actions: np.ndarray, t: int, horizon: int) -> np.ndarray:
    """(H, ACTION_DIM) labels of the chunk that starts at frame t (see ``per_frame_actions``).

    Step k is the action of frame t + k; past the episode end the last action repeats, so a
    pose target holds the final pose.
    """
    return actions[chunk_indices(np.array([t]), horizon, len(actions))[0]]
