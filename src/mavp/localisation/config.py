"""Settings of map localisation (``LocaliserConfig``) and of the map-odometry alignment
(``AlignmentConfig``). Frozen, checked on construction; a bad value raises ValueError that
says what to change. Units in the names (px, m, deg, s)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from mavp.mapping.config import EGO_MOTIONS

LOCALISATION_MODES = ("ongoing", "initial")
MOVING_MASKS = ("off", "stereo-flow", "auto")
MOVING_TESTS = ("keypoints", "pixels")


def _check(ok: bool, cls: str, msg: str) -> None:
    if not ok:
        raise ValueError(f"{cls}: {msg}")


@dataclass(frozen=True)
class LocaliserConfig:
    """Query localisation against a map (Sec. III-B).

    Retrieval: the ``retrieval_top_k`` reference images whose bag-of-words vectors are most
    similar to the query's. Matching: the map's matcher family (mutual nearest neighbours
    with Lowe's ratio ``ratio_threshold``). PnP: RANSAC with ``ransac_threshold_px`` and
    ``ransac_iterations`` iterations, seeded by ``seed``. Gating, per image: at least
    ``min_inliers`` inliers, an inlier fraction of at least ``min_inlier_ratio``, a mean
    refined reprojection error at most ``max_reprojection_error_px`` and a camera-centre
    standard deviation (rms over x, y, z, from the PnP covariance) at most
    ``max_position_sigma_cm`` (None: not gated); per stereo pair: left
    and right, localised independently, agree within ``consistency_cm`` and
    ``consistency_deg`` (the right pose carried to the left camera by the calibrated rig).
    With both views, the sigma gate applies to the pair: the two views' camera-centre
    covariances fused as independent estimates, (C_l^-1 + C_r^-1)^-1, must give at most
    ``max_position_sigma_cm`` / sqrt(2), as two views each at the limit would; a single view
    (the other failed, ``require_stereo`` off) is gated on its own. On drawer_packing's map,
    queries of another task in the same room pass the other gates with both views near
    0.3 cm and poses 15 cm off: the fused limit at 0.25 cm would take 26 of 100, at
    0.25 / sqrt(2) none.
    ``require_stereo``: a pair is accepted only when both views pass (False: one view may do,
    the result then says so). ``max_keypoints``: the query's strongest keypoints per view,
    fewer than a map keeps per reference image (2048 by default), so that extraction, the moving
    test and matching cost less at the same accuracy (docs/results/mapping_history.md, "Query
    keypoints"); None takes the map's build setting. ``arm_mask_dilate_px``: None takes the
    map's (the same robot mask as mapping).

    Moving regions at query time: with ``moving_masks="stereo-flow"`` each view also masks
    what moves in the scene (a conveyor belt and what it carries), found as in mapping's
    dynamic masks (``mavp.mapping.dynamic_masks.StereoFlowMasker``) between the query and
    earlier frames of the same camera, which the caller passes (``Localiser.localise``'s
    ``earlier``: the frame ``moving_gap_frames`` before, then the one just before as the
    fallback); flow residuals above ``moving_residual_px`` are moving. Only past frames are
    used, so it runs online. ``moving_test``: "keypoints" (the default) makes the masker's test
    at the query's keypoints only, with Lucas-Kanade tracks for the flow and the stereo depth
    (``StereoFlowMasker.moving_points``); "pixels" computes the dense mask as the map does
    (SGBM depth, DIS flow at half resolution) and reads it at the keypoints, several times
    slower. "off" masks the robot only. "auto" (the default) turns them on
    for a map in which more than ``moving_auto_fraction`` of the landmarks were removed as
    moving when it was built (``quality.moving_landmarks_removed``: a conveyor, a carried
    object) and a robot model is given, and leaves them off otherwise;
    ``Localiser.moving_masks_mode`` holds the resolved setting. ``moving_ego_motion``:
    "stereo-vo" takes the camera's motion between an earlier frame and the query from a stereo
    VO where the caller runs one and it tracked between them (``mavp map evaluate`` and ``mavp
    relabel`` run it over the recorded episode; see ``EarlierFrame.vo_from_cam``), as the map's
    dynamic masks do; "images" always estimates it from the two images.

    Defaults were set on simulated data (disassemble_and_deliver map, held-out queries and
    queries from another task in the same room): true queries kept inlier fractions >= 0.83
    and sigma <= 0.1 cm, while a scene whose furniture differs (the room's walls shared,
    furniture textures reused elsewhere) gave fractions <= 0.76 and sigma >= 0.18 cm with
    poses 16 cm off; the inlier-fraction and sigma gates together reject those. Real images
    may need looser values: measure with ``mavp map evaluate --wrong-scene``."""

    retrieval_top_k: int = 5
    ratio_threshold: float = 0.8
    max_keypoints: int | None = 640
    arm_mask_dilate_px: int | None = None
    ransac_threshold_px: float = 3.0
    ransac_iterations: int = 1000
    min_inliers: int = 30
    min_inlier_ratio: float = 0.7
    max_reprojection_error_px: float = 1.5
    max_position_sigma_cm: float | None = 0.25
    consistency_cm: float = 3.0
    consistency_deg: float = 2.0
    require_stereo: bool = True
    moving_masks: str = "auto"
    moving_auto_fraction: float = 0.05
    moving_gap_frames: int = 3
    moving_residual_px: float = 1.5
    moving_ego_motion: str = "stereo-vo"
    moving_test: str = "keypoints"
    seed: int = 0

    def __post_init__(self):
        c = "LocaliserConfig"
        _check(isinstance(self.retrieval_top_k, int) and self.retrieval_top_k >= 1, c,
               f"retrieval_top_k must be an int >= 1, got {self.retrieval_top_k!r}")
        _check(0.0 < self.ratio_threshold <= 1.0, c, f"ratio_threshold must lie in (0, 1], got {self.ratio_threshold}")
        _check(self.max_keypoints is None or self.max_keypoints >= 50, c,
               f"max_keypoints must be None (the map's) or >= 50, got {self.max_keypoints}")
        _check(self.arm_mask_dilate_px is None or self.arm_mask_dilate_px >= 0, c,
               f"arm_mask_dilate_px must be None (the map's) or >= 0, got {self.arm_mask_dilate_px}")
        _check(self.ransac_threshold_px > 0, c, f"ransac_threshold_px must be > 0, got {self.ransac_threshold_px}")
        _check(self.ransac_iterations >= 10, c, f"ransac_iterations must be >= 10, got {self.ransac_iterations}")
        _check(isinstance(self.min_inliers, int) and self.min_inliers >= 6, c,
               f"min_inliers must be an int >= 6 (a pose has 6 degrees of freedom), got {self.min_inliers!r}")
        _check(0.0 <= self.min_inlier_ratio < 1.0, c,
               f"min_inlier_ratio must lie in [0, 1), got {self.min_inlier_ratio}")
        _check(self.max_reprojection_error_px > 0, c,
               f"max_reprojection_error_px must be > 0, got {self.max_reprojection_error_px}")
        _check(self.max_position_sigma_cm is None or self.max_position_sigma_cm > 0, c,
               f"max_position_sigma_cm must be None (not gated) or > 0, got {self.max_position_sigma_cm}")
        _check(self.consistency_cm > 0 and self.consistency_deg > 0, c,
               "consistency_cm and consistency_deg must be > 0")
        _check(self.moving_masks in MOVING_MASKS, c,
               f"moving_masks must be one of {MOVING_MASKS}, got {self.moving_masks!r}")
        _check(0.0 <= self.moving_auto_fraction < 1.0, c,
               f"moving_auto_fraction must lie in [0, 1), got {self.moving_auto_fraction}")
        _check(isinstance(self.moving_gap_frames, int) and self.moving_gap_frames >= 1, c,
               f"moving_gap_frames must be an int >= 1, got {self.moving_gap_frames!r}")
        _check(self.moving_residual_px > 0, c, f"moving_residual_px must be > 0, got {self.moving_residual_px}")
        _check(self.moving_test in MOVING_TESTS, c,
               f"moving_test must be one of {MOVING_TESTS}, got {self.moving_test!r}")
        _check(self.moving_ego_motion in EGO_MOTIONS, c,
               f"moving_ego_motion must be one of {EGO_MOTIONS}, got {self.moving_ego_motion!r}")

    def earlier_offsets(self) -> tuple[int, ...]:
        """How many frames before the query the earlier frames for ``moving_masks`` lie, in order
        of preference (empty when moving masks are off). "auto" gives the offsets too; a
        ``Localiser``'s ``earlier_offsets`` says whether they are used with its map."""
        if self.moving_masks == "off":
            return ()
        return tuple(sorted({self.moving_gap_frames, 1}, reverse=True))

    def earlier_frames(self, frame: int) -> list[int]:
        """The frame indices to pass as ``earlier`` with a query at ``frame`` of a recorded
        episode: ``earlier_offsets`` back, clipped at its start (none for frame 0)."""
        return list(dict.fromkeys(max(frame - o, 0) for o in self.earlier_offsets())) if frame > 0 else []

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class AlignmentConfig:
    """Map-odometry alignment (Eq. 2) and its smoothing.

    ``mode``: "ongoing" (every accepted localisation updates the alignment) or "initial" (the
    first accepted localisation fixes it for the session; the paper's Q8). Each new alignment
    moves the held one by the fraction ``smoothing_alpha`` (1: jump to it), the step capped
    at ``max_step_m`` (measured where the camera is) and ``max_step_deg`` (None: no cap).
    Gating: a localisation whose camera pose differs from the one predicted by the held
    alignment and odometry by more than ``gate_m`` or ``gate_deg`` is rejected as an
    outlier; after ``reinit_after`` consecutive rejections the alignment restarts from the
    next localisation (the held one was wrong, or odometry jumped). Pairing: a localisation
    stamped more than ``max_pair_gap_s`` away from the nearest odometry sample, or outside
    the odometry buffer, is rejected. ``buffer_s``: how much odometry history is kept."""

    mode: str = "ongoing"
    smoothing_alpha: float = 0.3
    max_step_m: float | None = 0.05
    max_step_deg: float | None = 2.0
    gate_m: float = 0.15
    gate_deg: float = 8.0
    reinit_after: int = 5
    max_pair_gap_s: float = 0.25
    buffer_s: float = 10.0

    def __post_init__(self):
        c = "AlignmentConfig"
        _check(self.mode in LOCALISATION_MODES, c, f"mode must be one of {LOCALISATION_MODES}, got {self.mode!r}")
        _check(0.0 < self.smoothing_alpha <= 1.0, c, f"smoothing_alpha must lie in (0, 1], got {self.smoothing_alpha}")
        for name in ("max_step_m", "max_step_deg"):
            v = getattr(self, name)
            _check(v is None or v > 0, c, f"{name} must be None (no cap) or > 0, got {v}")
        _check(self.gate_m > 0 and self.gate_deg > 0, c, "gate_m and gate_deg must be > 0")
        _check(isinstance(self.reinit_after, int) and self.reinit_after >= 1, c,
               f"reinit_after must be an int >= 1, got {self.reinit_after!r}")
        _check(self.max_pair_gap_s > 0 and self.buffer_s > 0, c, "max_pair_gap_s and buffer_s must be > 0")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
