"""Temporal ensembling of overlapping action chunks (ACT, Zhao et al. 2023, Sec. III-C).

The policy is queried every control step; the action executed at step t averages every
chunk prediction made so far that covers t, with weights w_i = exp(-m * i), where i = 0 is
the oldest of those predictions. Angle dimensions (a yaw target) are averaged as unit
vectors so that predictions on both sides of +-pi do not cancel out.
"""

from __future__ import annotations

import numpy as np


class TemporalEnsembler:
    """``update(chunk)`` with a (H, D) chunk predicted at the current step -> (D,) action."""

    def __init__(self, m: float, chunk_size: int, angle_dims: tuple[int, ...] = ()):
        if m < 0:
            raise ValueError(f"temporal ensembling weight m must be >= 0, got {m}")
        self.m, self.chunk_size, self.angle_dims = float(m), int(chunk_size), tuple(angle_dims)
        self.reset()

    def reset(self) -> None:
        self._chunks: list[tuple[int, np.ndarray]] = []  # (step predicted at, (H, D)), oldest first
        self._step = 0

    def update(self, chunk: np.ndarray) -> np.ndarray:
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[0] != self.chunk_size:
            raise ValueError(f"chunk must be ({self.chunk_size}, D), got {chunk.shape}")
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
        return out
