"""Stage 3: dynamic-region masks D (Sec. III-A).

The paper runs VGGT4D on each head camera's image sequence. That needs a GPU and hub weights,
so the CPU default here is a geometric test in the spirit of DynaSLAM: a pixel is dynamic when
its observed motion to a nearby frame disagrees with the motion that the static scene would
show under the camera's own motion.

For a reference image I_t of one head camera and a neighbour frame I_n (t +- gap):
  1. depth of I_t from the stereo pair at t (OpenCV SGBM);
  2. dense optical flow I_t -> I_n and back (OpenCV DIS); pixels whose forward-backward
     check fails (occlusions, untextured areas) give no evidence;
  3. the camera's motion cam_n_from_cam_t: by default the stereo VO's (``mavp.odometry``, run
     over the whole demonstration with the base odometry as its motion prior) wherever it
     tracked from one frame to the other without a loss. It keys on many frames, not two, so
     a belt that fills the view does not pull it (conveyor_picking: dynamic-mask recall 0.67 ->
     0.74, precision 0.45 -> 0.53, as good as the true motion gives). Elsewhere, or with
     ``ego_motion="images"``: PnP + RANSAC on KLT tracks of corners with
     stereo depth (moving objects are RANSAC outliers). A large moving surface (a conveyor
     belt) can outvote the static scene, so a second rigid motion is sought among the
     outliers and, when both are well supported, odometry + FK pick the one closer to the
     robot's own motion. A motion that odometry rules out (an object carried in front of
     the camera stands still in the image and outvotes a motion-blurred background) gives
     way to one that odometry allows, or to odometry's own; when the camera turns too fast
     to track, the nearest frame (t +- 1) is used instead;
  4. the flow residual: observed flow minus the flow that depth and motion predict; where
     there is no depth, the distance of the flow's end point from its epipolar line.
Pixels whose residual exceeds ``residual_px`` for either neighbour are dynamic; small blobs
are dropped and the mask is dilated. Query-time localisation needs the answer at its keypoints
only: ``StereoFlowMasker.moving_points`` makes the same test there, with Lucas-Kanade tracks of
the points for the flow and for the stereo depth. VGGT4D is available behind the same interface
(``Vggt4dMasker``) and is probed at run time; nothing is ever downloaded.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from mavp.data import features as F
from mavp.geometry import invert, skew, transform_from_pose2d
from mavp.mapping.config import EGO_MOTIONS  # how the camera's own motion is found (build_dynamic_masks)
from mavp.mapping.layout import MapLayout, read_mask, write_mask
from mavp.mapping.progress import progress
from mavp.odometry.episode import track_episode
from mavp.robot.kinematics import RobotModel

# Part of the dynamic-mask stage's settings, so that a map folder built by an earlier method
# rebuilds its masks. 2: odometry overrules an ego-motion it rules out (a carried object);
# 3: the camera's motion from the stereo VO where it tracked (ego_motion "stereo-vo").
VERSION = 3


class DynamicMaskUnavailable(RuntimeError):
    """The chosen dynamic-mask method cannot run here (package, weights or GPU missing)."""


@dataclass(frozen=True)
class FrameView:
    """One head-camera frame: image (H, W, 3) uint8 RGB, robot (H, W) bool (the projected
    robot model, A) and, when known, odom_from_cam (4, 4): odometry and FK, which only decide
    between rigid motions that the images support equally well (see ``_ego_motion``).
    vo_from_cam (4, 4) and vo_segment: the stereo VO's pose of this camera and the unbroken
    stretch of tracking it lies in; between two frames of one stretch the VO's motion is the
    camera's motion (no per-pair estimate)."""

    image: np.ndarray
    robot: np.ndarray
    odom_from_cam: np.ndarray | None = None
    vo_from_cam: np.ndarray | None = None
    vo_segment: int | None = None


@dataclass(frozen=True)
class StereoContext:
    """The reference frame's stereo partner: image (H, W, 3) uint8 and partner_from_cam (4, 4)."""

    image: np.ndarray
    partner_from_cam: np.ndarray


class DynamicMasker(Protocol):
    name: str

    def mask(self, ref: FrameView, stereo: StereoContext, neighbours: list[list[FrameView]],
             K: np.ndarray) -> np.ndarray:
        """(H, W) bool, True where the scene at the reference frame is dynamic. neighbours:
        per side (before, after), candidate frames in order of preference. K: (3, 3)
        intrinsics in OpenCV's pixel convention."""
        ...


