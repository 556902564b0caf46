"""Query localisation in a shared map (Sec. III-B): where is the head camera in the map frame?

For each image of the live stereo pair, independently: mask the robot out (the same
projection of the robot model as mapping, from the joint state), extract features with the
map's extractor, retrieve the most similar reference images (the map's bag of words), match
against their features that carry a map landmark, and solve PnP + RANSAC on the 2D-3D
correspondences. A view is accepted when inlier count, inlier fraction and reprojection error
pass the gates; the pair is accepted when both views are and they agree (the right camera's
pose carried to the left camera through the calibrated rig). A wrong scene, a blurred image
or the arm in front of the cameras fails one of these gates, and the result says which.

    loc = Localiser("MAP", LocaliserConfig(), robot=RobotModel.from_dataset(ds))
    res = loc.localise(left_rgb, right_rgb, state)   # LocalisationResult
    if res.accepted: res.map_from_cam                # (4, 4) head (left) camera in the map

Moving things (a conveyor belt and its load) are not in a static map, but their features
still match landmarks of the map that lay on them while it was built and outvote the static
scene. With ``LocaliserConfig(moving_masks="stereo-flow")`` each view also masks what moves
between earlier frames of the same camera and the query (the mapping's dynamic-mask method,
on past frames only):

    res = loc.localise(left, right, state, odom_pose, earlier=[EarlierFrame(l3, r3, s3, o3), ...])
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import mavp.mapping  # noqa: F401  (imports cv2 before pycolmap)
from mavp.geometry import interpolate_transform, invert, pose_error, transform_from_pose2d
from mavp.geometry.pnp import PnPResult, solve_pnp
from mavp.localisation.config import LocaliserConfig
from mavp.mapping.features import Features, make_extractor
from mavp.mapping.mapfile import Map, MapError, load_map
from mavp.mapping.matching import make_matcher

ROLES = ("left", "right")


@dataclass(frozen=True)
class ViewResult:
    """One image's localisation. map_from_cam: (4, 4) pose of this view's camera in the map
    frame (None when PnP failed); position_covariance_m2: (3, 3) of the camera centre, map
    frame, from the PnP residuals (None when not formed)."""

    role: str
    accepted: bool
    reason: str | None
    map_from_cam: np.ndarray | None
    keypoints: int
    correspondences: int
    inliers: int
    inlier_ratio: float
    reprojection_error_px: float | None
    candidates: list[str]
    position_covariance_m2: np.ndarray | None = None

    @classmethod
    def failed(cls, role: str, reason: str, keypoints: int, correspondences: int = 0,
               candidates: list[str] | None = None) -> ViewResult:
        """A view that gave no pose: ``reason`` says why."""
        return cls(role=role, accepted=False, reason=reason, map_from_cam=None, keypoints=keypoints,
                   correspondences=correspondences, inliers=0, inlier_ratio=0.0, reprojection_error_px=None,
                   candidates=list(candidates or []))


@dataclass(frozen=True)
class LocalisationResult:
    """A stereo query's outcome. map_from_cam: (4, 4) pose of the head (left) camera in the map
    frame when ``accepted`` (else the best single-view pose or None); consistency_m /
    consistency_deg: how far the left pose and the right pose carried to the left camera
    disagree (None unless both views gave a pose); position_sigma_m: rms of the camera
    centre's standard deviations, from the two views' fused covariance (one view's when only
    one is used; None when unknown); timings_ms: per stage."""

    accepted: bool
    reason: str | None
    map_from_cam: np.ndarray | None
    left: ViewResult
    right: ViewResult | None
    consistency_m: float | None
    consistency_deg: float | None
    position_sigma_m: float | None
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def consistent(self) -> bool:
        return self.left.accepted and self.right is not None and self.right.accepted and self.reason is None


@dataclass(frozen=True)
class EarlierFrame:
    """A head stereo pair from shortly before a query, for ``LocaliserConfig.moving_masks``.
    left, right: (H, W, 3) uint8 RGB (right may be None: the right view then has no moving
    mask); state: the joint state (18,) then; odom_pose: the base's (x, y, yaw) in the
    odometry frame then, or None (the ego-motion then comes from the images alone).
    vo_from_cam: the left head camera's (4, 4) pose in the caller's visual odometry then, or
    None. When the query has one too (``Localiser.localise``'s ``vo_from_cam``; the caller
    gives them only where the VO tracked without a loss from this frame to the query), the
    camera's motion between them is the VO's instead of one estimated from the two images, as
    in map building's dynamic masks (a belt that fills much of the view pulls that estimate)."""

    left: np.ndarray
    right: np.ndarray | None
    state: np.ndarray
    odom_pose: np.ndarray | None = None
    vo_from_cam: np.ndarray | None = None


