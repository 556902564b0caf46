"""Per-feature statistics of vector features (LeRobot's stats.json layout).

Each feature maps to {"min", "max", "mean", "std": lists of D floats, "count": [N]}. Episodes
are summarised once (`compute_stats`) and summaries are combined exactly (`merge_stats`,
pooled mean and variance), so the dataset's stats are updated at each commit without
rereading earlier episodes.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

Stats = dict[str, dict[str, list[float] | list[int]]]


def compute_stats(frames: Mapping[str, np.ndarray]) -> Stats:
    """Stats of each (T, D) array in `frames` (T >= 1), computed in float64."""
    stats: Stats = {}
    for key, values in frames.items():
        x = np.asarray(values, dtype=np.float64)
        if x.ndim == 1:
            x = x[:, None]
        stats[key] = {
            "min": x.min(axis=0).tolist(),
            "max": x.max(axis=0).tolist(),
            "mean": x.mean(axis=0).tolist(),
            "std": x.std(axis=0).tolist(),
            "count": [int(x.shape[0])],
        }
    return stats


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
        total = counts.sum()
        mean = (counts[:, None] * means).sum(axis=0) / total
        # Pooled variance: within-part variance plus the spread of the part means.
        var = (counts[:, None] * (stds**2 + (means - mean) ** 2)).sum(axis=0) / total
        merged[key] = {
            "min": np.min([item["min"] for item in items], axis=0).tolist(),
            "max": np.max([item["max"] for item in items], axis=0).tolist(),
            "mean": mean.tolist(),
            "std": np.sqrt(np.maximum(var, 0.0)).tolist(),
            "count": [int(total)],
        }
    return merged