@dataclass(frozen=True)
class StereoFlowSettings:
    residual_px: float = 1.5
    dilate_px: int = 5
    min_blob_px: int = 40
    fb_check_px: float = 0.5
    num_disparities: int = 64
    pnp_reprojection_px: float = 1.0
    min_tracks: int = 30
    grow_px: int = 10
    depth_edge_rel: float = 0.03
    flow_finest_scale: int = 0  # DIS flow's finest pyramid level: 0 full resolution, 1 half resolution
    # moving_points: a moving point needs another within this distance, and an unreliable point
    # (its tracks fail the checks) this near a moving one is moving too: the mask's dilation
    # plus about the spacing of SIFT keypoints
    point_reach_px: int = 12
    # How far (``_motion_distance``) the image's motion may lie from odometry + FK's before
    # odometry overrules it: prior_tolerance_m plus prior_tolerance_rel of odometry's motion.
    # The simulated base odometry errs by up to ~20% of each step.
    prior_tolerance_m: float = 0.01
    prior_tolerance_rel: float = 0.3


@dataclass(frozen=True)
class _PixelGrid:
    """Per-pixel constants of an image under intrinsics K: uu, vv (H, W) float32 pixel
    coordinates; homogeneous (H, W, 3) float32 (u, v, 1); rays (H, W, 3) float64 K^-1 (u, v, 1)."""

    uu: np.ndarray
    vv: np.ndarray
    homogeneous: np.ndarray
    rays: np.ndarray
    Kinv: np.ndarray

    @classmethod
    def of(cls, K: np.ndarray, h: int, w: int) -> _PixelGrid:
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        homogeneous = np.stack([uu, vv, np.ones_like(uu)], -1)
        Kinv = np.linalg.inv(K)
        return cls(uu, vv, homogeneous, homogeneous @ Kinv.T, Kinv)


