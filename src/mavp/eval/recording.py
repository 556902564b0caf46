"""A rerun recording of one rollout (``mavp eval --rerun N``): open the ``.rrd`` in the rerun
viewer to scrub through the run step by step.

Logged per control step, on the timelines ``step`` and ``time``, all in the map frame of the
pose estimate (the simulator's world for the ground-truth pose source; for map localisation the
truth is carried into the map frame with the reference-image fit, SIMULATION ONLY):
``map/base/true`` (true base pose), ``map/base/estimate`` (what the policy and controller used),
``map/base/target`` (the active base target), their trails, ``camera/head_left`` (JPEG), and
the scalars ``tracking/target_error_cm`` and ``tracking/estimate_error_cm``.
Needs ``rerun-sdk`` (``pip install mavp[viz]``); without it the recording is refused with a
clear message before any rollout starts.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

ARROW_M = 0.15  # length of the heading arrows


def check_available() -> None:
    try:
        import rerun  # noqa: F401
    except ImportError:
        raise ValueError("rerun recordings need rerun-sdk: pip install 'mavp[viz]'") from None


def _arrow(rr, pose, colour):
    x, y, yaw = (float(v) for v in pose)
    return rr.Arrows3D(origins=[[x, y, 0.0]], vectors=[[ARROW_M * math.cos(yaw), ARROW_M * math.sin(yaw), 0.0]],
                       colors=[colour])


class RolloutRecording:
    """Collects one rollout into ``path`` (an .rrd file)."""

    def __init__(self, path: str | Path, label: str, dt: float, camera: str = "head_left"):
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(f"mavp_rollout/{label}")
        self.rec.save(str(self.path))
        self.dt = dt
        self.camera = camera
        self.k = 0

    def _time(self, k: int) -> None:
        self.rec.set_time("step", sequence=k)
        self.rec.set_time("time", duration=k * self.dt)

    def observe(self, obs, true_pose: np.ndarray) -> None:
        """One observation (the first, then one per control step) and the true base pose."""
        rr = self.rr
        self._time(self.k)
        self.rec.log("map/base/true", _arrow(rr, true_pose, (40, 160, 40)))
        img = obs.images.get(self.camera)
        if img is not None:
            self.rec.log(f"camera/{self.camera}", rr.Image(np.ascontiguousarray(img)).compress(jpeg_quality=80))
        self.k += 1

    def finish(self, log, true_poses: list[np.ndarray]) -> Path:
        """The estimates and targets of the finished rollout (``StepLog`` per step), and trails."""
        rr = self.rr
        for k, e in enumerate(log):
            self._time(k)
            if e.pose is not None:
                self.rec.log("map/base/estimate", _arrow(rr, e.pose, (40, 90, 220)))
                err = np.hypot(*(np.asarray(e.pose[:2]) - np.asarray(true_poses[k][:2])))
                self.rec.log("tracking/estimate_error_cm", rr.Scalars(100 * float(err)))
            if e.target is not None:
                self.rec.log("map/base/target", _arrow(rr, e.target, (220, 60, 40)))
                if e.pose is not None:
                    self.rec.log("tracking/target_error_cm",
                                 rr.Scalars(100 * float(np.hypot(*(e.target[:2] - e.pose[:2])))))
        self.rec.set_time("step", sequence=len(log))
        trail = np.asarray(true_poses, float)
        self.rec.log("map/trail/true", rr.LineStrips3D([np.c_[trail[:, :2], np.zeros(len(trail))]],
                                                       colors=[(40, 160, 40)]))
        est = np.asarray([e.pose for e in log if e.pose is not None], float).reshape(-1, 3)
        if len(est):
            self.rec.log("map/trail/estimate", rr.LineStrips3D([np.c_[est[:, :2], np.zeros(len(est))]],
                                                               colors=[(40, 90, 220)]))
        self.rec.flush()
        return self.path


__all__ = ["RolloutRecording", "check_available"]
