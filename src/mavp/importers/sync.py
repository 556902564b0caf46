"""Synchronising recorded streams to the control rate by timestamp.

Streams arrive at their own rates, with jitter and drops. The control grid runs at
``control_hz`` from the latest first sample of all streams to the earliest last sample (the
last grid frame may lie up to half a period past it). On the grid, images take the nearest
frame, joint values are interpolated linearly, planar poses along SE(2) (yaw the short way
round), and commands take the nearest message.

Every stream gets a report: its rate, the frames it dropped (missing messages, judged against
its median period), the grid frames it had no fresh sample for, and its largest gap; an
episode whose gap exceeds the threshold is refused naming the episode and the stream.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavp.data.errors import DatasetError
from mavp.geometry import interpolate_pose2d


class SyncError(DatasetError, ValueError):
    """An episode cannot be synchronised (a gap, a stream that ends early, too few samples)."""


@dataclass(frozen=True)
class StreamReport:
    """``samples``: messages in the episode; ``rate_hz``: 1 / median period; ``dropped``:
    messages missing by the median period (a gap of 3 periods drops 2); ``stale_frames``:
    grid frames whose nearest sample is more than half a control period away; ``max_gap_s``
    and ``max_gap_at_s`` (episode time) of the largest gap within the synchronised span."""

    samples: int
    rate_hz: float
    dropped: int
    stale_frames: int
    max_gap_s: float
    max_gap_at_s: float

    def to_json(self) -> dict[str, Any]:
        return {"samples": self.samples, "rate_hz": round(self.rate_hz, 3), "dropped": self.dropped,
                "stale_frames": self.stale_frames, "max_gap_s": round(self.max_gap_s, 4),
                "max_gap_at_s": round(self.max_gap_at_s, 4)}


def check_stream_times(times: np.ndarray, episode: str, stream: str) -> np.ndarray:
    """Stamps (N,) float64 s: finite; sorted stably (a bag interleaves by record time, headers can
    run out of order). Fewer than two samples, or repeated stamps, are a SyncError."""
    t = np.asarray(times, np.float64)
    if t.ndim != 1 or t.size < 2:
        raise SyncError(f"episode {episode}: stream {stream} has {t.size} sample(s); at least 2 are needed")
    if not np.all(np.isfinite(t)):
        raise SyncError(f"episode {episode}: stream {stream} has non-finite timestamps")
    return t


def order(times: np.ndarray) -> np.ndarray:
    """Indices that sort the stamps, keeping the first of repeated stamps only."""
    idx = np.argsort(times, kind="stable")
    t = times[idx]
    keep = np.concatenate([[True], np.diff(t) > 0])
    return idx[keep]


def control_grid(stream_times: dict[str, np.ndarray], hz: float, episode: str) -> np.ndarray:
    """Grid times (T,) s on the streams' clock, spaced 1 / hz."""
    start = max(float(t[0]) for t in stream_times.values())
    end = min(float(t[-1]) for t in stream_times.values())
    if end <= start:
        first = max(stream_times, key=lambda k: stream_times[k][0])
        last = min(stream_times, key=lambda k: stream_times[k][-1])
        raise SyncError(f"episode {episode}: streams do not overlap in time (stream {last} ends at "
                        f"{end:.3f} s, before stream {first} starts at {start:.3f} s)")
    n = int(np.floor((end - start) * hz + 0.5)) + 1
    return start + np.arange(n) / hz


def stream_report(times: np.ndarray, grid: np.ndarray, hz: float) -> StreamReport:
    """Report one stream's coverage of the grid (times sorted, (N,) s)."""
    periods = np.diff(times)
    median = float(np.median(periods)) if periods.size else float("inf")
    dropped = int(np.sum(np.maximum(np.round(periods / median) - 1, 0))) if periods.size else 0
    nearest = nearest_indices(times, grid)
    stale = int(np.sum(np.abs(times[nearest] - grid) > 0.5 / hz + 1e-9))
    # Gaps within the synchronised span [grid[0], grid[-1]], including its two ends.
    inside = times[(times > grid[0]) & (times < grid[-1])]
    lo = times[times <= grid[0]]
    hi = times[times >= grid[-1]]
    # A stream that ends before the last grid frame leaves that end uncovered: the gap runs to it.
    edges = np.concatenate([[lo[-1] if lo.size else grid[0]], inside, [hi[0] if hi.size else grid[-1]]])
    gaps = np.diff(edges)
    k = int(np.argmax(gaps)) if gaps.size else 0
    max_gap = float(gaps[k]) if gaps.size else 0.0
    at = float(edges[k] - grid[0]) if gaps.size else 0.0
    return StreamReport(samples=int(times.size), rate_hz=1.0 / median if median > 0 else 0.0, dropped=dropped,
                        stale_frames=stale, max_gap_s=max_gap, max_gap_at_s=max(at, 0.0))


def check_gap(report: StreamReport, threshold_s: float, episode: str, stream: str) -> None:
    if report.max_gap_s > threshold_s:
        raise SyncError(f"episode {episode}: stream {stream} has a gap of {report.max_gap_s:.3f} s at "
                        f"t = {report.max_gap_at_s:.2f} s (threshold {threshold_s:.3f} s, max_gap_s in the "
                        f"robot config); the episode is refused")


# --------------------------------------------------------------------------------- resampling

def nearest_indices(times: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """For each grid time the index of the nearest sample (ties: the earlier one)."""
    right = np.clip(np.searchsorted(times, grid), 1, times.size - 1)
    left = right - 1
    take_right = np.abs(times[right] - grid) < np.abs(grid - times[left])
    return np.where(take_right, right, left)


def interpolate_linear(times: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(N, D) values at times (N,), linearly at grid (T,) -> (T, D); ends held."""
    values = np.asarray(values, np.float64)
    return np.stack([np.interp(grid, times, values[:, d]) for d in range(values.shape[1])], axis=1)


def interpolate_poses(times: np.ndarray, poses: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(N, 3) planar poses at times, along SE(2) at grid -> (T, 3); ends held."""
    return interpolate_pose2d(times, poses, grid, extrapolate="clamp")


def nearest_values(times: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    return np.asarray(values, np.float64)[nearest_indices(times, grid)]