def _gray(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


class StereoFlowMasker:
    """The CPU method described in the module docstring."""

    name = "stereo-flow"

    def __init__(self, settings: StereoFlowSettings = StereoFlowSettings()):
        self.s = settings
        self._flow = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        self._flow.setFinestScale(settings.flow_finest_scale)  # 0: full resolution, fewer flow errors at 320 x 240
        block = 5
        self._sgbm = cv2.StereoSGBM_create(
            minDisparity=0, numDisparities=settings.num_disparities, blockSize=block,
            P1=8 * block * block, P2=32 * block * block, disp12MaxDiff=1, uniquenessRatio=10,
            speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
        self._grid_cache = None

    def __reduce__(self):  # the OpenCV matchers do not pickle: a worker process makes its own
        return (StereoFlowMasker, (self.s,))

    def depth(self, gray: np.ndarray, partner: np.ndarray, partner_from_cam: np.ndarray,
              K: np.ndarray) -> np.ndarray:
        """(H, W) float32 depth in metres (0 where unknown) of a rectified horizontal pair."""
        tx = float(partner_from_cam[0, 3])  # partner sits at x = -tx in this camera
        baseline = abs(tx)
        if tx < 0:  # partner to the right: this camera is the left one
            disp = self._sgbm.compute(gray, partner).astype(np.float32) / 16.0
        else:  # partner to the left: flip both so that this camera plays the left role
            disp = self._sgbm.compute(gray[:, ::-1].copy(), partner[:, ::-1].copy())
            disp = disp[:, ::-1].astype(np.float32) / 16.0
        depth = np.zeros_like(disp)
        ok = disp > 0.5
        depth[ok] = K[0, 0] * baseline / disp[ok]
        return depth

    def mask(self, ref: FrameView, stereo: StereoContext, neighbours: list[list[FrameView]],
             K: np.ndarray) -> np.ndarray:
        g0 = _gray(ref.image)
        h, w = g0.shape
        depth = self.depth(g0, _gray(stereo.image), stereo.partner_from_cam, K)
        grid = self._grid(K, h, w)
        dynamic = np.zeros((h, w), bool)
        for side in neighbours:
            found = self._side_motion(ref, side, g0, K, lambda: (grid.rays, depth))
            if found is None:
                continue  # no candidate's motion could be measured
            nb, g1, n_from_t = found
            dynamic |= self._residual_test(g0, g1, depth, grid, K, n_from_t, ref.robot, nb.robot)
        return self._clean(dynamic)

    def _side_motion(self, ref: FrameView, side, g0: np.ndarray, K: np.ndarray, dense
                     ) -> tuple[FrameView, np.ndarray, np.ndarray] | None:
        """(neighbour, its grey image, cam_n_from_cam_t) for the first candidate of one side
        (the farthest) whose motion from ``ref`` can be measured; nearer frames are the fallback
        when the camera turns too fast for tracking. None when none can. The VO's motion where
        both frames lie in one VO segment, else ``_ego_motion`` from the images; ``dense()``
        gives every pixel's (rays, depth) and is called only then. A side may be any iterable:
        a caller can build its candidates on demand."""
        for nb in side:
            g1 = _gray(nb.image)
            if ref.vo_segment is not None and ref.vo_segment == nb.vo_segment:
                return nb, g1, invert(nb.vo_from_cam) @ ref.vo_from_cam
            prior = None
            if ref.odom_from_cam is not None and nb.odom_from_cam is not None:
                prior = invert(nb.odom_from_cam) @ ref.odom_from_cam
            rays, depth = dense()
            n_from_t = self._ego_motion(g0, g1, rays, depth, (depth > 0) & ~ref.robot, K, prior)
            if n_from_t is not None:
                return nb, g1, n_from_t
        return None

    def _grid(self, K: np.ndarray, h: int, w: int) -> _PixelGrid:
        """The pixel coordinates and rays of an (h, w) image under K, kept for the next call."""
        key = (h, w, np.asarray(K, float).tobytes())
        if self._grid_cache is None or self._grid_cache[0] != key:
            self._grid_cache = (key, _PixelGrid.of(K, h, w))
        return self._grid_cache[1]

    def _residual_test(self, g0, g1, depth, grid: _PixelGrid, K, n_from_t, robot0, robot1):
        """(H, W) bool: the reliable pixels whose flow to g1 lies more than ``residual_px`` from
        the static scene's under the camera motion n_from_t. The residual is computed at the
        reliable pixels only (forward-backward consistent, inside, off the robot)."""
        h, w = g0.shape
        uu, vv = grid.uu, grid.vv
        fwd = self._flow.calc(g0, g1, None)
        bwd = self._flow.calc(g1, g0, None)
        u1, v1 = uu + fwd[..., 0], vv + fwd[..., 1]
        back = cv2.remap(bwd, u1, v1, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=(1e3, 1e3))
        fb_err = np.hypot(fwd[..., 0] + back[..., 0], fwd[..., 1] + back[..., 1])
        inside = (u1 >= 0) & (u1 <= w - 1) & (v1 >= 0) & (v1 <= h - 1)
        lands_on_robot = cv2.remap(robot1.astype(np.uint8), u1, v1, cv2.INTER_NEAREST,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=1) > 0
        reliable = inside & (fb_err < self.s.fb_check_px) & ~robot0 & ~lands_on_robot
        idx = np.flatnonzero(reliable)
        res = _static_residual(grid.homogeneous.reshape(-1, 3)[idx], grid.rays.reshape(-1, 3)[idx],
                               depth.ravel()[idx], u1.ravel()[idx], v1.ravel()[idx], K, grid.Kinv, n_from_t)
        out = np.zeros(h * w, bool)
        out[idx] = res > self.s.residual_px
        return out.reshape(h, w)

    def moving_points(self, ref: FrameView, stereo: StereoContext, neighbours, K: np.ndarray,
                      points: np.ndarray) -> np.ndarray:
        """(N,) bool: which of ``points`` (N, 2) float32 pixels of the reference frame (OpenCV's
        convention: the top-left pixel's centre is (0, 0)) lie on something that moves; the
        arguments otherwise as ``mask``. The same test as ``mask``, made at the points only:
        their depth from the stereo pair and their motion to the neighbour by pyramidal
        Lucas-Kanade tracks (forward and back, ``fb_check_px``) instead of SGBM and DIS; a
        point whose flow disagrees with the static scene's by more than ``residual_px`` is
        moving when another such point lies within ``point_reach_px`` (a lone one is a speck,
        as the mask's opening and blob filter drop), and so is an unreliable point (its tracks
        fail the checks) within ``point_reach_px`` of a moving one, where the mask's dense flow
        and dilation would cover it. The camera's motion as ``mask`` finds it (from images it needs the dense
        depth, computed then)."""
        pts = np.ascontiguousarray(points, np.float32).reshape(-1, 2)
        n = len(pts)
        if n == 0:
            return np.zeros(0, bool)
        g0, gp = _gray(ref.image), _gray(stereo.image)
        h, w = g0.shape
        hom = np.c_[pts, np.ones(n, np.float32)]
        Kinv = np.linalg.inv(K)
        rays = hom @ Kinv.T
        depth = self._point_depth(g0, gp, pts, stereo.partner_from_cam, K)
        r0, c0 = _pixel_index(pts, h, w)
        robot0 = ref.robot[r0, c0]
        made: list = []  # (rays, depth) of every pixel, made for the first ego-motion from the images

        def dense():
            if not made:
                made.append((self._grid(K, h, w).rays, self.depth(g0, gp, stereo.partner_from_cam, K)))
            return made[0]

        moving = np.zeros(n, bool)
        unreliable = np.ones(n, bool)
        for side in neighbours:
            found = self._side_motion(ref, side, g0, K, dense)
            if found is None:
                continue  # no candidate's motion could be measured
            nb, g1, n_from_t = found
            p1, ok = _track(g0, g1, pts, self.s.fb_check_px)
            inside = ok & (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
            r1, c1 = _pixel_index(p1, h, w)
            reliable = inside & ~robot0 & ~nb.robot[r1, c1]
            idx = np.flatnonzero(reliable)
            res = _static_residual(hom[idx], rays[idx], depth[idx], p1[idx, 0], p1[idx, 1], K, Kinv, n_from_t)
            moving[idx[res > self.s.residual_px]] = True
            unreliable &= ~reliable
        if self.s.point_reach_px > 0 and moving.any():
            # A lone moving point is a speck (the mask's opening and blob filter drop those):
            # it needs another within point_reach_px. Unreliable points that near one follow it.
            idx = np.flatnonzero(moving)
            d2 = ((pts[idx, None, :] - pts[None, idx, :]) ** 2).sum(-1)
            moving[idx[(d2 <= self.s.point_reach_px ** 2).sum(1) < 2]] = False
            if moving.any() and unreliable.any():
                near = _within(pts[unreliable], pts[moving], self.s.point_reach_px)
                moving[np.flatnonzero(unreliable)[near]] = True
        return moving

    def _point_depth(self, gray, partner, pts, partner_from_cam, K) -> np.ndarray:
        """(N,) depth in metres (0 where unknown) of pixels pts of a rectified horizontal pair:
        each tracked into the partner image and back (``fb_check_px``); a track that leaves
        the image or its row (by more than 1 px), or whose disparity falls outside
        (0.5, num_disparities) px on the partner's side, gives none."""
        tx = float(partner_from_cam[0, 3])  # partner sits at x = -tx in this camera
        q, ok = _track(gray, partner, pts, self.s.fb_check_px, levels=4)  # disparities up to num_disparities
        disp = (pts[:, 0] - q[:, 0]) * (1.0 if tx < 0 else -1.0)
        w = gray.shape[1]
        ok &= (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (np.abs(q[:, 1] - pts[:, 1]) <= 1.0)
        ok &= (disp > 0.5) & (disp < self.s.num_disparities)
        depth = np.zeros(len(pts), np.float32)
        depth[ok] = K[0, 0] * abs(tx) / disp[ok]
        return depth

    def _ego_motion(self, g0, g1, rays, depth, usable, K, prior: np.ndarray | None = None
                    ) -> np.ndarray | None:
        """cam_n_from_cam_t (4, 4) by PnP + RANSAC on KLT tracks of corners with stereo depth,
        or None when too few tracks agree (the camera moved too fast). With a ``prior``
        (odometry + FK), two more candidates compete: the motion of the first one's outliers,
        and the prior refined on the tracks it explains; one that has at least 30 % of the
        first one's support and fits its tracks twice as well as the first motion does is
        accepted, and the accepted motion nearest the prior wins. When the first motion lies
        farther from the prior than odometry can err (``prior_tolerance_m`` +
        ``prior_tolerance_rel`` of the prior's motion), the best-supported candidate within
        that distance wins, or the prior itself when there is none."""
        pts = cv2.goodFeaturesToTrack(g0, 1000, 0.005, 4, mask=usable.astype(np.uint8))
        if pts is None or len(pts) < self.s.min_tracks:
            return None
        lk = dict(winSize=(21, 21), maxLevel=4)
        p1, ok1, _ = cv2.calcOpticalFlowPyrLK(g0, g1, pts, None, **lk)
        p0b, ok2, _ = cv2.calcOpticalFlowPyrLK(g1, g0, p1, None, **lk)
        good = (ok1[:, 0] == 1) & (ok2[:, 0] == 1) & (np.linalg.norm(p0b - pts, axis=2)[:, 0]
                                                      < 0.5)
        p0, p1 = pts[good, 0], p1[good, 0]
        r, c = np.round(p0[:, 1]).astype(int), np.round(p0[:, 0]).astype(int)
        obj = (rays[r, c] * depth[r, c, None]).astype(float)
        img = p1.astype(float)
        first = self._pnp(obj, img, K)
        if first is None:
            return None
        T1, inliers = first
        if prior is None:
            return T1
        candidates = [first]
        rest = np.setdiff1d(np.arange(len(obj)), inliers)
        second = self._pnp(obj[rest], img[rest], K)
        if second is not None:
            candidates.append((second[0], rest[second[1]]))
        # The motion odometry reports, refined on the tracks it explains (within 2 px).
        near = np.where(_reprojection_px(prior, obj, img, K) < 2.0)[0]
        refined = self._refine(obj, img, K, prior, near)
        if refined is not None:
            candidates.append(refined)
        # A first motion that odometry rules out (an object carried in front of the camera
        # holds still in the image while the motion-blurred background streams past, and its
        # tracks outvote the background's few): the best-supported candidate that odometry
        # allows replaces it, or, when too few tracks back any, odometry's motion itself.
        tol = self.s.prior_tolerance_m + self.s.prior_tolerance_rel * _motion_distance(prior, np.eye(4))
        if _motion_distance(T1, prior) > tol:
            allowed = [c for c in candidates[1:] if _motion_distance(c[0], prior) <= tol]
            return max(allowed, key=lambda c: len(c[1]))[0] if allowed else prior
        # An alternative counts only if it is well supported and fits its own tracks much
        # better than the first motion does (the first was a compromise between two rigid
        # motions, e.g. static background and a belt moving almost like the camera).
        accepted = [first]
        for T, idx in candidates[1:]:
            if len(idx) < 0.3 * len(inliers):
                continue
            own = np.median(_reprojection_px(T, obj[idx], img[idx], K))
            theirs = np.median(_reprojection_px(T1, obj[idx], img[idx], K))
            if own < 0.5 * theirs:
                accepted.append((T, idx))
        return min(accepted, key=lambda c: _motion_distance(c[0], prior))[0]

    def _refine(self, obj, img, K, T0, idx) -> tuple[np.ndarray, np.ndarray] | None:
        """LM refinement of T0 on tracks idx; the result and its inliers."""
        if len(idx) < self.s.min_tracks:
            return None
        rvec, _ = cv2.Rodrigues(T0[:3, :3])
        tvec = T0[:3, 3].reshape(3, 1).astype(float)
        rvec, tvec = cv2.solvePnPRefineLM(obj[idx], img[idx], K, None, rvec, tvec)
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec[:, 0]
        inl = np.where(_reprojection_px(T, obj, img, K) < self.s.pnp_reprojection_px)[0]
        return (T, inl) if len(inl) >= self.s.min_tracks else None

    def _pnp(self, obj: np.ndarray, img: np.ndarray, K) -> tuple[np.ndarray, np.ndarray] | None:
        if len(obj) < self.s.min_tracks:
            return None
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj, img, K, None, iterationsCount=300, reprojectionError=self.s.pnp_reprojection_px,
            confidence=0.999, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or inliers is None or len(inliers) < self.s.min_tracks:
            return None
        idx = inliers[:, 0]
        rvec, tvec = cv2.solvePnPRefineLM(obj[idx], img[idx], K, None, rvec, tvec)
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec[:, 0]
        return T, idx

    def _clean(self, dynamic: np.ndarray) -> np.ndarray:
        """Drop specks (opening, blobs under ``min_blob_px``), then dilate."""
        m = dynamic.astype(np.uint8)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        small = np.where(stats[:, cv2.CC_STAT_AREA] < self.s.min_blob_px)[0]
        m[np.isin(labels, small) & (labels > 0)] = 0
        if self.s.dilate_px > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.s.dilate_px + 1,) * 2)
            m = cv2.dilate(m, k)
        return m.astype(bool)


def _static_residual(hom, rays, depth, u1, v1, K, Kinv, n_from_t) -> np.ndarray:
    """(N,) pixels between where N points of frame t moved to in frame n (u1, v1) and where the
    static scene would have moved them under n_from_t. hom: (N, 3) float32 (u, v, 1) in frame
    t; rays: (N, 3) K^-1 hom; depth: (N,) metres, 0 unknown. With depth: the distance from the
    reprojected point; without (or behind the camera): from its epipolar line."""
    R, t = n_from_t[:3, :3], n_from_t[:3, 3]
    res = np.full(len(hom), np.nan)
    known = np.flatnonzero(depth > 0)
    Xn = (rays[known] * depth[known, None]) @ R.T + t
    z = Xn[:, 2]
    ok = z > 1e-3
    Xn, z, known = Xn[ok], z[ok], known[ok]
    pu = K[0, 0] * Xn[:, 0] / z + K[0, 2]
    pv = K[1, 1] * Xn[:, 1] / z + K[1, 2]
    res[known] = np.hypot(u1[known] - pu, v1[known] - pv)
    epi = np.flatnonzero(~np.isfinite(res))
    Fm = Kinv.T @ skew(t) @ R @ Kinv
    lines = hom[epi] @ Fm.T
    p1 = np.stack([u1[epi], v1[epi], np.ones(len(epi), u1.dtype)], -1)
    res[epi] = np.abs(np.sum(lines * p1, -1)) / np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-9)
    return res


_LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03)


