"""Visual odometry of the head stereo pair (the high-rate half of Sec. III-B's pose estimate).

    make_odometry("stereo-klt" | "cuvslam", K, right_from_left, size) -> StereoOdometry
    odometry.track(t, left, right, keep, motion_prior) -> OdometryResult (odom_from_cam, tracking_lost, ...)
    evaluate_odometry(dataset, episode) -> dict    drift % of distance, fps (simulated data)
"""

from __future__ import annotations

from mavp.odometry.base import OdometryResult, OdometryUnavailable, StereoOdometry

ODOMETRY_BACKENDS = ("stereo-klt", "cuvslam")


def make_odometry(name: str, K, right_from_left, size, config=None, K_right=None) -> StereoOdometry:
    """An odometry backend by name. K, K_right: (3, 3) COLMAP pixel convention; size (W, H)."""
    if name == "stereo-klt":
        from mavp.odometry.stereo_vo import StereoVO

        return StereoVO(K, right_from_left, config, K_right)
    if name == "cuvslam":
        from mavp.odometry.cuvslam_adapter import CuVSLAMOdometry

        return CuVSLAMOdometry(K, right_from_left, size, K_right)
    raise ValueError(f"unknown odometry {name!r}; choose one of {ODOMETRY_BACKENDS}")


def evaluate_odometry(*args, **kwargs):
    from mavp.odometry.evaluate import evaluate_odometry as _evaluate

    return _evaluate(*args, **kwargs)


evaluate_odometry.__doc__ = "SIMULATION ONLY. See mavp.odometry.evaluate."

__all__ = ["ODOMETRY_BACKENDS", "OdometryResult", "OdometryUnavailable", "StereoOdometry", "evaluate_odometry",
           "make_odometry"]
