"""Map-construction settings (``MapConfig``) and the paper's Table IV variants.

A ``MapConfig`` is frozen and checks itself on construction; a bad value raises ValueError
with a message that says what to change. A variant never edits the config: it switches one
component of the pipeline (``Variant``), exactly as the paper's row does.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

FEATURES = ("sift", "rootsift", "xfeat", "superpoint")
MATCHERS = ("mutual-nn+ratio", "mutual-nn", "lighterglue", "lightglue")
DYNAMIC_METHODS = ("stereo-flow", "vggt4d", "none")
EGO_MOTIONS = ("stereo-vo", "images")  # the dynamic masks' camera motion: dynamic_masks.build_dynamic_masks
# Which learned matcher belongs to which learned feature.
_MATCHER_FEATURES = {"lighterglue": ("xfeat",), "lightglue": ("superpoint",)}


@dataclass(frozen=True)
class MapConfig:
    """Settings of ``build_map``; units in the names (px, frames, m).

    Reference sampling: ``pairs_per_episode`` stereo pairs are taken at uniformly spaced frames
    of each demonstration (``episodes``: which ones; None = every readable episode); where the
    head camera turns by more than ``max_turn_deg`` between two of them (odometry + FK), frames
    are added in between so that consecutive references overlap (None: uniform only, as in
    the paper).
    Masks: the projected robot (A) is dilated by ``arm_mask_dilate_px``; dynamic regions (D)
    come from ``dynamic_masks`` ("stereo-flow": SGBM depth + the camera's own motion + dense
    optical flow residuals against frames ``dynamic_gap_frames`` before and after; the motion
    from the stereo VO run over each demonstration where it tracked, else PnP on the two images
    (``dynamic_ego_motion`` "stereo-vo"), or always PnP on the images ("images"); "vggt4d": the
    VGGT4D adapter: ``vggt4d_entry`` names a "package.module:function" of a local VGGT4D
    installation; "none").
    Features: ``features`` with at most ``max_keypoints`` per image; ``matcher``: mutual nearest
    neighbours with Lowe's ratio test (``ratio_threshold``), or the learned matcher of the
    learned features. ``superpoint_weights`` / ``lightglue_weights``: user-supplied weight files
    for the SuperPoint + LightGlue adapter.
    Pairs: each image is matched with its ``temporal_window`` next references in the same
    demonstration (same camera), its ``retrieval_top_k`` most similar images of other
    demonstrations (bag of ``vocabulary_words`` visual words), and its stereo partner.
    Reconstruction: pairs with fewer than ``min_num_matches`` verified inliers are dropped
    (two-view RANSAC runs at most ``verify_max_trials`` iterations, COLMAP's default 10000);
    a registered rig frame sharing fewer than ``min_frame_links`` points with other frames is
    dropped (held only by its own stereo points, it can drift anywhere); before that, a 3-D
    point whose position lies in a dynamic mask in more than ``max_moving_view_fraction`` of
    the registered images that see it is deleted (a moving thing the masks missed in the
    frames it was triangulated from; 1.0 keeps every point), and when any went, the model is
    bundle-adjusted again without them (intrinsics and rig fixed); then a frame the wheel
    odometry puts apart from the rest of its demonstration is moved to the odometry's place
    and the model bundle-adjusted, or deregistered where that does not hold (frames 1-2 apart
    in a demonstration agree when their motion, as the map has it, is within
    ``odometry_tolerance_cm`` / ``odometry_tolerance_deg`` plus 5 % of the distance / turn of
    the odometry's; ``reconstruction.repair_odometry_outliers``; None: no check). The simulated
    odometry integrates the executed motion, so it is right over a few metres; on a base whose
    wheels slip unseen, raise the tolerances or turn the check off, or correct frames on one
    side of a slip are taken for outliers. Where frames are left out after those checks (never
    registered, or deregistered by them), the mapper is continued from the checked model: it
    tries those frames again against all of the model's points, and the continuation, checked
    the same way, is kept when it registers more frames (``reconstruction.continue_mapping``, up
    to ``reconstruction.REREGISTER_ROUNDS`` rounds; ``quality.reregistered`` lists the images it
    brought back). The map is complete
    when one model registers every image and passes the quality thresholds
    (``max_mean_reprojection_error_px``, ``min_mean_track_length``, ``min_points``, and the
    floor checks: every reference base pose must lie on one plane within
    ``max_floor_residual_cm`` rms, its z axis along the plane's normal within
    ``max_base_tilt_deg`` rms — a distorted map fails them without any ground truth).
    ``num_threads``: COLMAP's threads (-1: all cores); ``seed`` fixes the
    vocabulary's k-means and COLMAP's RANSAC.
    """

    pairs_per_episode: int = 8
    episodes: tuple[int, ...] | None = None
    max_turn_deg: float | None = 10.0
    arm_mask_dilate_px: int = 3
    dynamic_masks: str = "stereo-flow"
    dynamic_gap_frames: int = 3
    dynamic_ego_motion: str = "stereo-vo"
    dynamic_residual_px: float = 1.5
    dynamic_dilate_px: int = 5
    vggt4d_entry: str | None = None
    features: str = "rootsift"
    max_keypoints: int = 2048
    matcher: str = "mutual-nn+ratio"
    ratio_threshold: float = 0.8
    superpoint_weights: str | None = None
    lightglue_weights: str | None = None
    temporal_window: int = 2
    retrieval_top_k: int = 6
    vocabulary_words: int = 256
    min_num_matches: int = 15
    verify_max_trials: int = 10_000
    max_mean_reprojection_error_px: float = 1.0
    min_mean_track_length: float = 2.5
    min_points: int = 200
    min_frame_links: int = 50
    max_moving_view_fraction: float = 0.2
    odometry_tolerance_cm: float | None = 10.0
    odometry_tolerance_deg: float = 3.0
    max_floor_residual_cm: float = 1.0
    max_base_tilt_deg: float = 1.0
    seed: int = 0
    num_threads: int = -1

    def __post_init__(self):
        def check(ok: bool, msg: str):
            if not ok:
                raise ValueError(f"MapConfig: {msg}")

        if isinstance(self.episodes, list):  # from JSON / YAML; same values, hashable type
            object.__setattr__(self, "episodes", tuple(self.episodes))
        check(isinstance(self.pairs_per_episode, int) and self.pairs_per_episode >= 2,
              f"pairs_per_episode must be an int >= 2, got {self.pairs_per_episode!r}")
        if self.episodes is not None:
            check(isinstance(self.episodes, tuple) and len(self.episodes) >= 1
                  and all(isinstance(e, int) and e >= 0 for e in self.episodes)
                  and len(set(self.episodes)) == len(self.episodes),
                  f"episodes must be None or a tuple of distinct episode indices, got "
                  f"{self.episodes!r}")
        check(self.max_turn_deg is None or self.max_turn_deg > 0,
              f"max_turn_deg must be None or > 0, got {self.max_turn_deg!r}")
        check(self.dynamic_masks in DYNAMIC_METHODS,
              f"dynamic_masks must be one of {DYNAMIC_METHODS}, got {self.dynamic_masks!r}")
        check(self.dynamic_ego_motion in EGO_MOTIONS,
              f"dynamic_ego_motion must be one of {EGO_MOTIONS}, got {self.dynamic_ego_motion!r}")
        check(self.features in FEATURES,
              f"features must be one of {FEATURES}, got {self.features!r}")
        check(self.matcher in MATCHERS,
              f"matcher must be one of {MATCHERS}, got {self.matcher!r}")
        needs = _MATCHER_FEATURES.get(self.matcher)
        check(needs is None or self.features in needs,
              f"matcher {self.matcher!r} works on features {needs}, not {self.features!r}")
        for name in ("arm_mask_dilate_px", "dynamic_dilate_px", "temporal_window",
                     "retrieval_top_k", "dynamic_gap_frames", "seed"):
            v = getattr(self, name)
            check(isinstance(v, int) and v >= 0, f"{name} must be an int >= 0, got {v!r}")
        check(self.dynamic_gap_frames >= 1 or self.dynamic_masks != "stereo-flow",
              "dynamic_gap_frames must be >= 1 for the stereo-flow dynamic masks")
        check(0.0 < self.ratio_threshold <= 1.0,
              f"ratio_threshold must be in (0, 1], got {self.ratio_threshold!r}")
        check(self.dynamic_residual_px > 0, "dynamic_residual_px must be > 0")
        check(isinstance(self.max_keypoints, int) and self.max_keypoints >= 64,
              f"max_keypoints must be an int >= 64, got {self.max_keypoints!r}")
        check(isinstance(self.vocabulary_words, int) and self.vocabulary_words >= 8,
              f"vocabulary_words must be an int >= 8, got {self.vocabulary_words!r}")
        check(isinstance(self.min_num_matches, int) and self.min_num_matches >= 8,
              f"min_num_matches must be an int >= 8, got {self.min_num_matches!r}")
        check(isinstance(self.verify_max_trials, int) and self.verify_max_trials >= 100,
              f"verify_max_trials must be an int >= 100, got {self.verify_max_trials!r}")
        check(self.max_mean_reprojection_error_px > 0, "max_mean_reprojection_error_px > 0")
        check(self.min_mean_track_length >= 2.0, "min_mean_track_length must be >= 2")
        check(isinstance(self.min_points, int) and self.min_points >= 0, "min_points >= 0")
        check(isinstance(self.min_frame_links, int) and self.min_frame_links >= 0,
              "min_frame_links must be an int >= 0")
        check(self.odometry_tolerance_cm is None or self.odometry_tolerance_cm > 0,
              f"odometry_tolerance_cm must be None or > 0, got {self.odometry_tolerance_cm!r}")
        check(self.odometry_tolerance_deg > 0,
              f"odometry_tolerance_deg must be > 0, got {self.odometry_tolerance_deg!r}")
        check(0.0 < self.max_moving_view_fraction <= 1.0,
              f"max_moving_view_fraction must be in (0, 1], got {self.max_moving_view_fraction!r}")
        check(self.max_floor_residual_cm > 0 and self.max_base_tilt_deg > 0,
              "max_floor_residual_cm and max_base_tilt_deg must be > 0")
        check(isinstance(self.num_threads, int) and (self.num_threads >= 1
                                                      or self.num_threads == -1),
              f"num_threads must be -1 (all cores) or >= 1, got {self.num_threads!r}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["episodes"] = None if self.episodes is None else list(self.episodes)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MapConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"MapConfig: unknown keys {unknown} (known: {sorted(known)})")
        d = dict(d)
        if d.get("episodes") is not None:
            d["episodes"] = tuple(int(e) for e in d["episodes"])
        return cls(**d)


@dataclass(frozen=True)
class Variant:
    """One row of the paper's Table IV: which pipeline components are switched on."""

    name: str
    description: str
    arm_mask: bool = True
    temporal_pairs: bool = True
    retrieval_pairs: bool = True
    stereo_pairs: bool = True
    learned_or_ratio_matching: bool = True

    def matcher(self, config: MapConfig) -> str:
        """The matcher this variant uses: ``nn-matching`` replaces the configured matcher
        (the paper's LightGlue; here mutual NN + ratio unless a learned matcher is set) by
        plain mutual nearest neighbours."""
        return config.matcher if self.learned_or_ratio_matching else "mutual-nn"


VARIANTS: dict[str, Variant] = {v.name: v for v in (
    Variant("full", "full mapping pipeline"),
    Variant("no-arm-mask", "without the robot-arm mask A (M = 1 - D)", arm_mask=False),
    # The stereo partner is taken at the same time step of the same demonstration, so it
    # stays: "temporal-only" removes the cross-demonstration (retrieval) pairs.
    Variant("temporal-only", "matching restricted to temporal neighbours (and the stereo "
            "partner) within each demonstration", retrieval_pairs=False),
    Variant("no-temporal", "without temporal-neighbour pairs (retrieval and stereo only)",
            temporal_pairs=False),
    Variant("nn-matching", "mutual nearest-neighbour matching without ratio test or learned "
            "matcher", learned_or_ratio_matching=False),
)}


def get_variant(name: str) -> Variant:
    if name not in VARIANTS:
        raise ValueError(f"unknown map variant {name!r}; variants: {', '.join(VARIANTS)}")
    return VARIANTS[name]