def _track(g0: np.ndarray, g1: np.ndarray, pts: np.ndarray, fb_px: float, levels: int = 3
           ) -> tuple[np.ndarray, np.ndarray]:
    """Pyramidal Lucas-Kanade tracks (9 x 9 windows, ``levels`` pyramid levels above the image)
    of pts (N, 2) float32 from g0 into g1: (end points (N, 2), ok (N,) bool: tracked both ways
    and back within fb_px of the start)."""
    lk = dict(winSize=(9, 9), maxLevel=levels, criteria=_LK_CRITERIA)
    p1, s1, _ = cv2.calcOpticalFlowPyrLK(g0, g1, pts.reshape(-1, 1, 2), None, **lk)
    p0, s0, _ = cv2.calcOpticalFlowPyrLK(g1, g0, p1, None, **lk)
    p1, p0 = p1.reshape(-1, 2), p0.reshape(-1, 2)
    ok = (s1.ravel() == 1) & (s0.ravel() == 1) & (np.linalg.norm(p0 - pts, axis=1) < fb_px)
    return p1, ok


def _pixel_index(pts: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the pixels holding pts (N, 2) (OpenCV coordinates), clipped to the image."""
    return (np.clip(np.round(pts[:, 1]), 0, h - 1).astype(int), np.clip(np.round(pts[:, 0]), 0, w - 1).astype(int))


def _within(a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """(len(a),) bool: whether each point of a (N, 2) lies within radius of a point of b (M, 2)."""
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    return (d2 <= radius * radius).any(1)


def _reprojection_px(n_from_t: np.ndarray, obj: np.ndarray, img: np.ndarray, K) -> np.ndarray:
    """Pixel distance of points obj (N, 3) in frame t, moved by n_from_t and projected, from
    their tracked positions img (N, 2) in frame n."""
    Xn = obj @ n_from_t[:3, :3].T + n_from_t[:3, 3]
    z = np.maximum(Xn[:, 2], 1e-6)
    uv = np.stack([K[0, 0] * Xn[:, 0] / z + K[0, 2], K[1, 1] * Xn[:, 1] / z + K[1, 2]], 1)
    return np.where(Xn[:, 2] > 1e-3, np.linalg.norm(uv - img, axis=1), np.inf)


def _motion_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Distance of two rigid motions: metres of translation plus 0.2 m per radian of turn
    (about the scene's depth)."""
    R = a[:3, :3].T @ b[:3, :3]
    angle = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3]) + 0.2 * angle)


