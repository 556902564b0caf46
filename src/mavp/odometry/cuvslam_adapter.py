"""Adapter: NVIDIA cuVSLAM (PyCuVSLAM) behind the ``StereoOdometry`` interface.

cuVSLAM is not on PyPI and needs CUDA; ``CuVSLAMOdometry`` probes ``import cuvslam`` when it
is constructed and raises ``OdometryUnavailable`` with what to do when it is absent. The rig
is described with the calibrated intrinsics and the right camera's pose in the left camera's
frame; poses come back as the left camera's pose in cuVSLAM's world, which is re-based so that
odom_from_cam starts at the pose given to ``reset``. Written against PyCuVSLAM's documented
API (Camera, Rig, Tracker.track); not exercised on this machine (no GPU here).
"""

from __future__ import annotations

import numpy as np

from mavp.geometry import invert, matrix_from_quat_wxyz
from mavp.odometry.base import OdometryResult, OdometryUnavailable


def probe_cuvslam():
    """The ``cuvslam`` module, or OdometryUnavailable naming what is missing."""
    try:
        import cuvslam
    except ImportError:
        raise OdometryUnavailable(
            "odometry='cuvslam' needs NVIDIA's PyCuVSLAM (module 'cuvslam', CUDA GPU): install it from "
            "https://github.com/nvidia-isaac/cuVSLAM releases; or use odometry='stereo-klt' (CPU)") from None
    return cuvslam


class CuVSLAMOdometry:
    name = "cuvslam"

    def __init__(self, K, right_from_left, size, K_right=None):
        """K, K_right: (3, 3) COLMAP pixel convention; right_from_left (4, 4); size (W, H)."""
        cv = probe_cuvslam()
        self._cv = cv
        K_right = K if K_right is None else K_right
        cams = []
        for k, rig_from_cam in ((np.asarray(K, float), np.eye(4)),
                                (np.asarray(K_right, float), invert(np.asarray(right_from_left, float)))):
            cam = cv.Camera()
            cam.size = (int(size[0]), int(size[1]))
            cam.focal = (float(k[0, 0]), float(k[1, 1]))
            cam.principal = (float(k[0, 2]) - 0.5, float(k[1, 2]) - 0.5)  # cuVSLAM: top-left pixel at (0, 0)
            q = _quat_xyzw(rig_from_cam[:3, :3])
            cam.rig_from_camera = cv.Pose(rotation=q, translation=rig_from_cam[:3, 3].tolist())
            cams.append(cam)
        self._rig = cv.Rig()
        self._rig.cameras = cams
        self.reset()

    def reset(self, odom_from_cam=None) -> None:
        self._tracker = self._cv.Tracker(self._rig)
        self._start = np.eye(4) if odom_from_cam is None else np.asarray(odom_from_cam, float)
        self._world_from_first = None
        self._last = self._start.copy()

    def track(self, t: float, left, right, keep=None, motion_prior=None) -> OdometryResult:
        # cuVSLAM takes no per-frame motion prior (it fuses an IMU, which this rig does not pass)
        estimate = self._tracker.track(int(round(t * 1e9)), [np.ascontiguousarray(left), np.ascontiguousarray(right)])
        pose = getattr(estimate[0] if isinstance(estimate, tuple) else estimate, "world_from_rig", None)
        if pose is None:
            return OdometryResult(t, self._last.copy(), True, False, False, 0, 0)
        p = pose.pose if hasattr(pose, "pose") else pose
        x, y, z, w = p.rotation
        T = np.eye(4)
        T[:3, :3] = matrix_from_quat_wxyz([w, x, y, z])
        T[:3, 3] = p.translation
        if self._world_from_first is None:
            self._world_from_first = T
        self._last = self._start @ invert(self._world_from_first) @ T
        return OdometryResult(t, self._last.copy(), False, False, False, 0, 0)


def _quat_xyzw(R) -> list[float]:
    from mavp.geometry import quat_wxyz_from_matrix

    w, x, y, z = quat_wxyz_from_matrix(R)
    return [float(x), float(y), float(z), float(w)]
