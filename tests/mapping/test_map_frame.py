"""The gravity-aligned map frame from reference base poses (closed form)."""

from __future__ import annotations

import numpy as np

from mavp.geometry import so3_exp, transform_from_pose2d
from mavp.mapping.map_frame import fit_map_frame


def test_map_frame_recovers_floor_origin_and_heading():
    rng = np.random.default_rng(1)
    poses2d = np.array([[0.3, -0.2, 0.4], [1.0, 0.1, 1.2], [0.5, 1.5, -2.0], [1.6, 1.2, 0.1]])
    world_from_base = transform_from_pose2d(poses2d)  # bases on the floor, z = 0
    colmap_from_world = np.eye(4)
    colmap_from_world[:3, :3] = so3_exp(rng.normal(size=3))
    colmap_from_world[:3, 3] = rng.normal(size=3)
    colmap_from_base = colmap_from_world @ world_from_base
    map_from_colmap, diag = fit_map_frame(colmap_from_base)
    map_from_base = map_from_colmap @ colmap_from_base
    # the first base pose is the map's origin and x axis; the floor is z = 0, z up
    np.testing.assert_allclose(map_from_base[0], np.eye(4), atol=1e-9)
    np.testing.assert_allclose(map_from_base[:, 2, 3], 0.0, atol=1e-9)
    np.testing.assert_allclose(map_from_base[:, :3, 2], np.tile([0, 0, 1.0], (4, 1)), atol=1e-9)
    # planar poses relative to the first one are preserved
    first_from_world = np.linalg.inv(world_from_base[0])
    np.testing.assert_allclose(map_from_base, first_from_world @ world_from_base, atol=1e-9)
    assert diag["up_source"].startswith("floor plane")
    assert diag["floor_residual_rms_m"] < 1e-9


def test_collinear_bases_fall_back_to_the_base_axes():
    poses2d = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    colmap_from_base = transform_from_pose2d(poses2d)
    colmap_from_base[:, :3, 3] *= 1.0
    map_from_colmap, diag = fit_map_frame(colmap_from_base)
    assert "collinear" in diag["up_source"]
    np.testing.assert_allclose((map_from_colmap @ colmap_from_base)[:, :3, 2],
                               np.tile([0, 0, 1.0], (3, 1)), atol=1e-9)