class NoDynamicMasker:
    """D = 0 everywhere (``dynamic_masks="none"``)."""

    name = "none"

    def mask(self, ref, stereo, neighbours, K):
        return np.zeros(ref.image.shape[:2], bool)


class Vggt4dMasker:
    """Adapter for VGGT4D (the paper's method). VGGT4D has no package on PyPI and needs a GPU
    and model weights, so the adapter runs a user-supplied entry point
    ``"package.module:function"`` that maps an image sequence (N, H, W, 3) uint8 of one head
    camera to dynamic masks (N, H, W) bool. It is probed when the stage starts."""

    name = "vggt4d"

    def __init__(self, entry: str | None):
        if not entry:
            raise DynamicMaskUnavailable(
                "dynamic_masks='vggt4d' needs a VGGT4D installation (GPU, model weights) and an "
                "entry point 'package.module:function' mapping (N, H, W, 3) uint8 images of one "
                "head camera to (N, H, W) bool masks; set MapConfig.vggt4d_entry, or use "
                "dynamic_masks='stereo-flow' (CPU). Nothing is downloaded.")
        module, _, func = entry.partition(":")
        try:
            self._fn = getattr(importlib.import_module(module), func)
        except (ImportError, AttributeError) as e:
            raise DynamicMaskUnavailable(f"VGGT4D entry point {entry!r} is not importable ({e});"
                                         " install VGGT4D and its weights, or use "
                                         "dynamic_masks='stereo-flow'") from None

    def sequence_masks(self, images: np.ndarray) -> np.ndarray:
        masks = np.asarray(self._fn(images), bool)
        if masks.shape != images.shape[:3]:
            raise ValueError(f"VGGT4D entry point returned masks of shape {masks.shape}, "
                             f"expected {images.shape[:3]}")
        return masks


