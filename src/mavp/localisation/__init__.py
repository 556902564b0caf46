"""Map localisation, map-odometry alignment and relabelling (the paper's Sec. III-B/C).

    Localiser(map_dir, LocaliserConfig(), robot).localise(left, right, state) -> LocalisationResult
    evaluate_localisation(map_dir, query_data, queries, seed) -> dict     mavp.map_eval/1
    MapOdomAligner(AlignmentConfig(mode)).step(t, odom_from_cam, base_from_cam, loc) -> (x, y, yaw)
    align_episode(times, odom_from_cam, base_from_cam, fixes) -> EpisodeAlignment
    relabel_with_map(data, map_dir, out, RelabelConfig()) -> Path        the relabelled dataset

Modules: ``localiser`` (retrieval, matching, PnP + RANSAC from ``mavp.geometry.pnp``, gating),
``alignment`` (Eqs. 2 and 3, smoothing, gating), ``evaluate`` (held-out queries), ``relabel``,
``online`` (the run-time pose sources). Heavy imports (OpenCV, pycolmap through the map) happen
when a name is first used.
"""

from mavp.localisation.config import LOCALISATION_MODES, AlignmentConfig, LocaliserConfig

_LAZY = {
    "Localiser": "mavp.localisation.localiser", "LocalisationResult": "mavp.localisation.localiser",
    "ViewResult": "mavp.localisation.localiser", "EarlierFrame": "mavp.localisation.localiser",
    "MapOdomAligner": "mavp.localisation.alignment",
    "align_episode": "mavp.localisation.alignment", "alignment_from_fix": "mavp.localisation.alignment",
    "base_pose_in_map": "mavp.localisation.alignment", "evaluate_localisation": "mavp.localisation.evaluate",
    "relabel_with_map": "mavp.localisation.relabel", "relabel_ground_truth": "mavp.localisation.relabel",
    "RelabelConfig": "mavp.localisation.relabel",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mavp.localisation' has no attribute {name!r}")


__all__ = ["LOCALISATION_MODES", "AlignmentConfig", "LocaliserConfig", *_LAZY]