@dataclass(frozen=True)
class _Reference:
    """A registered reference image's features that see a landmark. descriptors (N, D),
    xyz (N, 3) metres in the map frame."""

    name: str
    features: Features
    xyz: np.ndarray


def _camera_centre_covariance(cam_from_map: np.ndarray, cov6: np.ndarray | None) -> np.ndarray | None:
    """Propagate the (rvec, tvec) covariance of cam_from_map to the camera centre
    c = -R^T t (numerical Jacobian, 6 evaluations)."""
    if cov6 is None or not np.isfinite(cov6).all():
        return None
    import cv2

    r0 = cv2.Rodrigues(cam_from_map[:3, :3])[0].ravel()
    t0 = cam_from_map[:3, 3]

    def centre(x):
        R = cv2.Rodrigues(x[:3])[0]
        return -R.T @ x[3:]

    x0 = np.r_[r0, t0]
    c0 = centre(x0)
    J = np.zeros((3, 6))
    for k in range(6):
        dx = np.zeros(6)
        dx[k] = 1e-6
        J[:, k] = (centre(x0 + dx) - c0) / 1e-6
    return J @ cov6 @ J.T


def _fuse_covariances(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    """(a^-1 + b^-1)^-1 of two (3, 3) covariances of independent estimates (None when either
    is missing or singular)."""
    if a is None or b is None:
        return None
    try:
        return np.linalg.inv(np.linalg.inv(a) + np.linalg.inv(b))
    except np.linalg.LinAlgError:
        return None


def _recall(cache: OrderedDict, key):
    """The value kept under ``key`` (now the most recent), or None."""
    value = cache.get(key)
    if value is not None:
        cache.move_to_end(key)
    return value


def _remember(cache: OrderedDict, key, value, size: int) -> None:
    cache[key] = value
    while len(cache) > size:
        cache.popitem(last=False)


class Localiser:
    """Localises head stereo pairs in one map folder.

    ``map_``: a map folder or a loaded ``Map``; ``robot``: the robot model
    (``mavp.robot.kinematics.RobotModel``) that masks the robot out of the query images, or
    None (then ``localise`` takes no joint state and masks nothing)."""

    def __init__(self, map_: str | Path | Map, config: LocaliserConfig | None = None, robot=None):
        self.map = map_ if isinstance(map_, Map) else load_map(map_)
        self.config = config or LocaliserConfig()
        c, build = self.config, self.map.meta.get("build_config", {})
        # "stereo-flow" | "off": the config's moving_masks with "auto" decided for this map
        self.moving_masks_mode = c.moving_masks
        if c.moving_masks == "auto":
            on = robot is not None and self.moving_landmark_fraction > c.moving_auto_fraction
            self.moving_masks_mode = "stereo-flow" if on else "off"
        if not self.map.complete:
            # Still usable (the evaluation reports deployability), but say so.
            self.map_complete = False
        else:
            self.map_complete = True
        refs = self.map.references
        self.cameras = refs["cameras"]
        self.right_from_left = np.asarray(refs["right_from_left"], float)
        self.K = {role: np.array([[cam["params"][0], 0, cam["params"][2]], [0, cam["params"][1], cam["params"][3]],
                                  [0, 0, 1.0]]) for role, cam in self.cameras.items()}
        max_kp = c.max_keypoints or int(build.get("max_keypoints", 2048))
        self.extractor = make_extractor(self.map.meta["features"], max_kp, build.get("superpoint_weights"))
        self.matcher = make_matcher(self.map.meta["matcher"], c.ratio_threshold, build.get("lightglue_weights"))
        self.dilate_px = c.arm_mask_dilate_px if c.arm_mask_dilate_px is not None \
            else int(build.get("arm_mask_dilate_px", 3))
        self.robot = robot
        self._projector = None
        if robot is not None:
            from mavp.robot.projection import ArmMaskProjector

            self._projector = ArmMaskProjector(robot)
        self._robot_masks: OrderedDict = OrderedDict()
        self._fk: OrderedDict = OrderedDict()
        self._masker = None
        if self.moving_masks_mode != "off":
            if robot is None:
                raise ValueError("LocaliserConfig.moving_masks needs the robot model (robot=RobotModel...): the "
                                 "robot's own motion is told apart from the scene's with its kinematics")
            from mavp.mapping.dynamic_masks import StereoFlowMasker, StereoFlowSettings

            # For moving_test "pixels": half-resolution flow (DIS's finest level 1), which kept the
            # map's full-resolution acceptance at lower cost (docs/results/mapping_history.md).
            self._masker = StereoFlowMasker(StereoFlowSettings(residual_px=c.moving_residual_px,
                                                               flow_finest_scale=1))
        self._references, self._vectors, self._vocabulary = self._load_references()

    # --- map loading ---------------------------------------------------------------------

    def _load_references(self):
        rec = self.map.reconstruction
        feats = self.map.features()
        gd = self.map.global_descriptors()
        T = self.map.map_from_colmap
        xyz_of = {pid: p.xyz for pid, p in rec.points3D.items()}
        by_name: dict[str, _Reference] = {}
        for image in rec.images.values():
            if not image.has_pose or image.name not in feats:
                continue
            f = feats[image.name]
            pts = image.points2D
            if len(pts) != len(f):
                raise MapError(f"{self.map.layout.features_path}: {image.name} has {len(f)} features but the "
                               f"COLMAP model {len(pts)} keypoints; the map is inconsistent, rebuild it")
            idx, xyz = [], []
            for k, p in enumerate(pts):
                if p.has_point3D():
                    idx.append(k)
                    xyz.append(xyz_of[p.point3D_id])
            if len(idx) < 6:
                continue
            idx = np.asarray(idx)
            xyz = np.asarray(xyz) @ T[:3, :3].T + T[:3, 3]
            by_name[image.name] = _Reference(image.name, Features(f.keypoints[idx], f.descriptors[idx],
                                                                  f.scores[idx]), xyz)
        names = [n for n in gd.names if n in by_name]
        if not names:
            raise MapError(f"{self.map.path}: no registered reference image with landmarks; the map is empty")
        rows = [gd.names.index(n) for n in names]
        return [by_name[n] for n in names], gd.vectors[rows], gd.vocabulary

    def earlier_offsets(self) -> tuple[int, ...]:
        """How many frames before a query the ``earlier`` frames for the moving masks lie, in
        order of preference (``LocaliserConfig.earlier_offsets``); () when they are off here."""
        return () if self.moving_masks_mode == "off" else self.config.earlier_offsets()

    def earlier_frames(self, frame: int) -> list[int]:
        """The frame indices to pass as ``earlier`` with a query at ``frame`` of a recorded
        episode (``LocaliserConfig.earlier_frames``); [] when the moving masks are off here."""
        return [] if self.moving_masks_mode == "off" else self.config.earlier_frames(frame)

    @property
    def moving_landmark_fraction(self) -> float:
        """The fraction of the map's landmarks that its build removed as moving (0 for a map
        built before they were counted); ``LocaliserConfig.moving_masks="auto"`` reads it."""
        q = self.map.meta.get("quality") or {}
        removed, kept = int(q.get("moving_landmarks_removed") or 0), int(q.get("points") or 0)
        return removed / (removed + kept) if removed + kept else 0.0

    @property
    def num_references(self) -> int:
        return len(self._references)

    # --- one view ------------------------------------------------------------------------

    def _check_image(self, image, role: str) -> np.ndarray:
        cam = self.cameras[role]
        img = np.asarray(image)
        if img.shape != (cam["height"], cam["width"], 3) or img.dtype != np.uint8:
            raise ValueError(f"{role} image must be ({cam['height']}, {cam['width']}, 3) uint8 RGB like the map's "
                             f"{cam['name']!r} camera, got {img.shape} {img.dtype}")
        return img

    def robot_mask(self, state, role: str, dilate_px: int | None = None) -> np.ndarray | None:
        """(H, W) bool, read-only, True where the projected robot covers the pixel, dilated by
        ``dilate_px`` (None: the map's ``arm_mask_dilate_px``); None without a robot. A query's
        moving masks and features use the same state's mask, so the last few are kept."""
        if self._projector is None:
            return None
        d = self.dilate_px if dilate_px is None else dilate_px
        key = (np.asarray(state, float).tobytes(), role, d)
        mask = _recall(self._robot_masks, key)
        if mask is None:
            mask = self._projector.project(state, self.cameras[role]["name"], d, poses=self._link_poses(state))
            mask.flags.writeable = False
            _remember(self._robot_masks, key, mask, 16)
        return mask

    def _link_poses(self, state) -> dict[str, np.ndarray]:
        """The robot model's ``link_poses(state)`` (forward kinematics), the last few kept."""
        key = np.asarray(state, float).tobytes()
        poses = _recall(self._fk, key)
        if poses is None:
            poses = self.robot.link_poses(state)
            _remember(self._fk, key, poses, 8)
        return poses

    def _frame_view(self, img, role: str, state, odom_pose, dilate_px: int, vo_from_cam=None):
        """A ``dynamic_masks.FrameView`` of one camera's image at one time; vo_from_cam: the
        left camera's pose in the caller's VO (one unbroken stretch of tracking), or None."""
        from mavp.mapping.dynamic_masks import FrameView

        name = self.cameras[role]["name"]
        state = np.asarray(state, float)
        odom_from_cam = None
        if odom_pose is not None:
            odom = np.asarray(odom_pose, float)
            if odom.shape != (3,) or not np.isfinite(odom).all():
                raise ValueError(f"odom_pose must be a finite (x, y, yaw), got {odom_pose!r}")
            odom_from_cam = transform_from_pose2d(odom) @ self.robot.base_from_cam(state, name, self._link_poses(state))
        vo = None
        if vo_from_cam is not None:
            vo = np.asarray(vo_from_cam, float)
            if vo.shape != (4, 4) or not np.isfinite(vo).all():
                raise ValueError(f"vo_from_cam must be a finite (4, 4) transform, got shape {vo.shape}")
            if role == "right":  # the right camera hangs on the rig beside the left one
                vo = vo @ invert(self.right_from_left)
        return FrameView(self._check_image(img, role), self.robot_mask(state, role, dilate_px), odom_from_cam,
                         vo, None if vo is None else 0)

    def moving_masks(self, left, right, state, odom_pose=None, earlier=(), vo_from_cam=None) -> dict[str, np.ndarray]:
        """Per role, (H, W) bool: True where the scene moves between the ``earlier`` frames (in
        order of preference; see ``EarlierFrame``) and the query, as the map's dynamic masks
        find it (``StereoFlowMasker.mask``); {} when moving masks are off, nothing earlier is
        given, or there is no right image to take depth from. vo_from_cam: the left camera's
        pose in the caller's VO now (see ``EarlierFrame.vo_from_cam``)."""
        return {role: self._masker.mask(*args)
                for role, args in self._moving_inputs(left, right, state, odom_pose, earlier, vo_from_cam)}

    def moving_keypoints(self, left, right, state, features: dict[str, Features], odom_pose=None, earlier=(),
                         vo_from_cam=None, mode: str | None = None) -> dict[str, np.ndarray]:
        """Per role in ``features`` (the view's ``Features``), (N,) bool: which keypoints lie on
        something that moves (the arguments as ``moving_masks``). ``mode`` (None: the config's
        ``moving_test``): "keypoints", the masker's test at the keypoints only
        (``StereoFlowMasker.moving_points``); "pixels", ``moving_masks`` read at the keypoints."""
        mode = mode or self.config.moving_test
        if mode not in ("keypoints", "pixels"):
            raise ValueError(f"mode must be 'keypoints' or 'pixels', got {mode!r}")
        out = {}
        for role, args in self._moving_inputs(left, right, state, odom_pose, earlier, vo_from_cam):
            if role not in features:
                continue
            kp = features[role].keypoints
            if mode == "keypoints":
                out[role] = self._masker.moving_points(*args, kp - 0.5)  # COLMAP -> OpenCV pixel centres
            else:
                m = self._masker.mask(*args)
                px = np.floor(kp).astype(int)
                out[role] = m[np.clip(px[:, 1], 0, m.shape[0] - 1), np.clip(px[:, 0], 0, m.shape[1] - 1)]
        return out

    def _moving_inputs(self, left, right, state, odom_pose, earlier, vo_from_cam):
        """Per role, (role, (ref, stereo, [candidates], K)): the masker's inputs; none when the
        moving masks are off, nothing earlier is given, or there is no right image."""
        if self._masker is None or not earlier or right is None:
            return
        from mavp.mapping.dynamic_masks import StereoContext

        if state is None:
            raise ValueError("moving masks need the joint state at the query")
        images = {"left": left, "right": right}
        partner_from_cam = {"left": self.right_from_left, "right": invert(self.right_from_left)}
        if self.config.moving_ego_motion != "stereo-vo":
            vo_from_cam = None
        for role in ROLES:
            usable = [e for e in earlier if getattr(e, role) is not None]
            if not usable:
                continue
            for e in usable:
                self._check_image(getattr(e, role), role)
            # neighbours as mapping takes them: the robot mask dilated by 2 px; built when the
            # masker asks for them (it stops at the first whose motion to the query is known)
            side = (self._frame_view(getattr(e, role), role, e.state, e.odom_pose, 2,
                                     e.vo_from_cam if vo_from_cam is not None else None) for e in usable)
            partner = "right" if role == "left" else "left"
            stereo = StereoContext(self._check_image(images[partner], partner), partner_from_cam[role])
            ref = self._frame_view(images[role], role, state, odom_pose, self.dilate_px, vo_from_cam)
            K = self.robot.camera(self.cameras[role]["name"]).K(opencv=True)
            yield role, (ref, stereo, [side], K)

    def localise_view(self, image, role: str, state=None, timings: dict[str, float] | None = None,
                      moving: np.ndarray | None = None, gate_sigma: bool = True) -> ViewResult:
        """Localise one image (role "left" or "right"); see ``localise``. moving: (H, W) bool,
        pixels to leave out besides the robot (``moving_masks``); gate_sigma: apply
        ``max_position_sigma_cm`` to this view (``localise`` gates a stereo pair's fused sigma
        instead)."""
        timings = timings if timings is not None else {}
        f = self._view_features(image, role, state, timings, moving)
        return self._localise_features(f, role, timings, gate_sigma)

    def _view_features(self, image, role: str, state, timings: dict[str, float], moving=None) -> Features:
        """The view's features outside the robot (and ``moving``, (H, W) bool, when given)."""
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        img = self._check_image(image, role)
        t0 = time.perf_counter()
        keep = None
        if state is not None:
            arm = self.robot_mask(state, role)
            keep = None if arm is None else ~arm
        if moving is not None:
            keep = ~moving if keep is None else keep & ~moving
        f = self.extractor.extract(img, keep)
        timings["features"] = timings.get("features", 0.0) + (time.perf_counter() - t0) * 1e3
        return f

    def _localise_features(self, f: Features, role: str, timings: dict[str, float], gate_sigma: bool) -> ViewResult:
        """PnP of one view's features against the retrieved references, gated."""
        c = self.config
        t1 = time.perf_counter()
        if len(f) < c.min_inliers:
            timings["matching"] = timings.get("matching", 0.0)
            return ViewResult.failed(role, f"{role}: only {len(f)} keypoints", keypoints=len(f))
        sim = self._vectors @ self._vocabulary.histogram(f.descriptors)
        top = np.argsort(-sim)[: c.retrieval_top_k]
        size = (self.cameras[role]["width"], self.cameras[role]["height"])
        q_idx, xyz, names = [], [], []
        for r in top:
            ref = self._references[int(r)]
            names.append(ref.name)
            m = self.matcher.match(f, ref.features, size, size)
            if len(m):
                q_idx.append(m[:, 0])
                xyz.append(ref.xyz[m[:, 1]])
        t2 = time.perf_counter()
        timings["matching"] = timings.get("matching", 0.0) + (t2 - t1) * 1e3
        if not q_idx:
            return ViewResult.failed(role, f"{role}: no matches with the retrieved references", keypoints=len(f),
                                     candidates=names)
        q_idx = np.concatenate(q_idx)
        xyz = np.concatenate(xyz)
        # A query keypoint matched to the same landmark through several references counts once.
        key = np.c_[q_idx, np.round(xyz * 1e5)]
        _, uniq = np.unique(key, axis=0, return_index=True)
        q_idx, xyz = q_idx[uniq], xyz[uniq]
        res: PnPResult | None = solve_pnp(f.keypoints[q_idx], xyz, self.K[role], c.ransac_threshold_px,
                                          min(c.min_inliers, 6), c.ransac_iterations, seed=c.seed)
        timings["pnp"] = timings.get("pnp", 0.0) + (time.perf_counter() - t2) * 1e3
        n = len(q_idx)
        if res is None:
            return ViewResult.failed(role, f"{role}: PnP found no pose ({n} correspondences)", keypoints=len(f),
                                     correspondences=n, candidates=names)
        ratio = res.num_inliers / n
        reason = None
        if res.num_inliers < c.min_inliers:
            reason = f"{role}: {res.num_inliers} inliers < {c.min_inliers}"
        elif ratio < c.min_inlier_ratio:
            reason = f"{role}: inlier fraction {ratio:.2f} < {c.min_inlier_ratio}"
        elif res.reprojection_error_px > c.max_reprojection_error_px:
            reason = f"{role}: reprojection error {res.reprojection_error_px:.2f} px > {c.max_reprojection_error_px}"
        cov = _camera_centre_covariance(res.cam_from_world, res.covariance)
        if reason is None and gate_sigma:
            reason = self._sigma_reason(role, cov)
        return ViewResult(role=role, accepted=reason is None, reason=reason, map_from_cam=invert(res.cam_from_world),
                          keypoints=len(f), correspondences=n, inliers=res.num_inliers, inlier_ratio=float(ratio),
                          reprojection_error_px=res.reprojection_error_px, candidates=names,
                          position_covariance_m2=cov)

    def _sigma_reason(self, who: str, cov: np.ndarray | None, pair: bool = False) -> str | None:
        """Why ``cov`` (3, 3, m^2) fails the sigma gate, or None when it passes. pair: ``cov``
        fuses two views, and is held to the limit / sqrt(2), what two views each at the limit
        give: one good view may make up for a weaker one, two middling ones do not pass."""
        limit = self.config.max_position_sigma_cm
        if limit is None:
            return None
        limit = round(limit / np.sqrt(2.0), 4) if pair else limit
        sigma_cm = None if cov is None else float(np.sqrt(np.trace(cov) / 3.0)) * 100
        if sigma_cm is None or sigma_cm > limit:
            shown = "unknown" if sigma_cm is None else f"{sigma_cm:.3f}"
            return f"{who}: position sigma {shown} cm > {limit}"
        return None

    # --- the stereo pair -----------------------------------------------------------------

    def localise(self, left, right=None, state=None, odom_pose=None, earlier=(), vo_from_cam=None
                 ) -> LocalisationResult:
        """Localise a head stereo pair.

        left, right: (H, W, 3) uint8 RGB of the head cameras (right None: monocular, accepted
        only when ``require_stereo`` is False); state: the robot's (18,) joint state
        (``observation.state``) at the images' time, used to mask the robot out (needs the
        ``robot`` model), or None. With ``moving_masks`` on: ``earlier``, ``EarlierFrame``s of
        the same cameras shortly before (``earlier_offsets()`` frames back, in
        that order), and ``odom_pose``, the base's odometry (x, y, yaw) now (or None); without
        earlier frames (the first query of a run) only the robot is masked; ``vo_from_cam``:
        the left camera's pose in the caller's visual odometry now, for the earlier frames that
        carry one too (``EarlierFrame.vo_from_cam``), whose motion to the query is then the
        VO's. Returns a
        ``LocalisationResult`` whose ``map_from_cam`` is the head (left) camera's pose in the map
        frame."""
        c = self.config
        if state is not None:
            s = np.asarray(state, float)
            if not np.isfinite(s).all():
                raise ValueError("state has NaN or inf entries")
            if self._projector is None:
                raise ValueError("a joint state was given but the Localiser has no robot model to mask the robot; "
                                 "pass robot=RobotModel.from_dataset(...) or state=None")
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        # Features first (outside the robot), then the keypoints on moving things leave. SIFT
        # masks its detections after finding them, so this keeps what a mask at extraction keeps.
        feats = {role: self._view_features(img, role, state, timings)
                 for role, img in (("left", left), ("right", right)) if img is not None}
        if self._masker is not None:
            t1 = time.perf_counter()
            moving = self.moving_keypoints(left, right, state, feats, odom_pose, earlier, vo_from_cam)
            for role, m in moving.items():
                f = feats[role]
                feats[role] = Features(f.keypoints[~m], f.descriptors[~m], f.scores[~m])
            timings["moving_masks"] = (time.perf_counter() - t1) * 1e3
        # With two views, the sigma gate is the pair's (below), on their fused covariance.
        lv = self._localise_features(feats["left"], "left", timings, gate_sigma=right is None)
        rv = None if right is None else self._localise_features(feats["right"], "right", timings, gate_sigma=False)
        timings["total"] = (time.perf_counter() - t0) * 1e3
        d_m = d_deg = None
        left_pose = lv.map_from_cam
        right_as_left = None if rv is None or rv.map_from_cam is None else rv.map_from_cam @ self.right_from_left
        if left_pose is not None and right_as_left is not None:
            d_m, d_rad = pose_error(left_pose, right_as_left)
            d_deg = float(np.degrees(d_rad))
        reason = None
        pose = None
        sigma = None
        if lv.accepted and rv is not None and rv.accepted:
            w = rv.inliers / (lv.inliers + rv.inliers)
            pose = interpolate_transform(left_pose, right_as_left, w)
            # Two independent estimates of the camera centre (the right camera's carried by the
            # rig; its lever arm's share of the covariance is left out, the baseline is short).
            fused = _fuse_covariances(lv.position_covariance_m2, rv.position_covariance_m2)
            if fused is not None:
                sigma = float(np.sqrt(np.trace(fused) / 3.0))
            if d_m * 100 > c.consistency_cm or d_deg > c.consistency_deg:
                reason = (f"stereo inconsistent: left and right disagree by {d_m * 100:.1f} cm / {d_deg:.2f} deg "
                          f"(> {c.consistency_cm} cm / {c.consistency_deg} deg)")
            else:
                reason = self._sigma_reason("stereo", fused, pair=True)
        else:
            views = [v for v in (lv, rv) if v is not None]
            # With a right image the views skipped their own sigma gate; a lone view takes it now.
            lone = {v.role: None if rv is None else self._sigma_reason(v.role, v.position_covariance_m2)
                    for v in views if v.accepted}
            sigma_failed = [r for r in lone.values() if r]
            ok = [v for v in views if v.accepted and lone[v.role] is None]
            if ok and not c.require_stereo:
                best = max(ok, key=lambda v: v.inliers)
                pose = best.map_from_cam if best.role == "left" else right_as_left
                if best.position_covariance_m2 is not None:
                    sigma = float(np.sqrt(np.trace(best.position_covariance_m2) / 3.0))
            else:
                failed = [v.reason for v in views if not v.accepted] + sigma_failed
                if rv is None:
                    failed.append("no right image and require_stereo is set")
                reason = "; ".join(failed)
                cands = [v for v in views if v.map_from_cam is not None]
                if cands:
                    best = max(cands, key=lambda v: v.inliers)
                    pose = best.map_from_cam if best.role == "left" else right_as_left
        return LocalisationResult(accepted=reason is None and pose is not None, reason=reason, map_from_cam=pose,
                                  left=lv, right=rv, consistency_m=d_m, consistency_deg=d_deg, position_sigma_m=sigma,
                                  timings_ms={k: round(v, 3) for k, v in timings.items()})

    def describe(self) -> dict[str, Any]:
        return {"map": str(self.map.path), "references": self.num_references,
                "landmark_observations": int(sum(len(r.xyz) for r in self._references)),
                "features": self.map.meta["features"], "matcher": self.map.meta["matcher"],
                "config": self.config.to_dict(), "moving_masks": self.moving_masks_mode}