def make_masker(method: str, residual_px: float = 1.5, dilate_px: int = 5,
                vggt4d_entry: str | None = None):
    if method == "stereo-flow":
        return StereoFlowMasker(StereoFlowSettings(residual_px=residual_px, dilate_px=dilate_px))
    if method == "none":
        return NoDynamicMasker()
    if method == "vggt4d":
        return Vggt4dMasker(vggt4d_entry)
    raise ValueError(f"unknown dynamic-mask method {method!r}")


def build_dynamic_masks(dataset, layout: MapLayout, model: RobotModel, masker, gap_frames: int,
                        show_progress: bool = True, ego_motion: str = "stereo-vo", workers: int = 1) -> Path:
    """Write masks/dynamic/<image name>.png (255 = dynamic) for every reference image, one
    head-camera sequence at a time. Needs the arm masks (stage 2) for the reference frames.
    ``ego_motion`` (stereo-flow only): "stereo-vo" takes the camera's motion between a frame and
    its neighbours from the stereo VO run over the episode (base odometry as its motion prior),
    where the VO tracked without a loss between them, and estimates it from the two images
    elsewhere; "images" always estimates it from the two images. ``workers`` > 1: that many
    processes, one demonstration each at a time (the masks are the same; VGGT4D runs in this
    process)."""
    if ego_motion not in EGO_MOTIONS:
        raise ValueError(f"ego_motion must be one of {EGO_MOTIONS}, got {ego_motion!r}")
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")

    refs = layout.read_references()
    by_seq: dict[tuple[int, str], list[dict]] = {}
    for r in refs["images"]:
        by_seq.setdefault((r["episode"], r["role"]), []).append(r)
    by_episode: dict[int, list[tuple[str, list[dict], list[dict]]]] = {}
    for (ep, role), seq in sorted(by_seq.items()):
        todo = [r for r in seq if not layout.dynamic_mask_path(r["name"]).exists()]
        if todo:
            by_episode.setdefault(ep, []).append((role, seq, todo))
    job = _EpisodeMasks(dataset, layout, model, masker, gap_frames, ego_motion,
                        np.asarray(refs["right_from_left"]),
                        {role: c["name"] for role, c in refs["cameras"].items()})
    items = sorted(by_episode.items())
    workers = 1 if isinstance(masker, Vggt4dMasker) else min(workers, len(items))
    bar = dict(desc="dynamic masks", unit="demo", enabled=show_progress, total=len(items))
    if workers <= 1:
        for item in progress(items, **bar):
            job(item)
    else:
        from mavp.parallel import worker_pool

        with worker_pool(workers, _init_worker, (job,)) as pool:
            for _ in progress(pool.imap_unordered(_run_worker, items), **bar):
                pass
    return layout.dynamic_mask_dir


