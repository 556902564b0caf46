"""From one recorded episode's raw streams to a mavp episode at the control rate.

A reader (``rosbag``, ``lerobot``) gives a ``RawEpisode``: per config signal, its samples'
times and the picked components; per camera, the frame times and a way to decode chosen
frames. ``synchronise`` puts everything on the control grid (``sync``), maps the signals onto
the dataset's features (``mavp.data.features``), undistorts the images, and reports per stream.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mavp.data import features as F
from mavp.geometry import se2_relative
from mavp.importers.config import RobotConfig, RobotConfigError, Signal
from mavp.importers.sync import (
    SyncError,
    check_gap,
    check_stream_times,
    control_grid,
    interpolate_linear,
    interpolate_poses,
    nearest_indices,
    nearest_values,
    order,
    stream_report,
)
from mavp.robot.calibration import Rectifier


@dataclass
class RawStream:
    """``times``: (N,) s; ``values``: (N, D) float64 components in the config's order (None for
    a camera, whose frames are decoded on demand)."""

    times: np.ndarray
    values: np.ndarray | None = None


@dataclass
class RawEpisode:
    """``name`` identifies the episode in messages (a bag path, "DATASET episode 3");
    ``streams``: signal key (``Signal.key``) -> samples; ``load_images(camera, indices)`` ->
    (M, H, W, 3) uint8 RGB of that camera's frames at those stream indices (in that order)."""

    name: str
    streams: dict[str, RawStream]
    load_images: Callable[[str, np.ndarray], np.ndarray]
    task: str | None = None
    source: dict[str, Any] | None = None


def pick_components(available: Sequence[str], wanted: Sequence[str | int], where: str) -> list[int]:
    """Indices of ``wanted`` (names or integer indices) among ``available`` component names."""
    out = []
    for w in wanted:
        if isinstance(w, int):
            if not 0 <= w < len(available):
                raise RobotConfigError(f"{where}: component index {w} is out of range (has {len(available)})")
            out.append(w)
        elif w in available:
            out.append(list(available).index(w))
        else:
            raise RobotConfigError(f"{where}: has no component {w!r} (has {list(available)})")
    return out


def normalise(signal: Signal, values: np.ndarray) -> np.ndarray:
    """Raw values -> 0 (open) .. 1 (closed) where the signal gives open/closed."""
    if signal.open is None:
        return values
    lo, hi = np.asarray(signal.open), np.asarray(signal.closed)
    return (values - lo) / (hi - lo)


def synchronise(raw: RawEpisode, config: RobotConfig, rectifier: Rectifier,
                progress: Callable[[int], None] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """(keyword arguments of ``DatasetWriter.add_episode`` minus task/success, report).

    Refuses the episode (SyncError naming it and the stream) when a stream's gap exceeds its
    threshold, a stream is missing, or an image does not match the calibration's size."""
    hz = config.control_hz
    signals = {s.key: s for s in config.signals()}
    streams: dict[str, RawStream] = {}
    orders: dict[str, np.ndarray] = {}  # sorted position -> the reader's sample index
    for key, signal in signals.items():
        if key not in raw.streams:
            raise SyncError(f"episode {raw.name}: stream {signal.describe()} has no samples")
        stream = raw.streams[key]
        t = check_stream_times(stream.times, raw.name, signal.describe())
        idx = order(t)
        streams[key] = RawStream(t[idx], None if stream.values is None else np.asarray(stream.values, float)[idx])
        orders[key] = idx
    grid = control_grid({k: s.times for k, s in streams.items()}, hz, raw.name)
    if grid.size < 2:
        raise SyncError(f"episode {raw.name}: the streams overlap for {grid.size} control period(s) only")
    reports = {}
    for key, signal in signals.items():
        report = stream_report(streams[key].times, grid, hz)
        check_gap(report, config.gap_threshold(signal), raw.name, signal.describe())
        reports[key] = report.to_json()

    def vector(key: str) -> np.ndarray:
        s = streams[key]
        return normalise(signals[key], interpolate_linear(s.times, s.values, grid))

    st = config.state
    state = np.concatenate([vector(st["left_arm"].key), vector(st["right_arm"].key), vector(st["gripper"].key),
                            vector(st["torso"].key)], axis=1)
    odom = streams[config.odometry.key]
    poses = interpolate_poses(odom.times, odom.values, grid)
    odom_pose = se2_relative(poses[0], poses)  # the episode-local odom frame: identity at the start
    cmd = streams[config.base_velocity.key]
    base_velocity = nearest_values(cmd.times, cmd.values, grid)
    # Without recorded targets the action is the state one control period later.
    next_state = np.concatenate([state[1:], state[-1:]])
    actions = {
        F.ARM: next_state[:, F.STATE_SLICES["left_arm"].start:F.STATE_SLICES["right_arm"].stop],
        F.GRIPPER: next_state[:, F.STATE_SLICES["gripper"]],
        F.TORSO: next_state[:, F.STATE_SLICES["torso"]],
    }
    for name, feature in (("arm", F.ARM), ("gripper", F.GRIPPER), ("torso", F.TORSO)):
        if name in config.action:
            s = streams[config.action[name].key]
            actions[feature] = normalise(config.action[name], nearest_values(s.times, s.values, grid))
    frames = {F.STATE: state, F.ODOM_POSE: odom_pose,
              F.ACTION: F.join_action({F.BASE_VELOCITY: base_velocity, **actions})}

    images = {}
    for camera, signal in config.cameras.items():
        s = streams[signal.key]
        nearest = nearest_indices(s.times, grid)
        decoded = raw.load_images(camera, orders[signal.key][nearest])
        cam = rectifier.calibration.cameras[camera]
        if decoded.shape[1:] != (cam.height, cam.width, 3):
            raise SyncError(f"episode {raw.name}: stream {signal.describe()} has {decoded.shape[2]}x"
                            f"{decoded.shape[1]} images; the calibration ({rectifier.calibration.path}) says "
                            f"{cam.width}x{cam.height}")
        if rectifier.needed(camera):
            decoded = np.stack([rectifier.apply(camera, im) for im in decoded])
        images[camera] = decoded
        if progress is not None:
            progress(1)
    report = {"episode": raw.name, "frames": int(grid.size), "duration_s": round(float(grid[-1] - grid[0]), 4),
              "start_time_s": float(grid[0]), "streams": {signals[k].describe(): r for k, r in reports.items()}}
    if raw.source:
        report["source"] = raw.source
    return {"frames": frames, "timestamps": grid - grid[0], "images": images}, report
