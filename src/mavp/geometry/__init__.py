"""Frames, rigid transforms, planar poses, interpolation and alignment (numpy/scipy only).

``mavp.geometry.pnp`` (a camera's absolute pose from 2D-3D correspondences, for localisation and
visual odometry alike) uses OpenCV and is imported by name, not from here.

Conventions (docs/architecture.md): transforms are 4x4 float64 named `a_from_b`, composed right to
left; metres, radians, seconds; planar poses are (x, y, yaw) with yaw in (-pi, pi];
quaternions are (w, x, y, z) as in MuJoCo.
"""

from mavp.geometry.align import TrajectoryAlignment, align_trajectories, umeyama
from mavp.geometry.angles import angle_difference, unwrap_angles, wrap_angle
from mavp.geometry.interpolate import (
    check_times,
    interpolate_pose2d,
    interpolate_trajectory,
    interpolate_transform,
)
from mavp.geometry.planar import pose2d_from_transform, transform_from_pose2d
from mavp.geometry.se2 import (
    body_to_world_velocity,
    se2_compose,
    se2_difference,
    se2_from_matrix,
    se2_inverse,
    se2_relative,
    se2_to_matrix,
    world_to_body_velocity,
)
from mavp.geometry.se3 import (
    check_rotation,
    check_transform,
    from_pos_quat,
    invert,
    make_transform,
    matrix_from_quat_wxyz,
    orthonormalize,
    pose_error,
    quat_wxyz_from_matrix,
    rotation_angle_between,
    rotation_z,
    se3_exp,
    se3_log,
    skew,
    so3_exp,
    so3_log,
    to_pos_quat,
    transform_points,
)
from mavp.geometry.smoothing import smooth_transform

__all__ = [
    "TrajectoryAlignment",
    "align_trajectories",
    "angle_difference",
    "body_to_world_velocity",
    "check_rotation",
    "check_times",
    "check_transform",
    "from_pos_quat",
    "interpolate_pose2d",
    "interpolate_trajectory",
    "interpolate_transform",
    "invert",
    "make_transform",
    "matrix_from_quat_wxyz",
    "orthonormalize",
    "pose2d_from_transform",
    "pose_error",
    "quat_wxyz_from_matrix",
    "rotation_angle_between",
    "rotation_z",
    "se2_compose",
    "se2_difference",
    "se2_from_matrix",
    "se2_inverse",
    "se2_relative",
    "se2_to_matrix",
    "se3_exp",
    "se3_log",
    "skew",
    "smooth_transform",
    "so3_exp",
    "so3_log",
    "to_pos_quat",
    "transform_from_pose2d",
    "transform_points",
    "umeyama",
    "unwrap_angles",
    "wrap_angle",
    "world_to_body_velocity",
]