class _EpisodeMasks:
    """The masks of one demonstration's head sequences (picklable, for worker processes)."""

    def __init__(self, dataset, layout, model, masker, gap_frames, ego_motion, right_from_left, names):
        self.dataset, self.layout, self.model, self.masker = dataset, layout, model, masker
        self.gap_frames, self.ego_motion, self.names = gap_frames, ego_motion, names
        self.right_from_left = right_from_left
        self._projector = None

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "_projector"} | {"_projector": None}

    def __call__(self, item) -> None:
        from mavp.robot.projection import ArmMaskProjector

        ep, sequences = item
        if self._projector is None:
            self._projector = ArmMaskProjector(self.model)
        partner_from_cam = {"left": self.right_from_left, "right": invert(self.right_from_left)}
        track = None
        for role, seq, todo in sequences:
            if isinstance(self.masker, Vggt4dMasker):
                images = np.stack([_read_rgb(self.layout, r["name"]) for r in seq])
                for r, m in zip(seq, self.masker.sequence_masks(images), strict=True):
                    write_mask(self.layout.dynamic_mask_path(r["name"]), m)
                continue
            vo = None
            if self.ego_motion == "stereo-vo":
                if track is None:  # the left and right sequences share the episode's track
                    track = track_episode(self.dataset, ep)
                # the VO tracks the left camera; the right one hangs on the rig beside it
                vo = (track.odom_from_cam if role == "left" else track.odom_from_cam @ invert(self.right_from_left),
                      track.segments())
            _mask_sequence(self.dataset, self.layout, self._projector, self.masker, todo,
                           self.model.camera(self.names[role]), self.gap_frames, partner_from_cam[role], vo)


