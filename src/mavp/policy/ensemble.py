"""Temporal ensembling of overlapping action chunks (ACT, Zhao et al. 2023, Sec. III-C).

The policy is queried every control step; the action executed at step t averages every
chunk prediction made so far that covers t, with weights w_i = exp(-m * i), where i = 0 is
the oldest of those predictions. Angle dimensions (a yaw target) are averaged as unit
vectors so that predictions on both sides of +-pi do not cancel out.

``newest_dims`` take the newest prediction instead of the average: an action that is relative to
where the robot is now (a body-frame base velocity) goes stale as the robot moves, where an
absolute target (a joint position, a map-frame pose) does not, so averaging it with predictions
made up to a chunk ago delays every correction by that much.
"""

from __future__ import annotations

import numpy as np

from mavp.policy.variants import ACTION_PARTS


class TemporalEnsembler:
    """``update(chunk)`` with a (H, D) chunk predicted at the current step -> (D,) action."""

    def __init__(self, m: float, chunk_size: int, angle_dims: tuple[int, ...] = (),
                 newest_dims: tuple[int, ...] = ()):
        if m < 0:
            raise ValueError(f"temporal ensembling weight m must be >= 0, got {m}")
        self.m, self.chunk_size, self.angle_dims = float(m), int(chunk_size), tuple(angle_dims)
        self.newest_dims = tuple(newest_dims)
        self.reset()

    def reset(self) -> None:
        self._chunks: list[tuple[int, np.ndarray]] = []  # (step predicted at, (H, D)), oldest first
        self._step = 0

    def update(self, chunk: np.ndarray) -> np.ndarray:
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[0] != self.chunk_size:
            raise ValueError(f"chunk must be ({self.chunk_size}, D), got {chunk.shape}")
        if any(not 0 <= d < chunk.shape[1] for d in self.newest_dims):
            raise ValueError(f"newest_dims {list(self.newest_dims)} out of range for chunks of {chunk.shape[1]} dims")
        t = self._step
        self._chunks = [(s, c) for s, c in self._chunks if t - s < self.chunk_size]
        self._chunks.append((t, chunk))
        self._step += 1
        preds = np.stack([c[t - s] for s, c in self._chunks])        # (n, D), oldest first
        w = np.exp(-self.m * np.arange(len(preds)))
        w = w / w.sum()
        out = w @ preds
        for d in self.angle_dims:
            out[d] = np.arctan2(w @ np.sin(preds[:, d]), w @ np.cos(preds[:, d]))
        out[list(self.newest_dims)] = preds[-1, list(self.newest_dims)]
        return out


def check_ensemble_newest(parts, ensembled: bool) -> tuple[str, ...]:
    """``parts`` (action part names, or a comma-separated string) as a tuple, each once; a
    ValueError for a name ``ACTION_PARTS`` lacks, or for parts without temporal ensembling."""
    if isinstance(parts, str):
        parts = [p.strip() for p in parts.split(",") if p.strip()]
    parts = tuple(dict.fromkeys(parts or ()))
    unknown = [p for p in parts if p not in ACTION_PARTS]
    if unknown:
        raise ValueError(f"ensemble_newest: unknown action parts {unknown}; choose from {list(ACTION_PARTS)}")
    if parts and not ensembled:
        raise ValueError("ensemble_newest needs temporal ensembling (temporal_ensemble / --temporal-ensemble)")
    return parts
