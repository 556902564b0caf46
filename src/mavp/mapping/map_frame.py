"""Stage 8: the gravity-aligned map frame (docs/architecture.md, "Frames and conventions").

Every reference base pose sits on the floor, so the base origins, placed in COLMAP's frame
through the registered cameras (colmap_from_base = colmap_from_cam @ cam_from_base), span the
floor plane: its normal is the map's z (up, on the side of the bases' own z axes), the plane
is z = 0, and the first reference base pose gives the origin and the x axis.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mavp.geometry import invert

# Below this ratio of the plane fit's second to first singular value the base origins are
# (nearly) collinear and the plane's tilt about their line is not observed.
_MIN_SPREAD_RATIO = 0.05


def reference_base_poses(refs: dict[str, Any], colmap_from_cam: dict[str, np.ndarray]
                         ) -> list[tuple[dict[str, Any], np.ndarray]]:
    """(reference image, colmap_from_base (4, 4)) for every registered reference image, in
    the order of references.json (episode, then frame)."""
    out = []
    for r in refs["images"]:
        T = colmap_from_cam.get(r["name"])
        if T is not None:
            out.append((r, T @ invert(np.asarray(r["base_from_cam"]))))
    return out


def fit_map_frame(colmap_from_base: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
    """map_from_colmap (4, 4) from base poses (N, 4, 4) in COLMAP's frame, the first one
    defining origin and heading. Returns it and fit diagnostics (metres, degrees)."""
    T = np.asarray(colmap_from_base, float)
    if T.ndim != 3 or len(T) < 1:
        raise ValueError("the map frame needs at least one registered reference base pose")
    origins = T[:, :3, 3]
    z_axes = T[:, :3, 2]
    mean_up = z_axes.mean(0)
    mean_up /= np.linalg.norm(mean_up)
    centred = origins - origins.mean(0)
    diag: dict[str, float] = {}
    if len(origins) >= 3:
        _, sv, vt = np.linalg.svd(centred, full_matrices=False)
        spread = sv[1] / max(sv[0], 1e-12)
    else:
        spread = 0.0
    if spread >= _MIN_SPREAD_RATIO:
        up = vt[2] if np.dot(vt[2], mean_up) >= 0 else -vt[2]
        diag["up_source"] = "floor plane of the base origins"
    else:
        up = mean_up
        diag["up_source"] = "mean base z axis (base origins nearly collinear)"
    diag["up_vs_base_z_deg"] = float(np.degrees(np.arccos(np.clip(up @ mean_up, -1, 1))))
    tilt = np.degrees(np.arccos(np.clip(z_axes @ up, -1.0, 1.0)))
    diag["base_tilt_rms_deg"] = float(np.sqrt(np.mean(tilt**2)))
    height = origins @ up
    floor = float(np.median(height))
    diag["floor_residual_rms_m"] = float(np.sqrt(np.mean((height - floor) ** 2)))
    x = T[0, :3, 0] - (T[0, :3, 0] @ up) * up
    if np.linalg.norm(x) < 1e-6:
        raise ValueError("the first reference base pose's x axis is vertical")
    x /= np.linalg.norm(x)
    y = np.cross(up, x)
    R = np.stack([x, y, up])  # rows: map axes in COLMAP coordinates
    origin = origins[0] - (origins[0] @ up - floor) * up
    map_from_colmap = np.eye(4)
    map_from_colmap[:3, :3] = R
    map_from_colmap[:3, 3] = -R @ origin
    return map_from_colmap, diag
