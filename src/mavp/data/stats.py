"""Per-feature statistics as LeRobot computes them (meta/stats.json, the episodes table).

Each feature maps to {"min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99": one
value per dimension, "count": [N]}, the keys LeRobot's normalisers read
(lerobot/datasets/compute_stats.py): a vector feature (T, D) gives lists of D floats; a
camera gives per-channel stats of its RGB values scaled to [0, 1], each of shape (3, 1, 1),
over a sample of the episode's frames (LeRobot's `sample_indices` and
`auto_downsample_height_width`), with "count" the number of frames sampled. Quantiles are
LeRobot's histogram estimate (5000 bins between min and max, linear within a bin); min, max,
mean and std are exact (float64), std the population one.

Episodes are summarised once (`compute_stats`, `image_stats`) and summaries combined
(`merge_stats`) as LeRobot's `aggregate_stats` does: min and max exactly, mean and std pooled
exactly, and each quantile as the envelope of the episodes' (the smallest for q01 .. q50, the
largest for q90, q99), since global quantiles cannot be recovered from per-episode ones.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

Stats = dict[str, dict[str, list]]

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_NAMES = tuple(f"q{int(q * 100):02d}" for q in QUANTILES)
STAT_NAMES = ("min", "max", "mean", "std", *QUANTILE_NAMES)  # then "count"
_BINS = 5000


def _quantiles(xt: np.ndarray, low: np.ndarray, high: np.ndarray,
               mean: np.ndarray) -> dict[str, np.ndarray]:
    """LeRobot's `RunningQuantileStats` quantiles of (D, N) samples after one update."""
    if xt.shape[1] < 2:  # LeRobot's `_compute_basic_stats`: quantiles are the mean
        return {name: mean.copy() for name in QUANTILE_NAMES}
    out = {name: np.empty(len(xt)) for name in QUANTILE_NAMES}
    for d in range(len(xt)):
        # The same edges as LeRobot's linspace; numpy's uniform-bin path counts them fast.
        hist, edges = np.histogram(xt[d], bins=_BINS, range=(low[d] - 1e-10, high[d] + 1e-10))
        cumsum = np.cumsum(hist)
        for q, name in zip(QUANTILES, QUANTILE_NAMES, strict=True):
            target = q * xt.shape[1]
            idx = int(np.searchsorted(cumsum, target))
            if idx == 0:
                value = edges[0]
            elif idx >= len(cumsum):
                value = edges[-1]
            else:
                before = cumsum[idx - 1]
                in_bin = cumsum[idx] - before
                value = edges[idx] if in_bin == 0 else (
                    edges[idx] + (target - before) / in_bin * (edges[idx + 1] - edges[idx]))
            out[name][d] = value
    return out


def _summary(x: np.ndarray, count: int) -> dict[str, np.ndarray]:
    """Stats of (N, D) samples, in float64; `count` is what LeRobot records as "count"."""
    xt = np.ascontiguousarray(np.asarray(x).T, dtype=np.float64)  # per-dimension rows: fast
    low, high, mean = xt.min(axis=1), xt.max(axis=1), xt.mean(axis=1)
    return {"min": low, "max": high, "mean": mean, "std": xt.std(axis=1),
            **_quantiles(xt, low, high, mean), "count": np.array([count])}


def compute_stats(frames: Mapping[str, np.ndarray]) -> Stats:
    """Stats of each (T, D) (or (T,)) array in `frames` (T >= 1), computed in float64."""
    stats: Stats = {}
    for key, values in frames.items():
        x = np.asarray(values, dtype=np.float64)
        if x.ndim == 1:
            x = x[:, None]
        stats[key] = {name: value.tolist() for name, value in _summary(x, len(x)).items()}
    return stats


def sample_indices(length: int) -> np.ndarray:
    """The frames LeRobot samples for image stats (`compute_stats.sample_indices`)."""
    low, high, power = 100, 10_000, 0.75
    low = min(low, length)
    count = max(low, min(int(length**power), high))
    return np.round(np.linspace(0, length - 1, count)).astype(int)


def image_stats(images: np.ndarray, sampled: bool = False) -> dict[str, list]:
    """Per-channel stats of (T, H, W, 3) uint8 RGB frames, scaled to [0, 1], each value of
    shape (3, 1, 1) (count: [frames sampled]); sampled: `images` are already the frames
    `sample_indices` picks."""
    sampled = images if sampled else images[sample_indices(len(images))]
    height, width = sampled.shape[1:3]
    if max(height, width) >= 300:  # LeRobot's auto_downsample_height_width
        step = int(width / 150) if width > height else int(height / 150)
        sampled = sampled[:, ::step, ::step]
    summary = _summary(sampled.reshape(-1, sampled.shape[-1]), len(sampled))
    return {name: (value / 255.0).reshape(-1, 1, 1).tolist() if name != "count"
            else value.tolist() for name, value in summary.items()}


def merge_stats(parts: Iterable[Stats]) -> Stats:
    """Combine stats of disjoint sets of frames; a feature missing from a part is skipped."""
    parts = list(parts)
    keys = list(dict.fromkeys(key for part in parts for key in part))
    merged: Stats = {}
    for key in keys:
        items = [part[key] for part in parts if key in part]
        counts = np.array([item["count"][0] for item in items], dtype=np.float64)
        means = np.array([item["mean"] for item in items], dtype=np.float64)
        stds = np.array([item["std"] for item in items], dtype=np.float64)
        weights = counts.reshape(-1, *([1] * (means.ndim - 1)))
        total = counts.sum()
        mean = (weights * means).sum(axis=0) / total
        # Pooled variance: within-part variance plus the spread of the part means.
        var = (weights * (stds**2 + (means - mean) ** 2)).sum(axis=0) / total
        out = {
            "min": np.min([item["min"] for item in items], axis=0).tolist(),
            "max": np.max([item["max"] for item in items], axis=0).tolist(),
            "mean": mean.tolist(),
            "std": np.sqrt(np.maximum(var, 0.0)).tolist(),
        }
        for q, name in zip(QUANTILES, QUANTILE_NAMES, strict=True):
            if all(name in item for item in items):
                values = np.array([item[name] for item in items], dtype=np.float64)
                out[name] = (values.min(axis=0) if q <= 0.5 else values.max(axis=0)).tolist()
        out["count"] = [int(total)]
        merged[key] = out
    return merged
