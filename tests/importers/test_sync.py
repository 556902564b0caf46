"""Synchronisation to the control rate against plain reference calculations."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.importers.sync import (
    SyncError,
    check_gap,
    control_grid,
    interpolate_linear,
    interpolate_poses,
    nearest_indices,
    stream_report,
)


def test_grid_spans_the_overlap_at_the_control_rate():
    grid = control_grid({"a": np.array([0.003, 1.0]), "b": np.array([0.0, 0.998])}, 10.0, "ep")
    np.testing.assert_allclose(grid, 0.003 + np.arange(11) / 10)
    with pytest.raises(SyncError, match="episode ep: streams do not overlap"):
        control_grid({"a": np.array([0.0, 1.0]), "b": np.array([2.0, 3.0])}, 10.0, "ep")


def test_nearest_linear_and_yaw_aware_interpolation():
    times = np.array([0.0, 0.1, 0.2])
    np.testing.assert_array_equal(nearest_indices(times, np.array([0.04, 0.06, 0.19, 0.5])), [0, 1, 2, 2])
    np.testing.assert_allclose(interpolate_linear(times, np.array([[0.0], [1.0], [3.0]]), np.array([0.15])), [[2.0]])
    poses = np.array([[0.0, 0.0, np.pi - 0.1], [1.0, 0.0, -np.pi + 0.1], [2.0, 0.0, -np.pi + 0.2]])
    mid = interpolate_poses(times, poses, np.array([0.05]))[0]
    np.testing.assert_allclose(mid[:2], [0.5, 0.0])
    assert abs(abs(mid[2]) - np.pi) < 1e-9  # through +-pi, not through 0


def test_report_counts_drops_stale_frames_and_the_largest_gap():
    rng = np.random.default_rng(0)
    times = np.arange(0, 2.0, 1 / 30) + rng.normal(0, 0.001, 60)
    times = np.delete(times, [10, 11, 12, 40])  # 3 + 1 dropped messages
    grid = np.arange(0.0, 1.9, 0.1)
    r = stream_report(np.sort(times), grid, 10.0)
    assert r.dropped == 4 and r.samples == 56
    assert 0.12 < r.max_gap_s < 0.15 and abs(r.max_gap_at_s - 0.3) < 0.01
    assert r.stale_frames == 0
    with pytest.raises(SyncError, match=r"episode demo_3: stream joints has a gap of 0.13\d s at t = 0.30 s"):
        check_gap(r, 0.1, "demo_3", "joints")
    sparse = stream_report(np.array([0.0, 0.5, 1.0]), np.arange(0, 1.01, 0.1), 10.0)
    assert sparse.stale_frames == 8  # every frame but 0.0, 0.5, 1.0 is over half a period from a sample
