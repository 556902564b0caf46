"""A CPU stereo visual odometry: KLT tracks, stereo triangulation, PnP against keyframes.

Keyframe: corners (Shi-Tomasi) in the left image, tracked into the right image with KLT,
triangulated with the calibrated rig (any rig: ``cv2.triangulatePoints`` on both projection
matrices) and kept when their depth, right-image reprojection and vertical disparity are
sane. Each new frame: the keyframe's points are tracked from the previous left image (KLT,
forward-backward checked), and PnP + RANSAC on the keyframe's 3-D points gives
cam_from_keyframe; odom_from_cam = odom_from_keyframe @ inv(cam_from_keyframe). A new
keyframe is made when too few points survive or the camera moved far from the keyframe.

A motion prior (the camera's motion since the previous frame from the base odometry and the
joint state, ``track(..., motion_prior=...)``) gates the tracks before PnP: a track further
than ``prior_gate_px`` from where the predicted pose puts its keyframe point moved in the
world (a conveyor belt, a carried box) and is dropped, so that a rigidly moving majority
cannot win RANSAC. A PnP step that the prior rules out is vetoed: the frame is reported lost
and the pose dead-reckoned on the prior. That catches what the gate cannot: when too few
tracks pass it (a carried box filling the view while the camera turns), all of them go to
PnP. Without a prior the VO is purely visual.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mavp.geometry import invert, pose_error
from mavp.geometry.pnp import solve_pnp
from mavp.odometry.base import OdometryResult


@dataclass(frozen=True)
class StereoVOConfig:
    """Corners: at most ``max_corners`` with ``min_corner_distance_px`` between them; KLT window
    ``klt_window_px`` over ``klt_levels`` pyramid levels, forward-backward error at most
    ``max_fb_error_px``; stereo points with depth in [``min_depth_m``, ``max_depth_m``] and
    right reprojection at most ``max_stereo_error_px``. PnP: ``ransac_threshold_px``, at least
    ``min_inliers``. New keyframe below ``keyframe_min_tracks`` tracked points or beyond
    ``keyframe_max_m`` / ``keyframe_max_deg`` from the keyframe. With a motion prior, tracks
    further than ``prior_gate_px`` from their predicted position are dropped before PnP (the
    gate is skipped when it would leave fewer than ``min_inliers``, so a wrong prior cannot lose
    tracking), and a PnP step further from the prior's than ``prior_veto_m`` +
    ``prior_veto_rel`` of the prior's translation, or ``prior_veto_deg`` + ``prior_veto_rel`` of
    its rotation, is vetoed (the frame counts as lost; the prior carries the pose). ``seed``:
    RANSAC sampling."""

    max_corners: int = 500
    min_corner_distance_px: float = 7.0
    corner_quality: float = 0.005
    klt_window_px: int = 9  # 21 drifted 2-3x more at 320x240 (benchmarks/bench_odometry.py; README)
    klt_levels: int = 3
    max_fb_error_px: float = 1.0
    min_depth_m: float = 0.2
    max_depth_m: float = 12.0
    max_stereo_error_px: float = 1.0
    ransac_threshold_px: float = 1.5
    min_inliers: int = 25
    keyframe_min_tracks: int = 65  # chosen with the prior; purely visual, 80 drifted less on D&D and drawer_packing
    keyframe_max_m: float = 0.5
    keyframe_max_deg: float = 20.0
    prior_gate_px: float = 1.0
    prior_veto_m: float = 0.02
    prior_veto_deg: float = 1.0
    prior_veto_rel: float = 0.3  # the simulated base odometry errs by up to ~20% of a step
    seed: int = 0

    def __post_init__(self):
        if self.max_corners < 20 or self.min_inliers < 6 or self.keyframe_min_tracks < self.min_inliers:
            raise ValueError("StereoVOConfig: need max_corners >= 20, min_inliers >= 6 and "
                             "keyframe_min_tracks >= min_inliers")
        if not 0 < self.min_depth_m < self.max_depth_m:
            raise ValueError("StereoVOConfig: need 0 < min_depth_m < max_depth_m")
        if not self.prior_gate_px > 0:
            raise ValueError("StereoVOConfig: need prior_gate_px > 0")
        if not (self.prior_veto_m > 0 and self.prior_veto_deg > 0 and self.prior_veto_rel >= 0):
            raise ValueError("StereoVOConfig: need prior_veto_m > 0, prior_veto_deg > 0 and prior_veto_rel >= 0")


class StereoVO:
    """Stereo VO of the head pair. K: (3, 3) left intrinsics, COLMAP pixel convention (as the
    calibration stores them), K_right likewise (None: the left's); right_from_left: (4, 4)."""

    name = "stereo-klt"

    def __init__(self, K, right_from_left, config: StereoVOConfig | None = None, K_right=None):
        self.config = config or StereoVOConfig()
        self.K = np.asarray(K, float)
        self.K_right = self.K if K_right is None else np.asarray(K_right, float)
        if self.K.shape != (3, 3) or self.K_right.shape != (3, 3):
            raise ValueError("K and K_right must be (3, 3) intrinsics matrices")
        self.right_from_left = np.asarray(right_from_left, float)
        if self.right_from_left.shape != (4, 4) or not np.isfinite(self.right_from_left).all():
            raise ValueError("right_from_left must be a finite (4, 4) transform")
        off = np.array([[1, 0, -0.5], [0, 1, -0.5], [0, 0, 1.0]])  # COLMAP -> OpenCV pixel centres
        self._K_cv = off @ self.K
        self._Kr_cv = off @ self.K_right
        self._P_left = self._K_cv @ np.eye(4)[:3]
        self._P_right = self._Kr_cv @ self.right_from_left[:3]
        self._klt = dict(winSize=(self.config.klt_window_px,) * 2, maxLevel=self.config.klt_levels,
                         criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
        self.reset()

    def reset(self, odom_from_cam=None) -> None:
        self.odom_from_cam = np.eye(4) if odom_from_cam is None else np.asarray(odom_from_cam, float).copy()
        self._kf_pose: np.ndarray | None = None
        self._kf_xyz = np.zeros((0, 3))
        self._pts = np.zeros((0, 2), np.float32)
        self._prev: np.ndarray | None = None
        self._lost = False
        self._t: float | None = None
        self.frames = 0
        self.lost_frames = 0
        self.gated_tracks = 0  # tracks the motion prior dropped, over all frames
        self.vetoed_frames = 0  # frames whose PnP step the motion prior ruled out

    # --- stereo keyframe -----------------------------------------------------------------

    def _track(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray, guess: np.ndarray | None = None):
        """KLT pts from image a to b with a forward-backward check; (points in b, ok mask)."""
        if len(pts) == 0:
            return pts, np.zeros(0, bool)
        flags = 0
        nxt = None
        if guess is not None:
            nxt, flags = guess.astype(np.float32).copy(), cv2.OPTFLOW_USE_INITIAL_FLOW
        p1, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, nxt, flags=flags, **self._klt)
        p0, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, p1, pts.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **self._klt)
        fb = np.linalg.norm(p0 - pts, axis=1)
        h, w = a.shape
        inside = (p1[:, 0] >= 0) & (p1[:, 0] < w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] < h - 1)
        ok = (st.ravel() == 1) & (st2.ravel() == 1) & (fb < self.config.max_fb_error_px) & inside
        return p1, ok

    def _keyframe(self, gl: np.ndarray, gr: np.ndarray, keep: np.ndarray | None) -> bool:
        c = self.config
        mask = None if keep is None else keep.astype(np.uint8) * 255
        corners = cv2.goodFeaturesToTrack(gl, c.max_corners, c.corner_quality, c.min_corner_distance_px, mask=mask)
        if corners is None or len(corners) < c.min_inliers:
            return False
        pl = corners.reshape(-1, 2).astype(np.float32)
        # The right image sees a point shifted along the baseline; start KLT at the disparity of
        # a point 2 m away so that large disparities converge.
        guess = pl.copy()
        guess[:, 0] += self._Kr_cv[0, 0] * self.right_from_left[0, 3] / 2.0
        pr, ok = self._track(gl, gr, pl, guess)
        pl, pr = pl[ok], pr[ok]
        if len(pl) < c.min_inliers:
            return False
        X = cv2.triangulatePoints(self._P_left, self._P_right, pl.T.astype(float), pr.T.astype(float))
        X = (X[:3] / X[3]).T
        xr = X @ self.right_from_left[:3, :3].T + self.right_from_left[:3, 3]
        proj = xr @ self._Kr_cv.T
        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.linalg.norm(proj[:, :2] / proj[:, 2:3] - pr, axis=1)
        good = ((X[:, 2] >= c.min_depth_m) & (X[:, 2] <= c.max_depth_m) & (xr[:, 2] > 0)
                & (err <= c.max_stereo_error_px))
        if good.sum() < c.min_inliers:
            return False
        self._kf_xyz = X[good]
        self._pts = pl[good]
        self._kf_pose = self.odom_from_cam.copy()
        return True

    # --- the interface -------------------------------------------------------------------

    def _gate(self, pts: np.ndarray, xyz: np.ndarray, motion_prior: np.ndarray) -> np.ndarray:
        """Tracks that sit within ``prior_gate_px`` of where the predicted pose (the previous
        pose moved by the prior) puts their keyframe points (bool mask)."""
        cam_from_kf = invert(self.odom_from_cam @ motion_prior) @ self._kf_pose
        X = xyz @ cam_from_kf[:3, :3].T + cam_from_kf[:3, 3]
        uv = X @ self._K_cv.T
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.linalg.norm(uv[:, :2] / uv[:, 2:3] - pts, axis=1)
            return (X[:, 2] > 1e-6) & (r <= self.config.prior_gate_px)

    def _vetoed(self, pose: np.ndarray, motion_prior: np.ndarray) -> bool:
        """Whether the step from the last pose to ``pose`` lies further from the prior's step
        than the base odometry can err."""
        c = self.config
        d_m, d_rad = pose_error(self.odom_from_cam @ motion_prior, pose)
        p_m, p_rad = pose_error(np.eye(4), motion_prior)
        return bool(d_m > c.prior_veto_m + c.prior_veto_rel * p_m
                    or np.degrees(d_rad) > c.prior_veto_deg + c.prior_veto_rel * np.degrees(p_rad))

    def track(self, t: float, left, right, keep=None, motion_prior=None) -> OdometryResult:
        """See ``mavp.odometry.base.StereoOdometry.track``."""
        c = self.config
        left, right = np.asarray(left), np.asarray(right)
        if left.ndim != 3 or left.shape != right.shape or left.dtype != np.uint8:
            raise ValueError(f"left and right must be (H, W, 3) uint8 images of one size, got {left.shape} "
                             f"{left.dtype} and {right.shape}")
        if motion_prior is not None:
            motion_prior = np.asarray(motion_prior, float)
            if motion_prior.shape != (4, 4) or not np.isfinite(motion_prior).all():
                raise ValueError(f"motion_prior must be a finite (4, 4) transform (previous camera from this "
                                 f"camera), got shape {motion_prior.shape}")
        if self._t is not None and not t > self._t:
            raise ValueError(f"time {t} s does not follow the previous frame's {self._t} s")
        self._t = float(t)
        self.frames += 1
        gl = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
        gr = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
        if self._prev is None or self._kf_pose is None:  # first frame, or after a loss
            was_lost = self._lost
            if motion_prior is not None and self._prev is not None:
                self.odom_from_cam = self.odom_from_cam @ motion_prior  # the gap, dead-reckoned
            ok = self._keyframe(gl, gr, keep)
            self._prev = gl
            self._lost = not ok
            if not ok:
                self.lost_frames += 1
            return OdometryResult(t, self.odom_from_cam.copy(), not ok, ok and was_lost, ok, len(self._pts),
                                  len(self._pts) if ok else 0)
        pts, ok = self._track(self._prev, gl, self._pts)
        xyz, pts = self._kf_xyz[ok], pts[ok]
        if motion_prior is not None:
            gate = self._gate(pts, xyz, motion_prior)
            if gate.sum() >= c.min_inliers:
                self.gated_tracks += int(len(gate) - gate.sum())
                xyz, pts = xyz[gate], pts[gate]
        res = solve_pnp(pts + 0.5, xyz, self.K, c.ransac_threshold_px, c.min_inliers, 200, seed=c.seed)
        self._prev = gl
        pose = None if res is None else self._kf_pose @ invert(res.cam_from_world)
        if pose is not None and motion_prior is not None and self._vetoed(pose, motion_prior):
            self.vetoed_frames += 1
            pose = None
        if pose is None:
            self.lost_frames += 1
            self._lost = True
            self._kf_pose = None  # next frame: a fresh keyframe at the held (or dead-reckoned) pose
            if motion_prior is not None:  # dead reckoning on the prior across the gap
                self.odom_from_cam = self.odom_from_cam @ motion_prior
            return OdometryResult(t, self.odom_from_cam.copy(), True, False, False, len(pts), 0)
        self.odom_from_cam = pose
        inl = res.inliers
        self._pts, self._kf_xyz = pts[inl], xyz[inl]
        d_m, d_rad = pose_error(self._kf_pose, self.odom_from_cam)
        new_kf = (len(self._pts) < c.keyframe_min_tracks or d_m > c.keyframe_max_m
                  or np.degrees(d_rad) > c.keyframe_max_deg)
        made = self._keyframe(gl, gr, keep) if new_kf else False
        if new_kf and not made:
            # Keep tracking the old keyframe's survivors; try again next frame.
            pass
        return OdometryResult(t, self.odom_from_cam.copy(), False, False, made, len(pts), res.num_inliers)