_WORKER_JOB: _EpisodeMasks | None = None


def _init_worker(job: _EpisodeMasks) -> None:
    global _WORKER_JOB
    cv2.setNumThreads(1)  # one process per core
    _WORKER_JOB = job


def _run_worker(item) -> int:
    _WORKER_JOB(item)
    return item[0]


def _mask_sequence(dataset, layout: MapLayout, projector, masker, todo: list[dict], cam,
                   gap_frames: int, partner_from_cam: np.ndarray,
                   vo: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    ep, role = todo[0]["episode"], todo[0]["role"]
    partner_role = "right" if role == "left" else "left"
    K = cam.K(opencv=True)
    episode = dataset.episode(ep)
    T = episode.length
    state = episode.frames[F.STATE]
    odom = episode.frames[F.ODOM_POSE]

    def odom_from_cam(frame: int) -> np.ndarray:
        return (transform_from_pose2d(odom[frame].astype(float))
                @ projector.model.base_from_cam(state[frame], cam.name))

    gaps = sorted({gap_frames, 1}, reverse=True)  # the nearest frame is the fallback
    wanted = sorted({int(np.clip(r["frame"] + sign * g, 0, T - 1)) for r in todo
                     for g in gaps for sign in (-1, 1)} | {r["frame"] for r in todo})
    decoded = dict(zip(wanted, dataset.images(ep, cam.name, frames=np.array(wanted)),
                       strict=True))
    def view(frame: int, robot: np.ndarray) -> FrameView:
        if vo is None:
            return FrameView(decoded[frame], robot, odom_from_cam(frame))
        return FrameView(decoded[frame], robot, odom_from_cam(frame), vo[0][frame], int(vo[1][frame]))

    for r in todo:
        t = r["frame"]
        ref = view(t, read_mask(layout.arm_mask_path(r["name"])))
        sides = []
        for sign in (-1, 1):
            cands = [int(np.clip(t + sign * g, 0, T - 1)) for g in gaps]
            cands = [c for i, c in enumerate(cands) if c != t and c not in cands[:i]]
            if cands:
                sides.append([view(c, projector.project(state[c], cam, 2)) for c in cands])
        partner = _read_rgb(layout, r["name"].replace(f"{role}/", f"{partner_role}/", 1))
        stereo = StereoContext(partner, partner_from_cam)
        write_mask(layout.dynamic_mask_path(r["name"]), masker.mask(ref, stereo, sides, K))


def _read_rgb(layout: MapLayout, name: str) -> np.ndarray:
    from mavp.mapping.layout import read_image

    return read_image(layout.image_path(name))
