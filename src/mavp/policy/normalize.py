"""Per-dimension normalisation with statistics in a JSON file beside the checkpoint.

Each named feature (``state``, ``pose``, ``action``) is a physical vector (..., D). Linear
dimensions become (x - mean) / std; angle dimensions (yaw) become the pair (cos, sin), placed
where the angle was, so an encoded pose (x, y, yaw) is (x', y', cos, sin). Decoding inverts
both, with yaw = atan2(sin, cos) wrapped to (-pi, pi].

Statistics are computed once from the training split in float64 and stored as JSON numbers,
which Python writes and reads back bit-exactly.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mavp import geometry

STATS_SCHEMA = "mavp.policy_stats/1"


def wrap_angle(a):
    """Wrap radians to (-pi, pi]: ``mavp.geometry.wrap_angle``, extended to torch tensors."""
    if not isinstance(a, torch.Tensor):
        return geometry.wrap_angle(a)
    wrapped = math.pi - torch.remainder(math.pi - a, 2.0 * math.pi)
    return torch.where(wrapped <= -math.pi, wrapped + 2.0 * math.pi, wrapped)


@dataclass(frozen=True)
class FeatureStats:
    """mean/std per physical dimension; angle dims carry mean 0, std 1 (unused)."""

    mean: tuple[float, ...]
    std: tuple[float, ...]
    angle_dims: tuple[int, ...] = ()

    @property
    def dim(self) -> int:
        return len(self.mean)

    @property
    def encoded_dim(self) -> int:
        return self.dim + len(self.angle_dims)

    @classmethod
    def compute(cls, values: np.ndarray, angle_dims=(), min_std: float = 1e-2) -> FeatureStats:
        """Stats of (N, D) samples. std is floored at ``min_std`` (in the feature's units) so
        that a dimension constant in the demos does not blow up a slightly different input."""
        v = np.asarray(values, dtype=np.float64)
        if v.ndim != 2 or len(v) == 0:
            raise ValueError(f"need (N, D) samples with N > 0, got shape {v.shape}")
        if not np.isfinite(v).all():
            raise ValueError("statistics input contains NaN or inf")
        mean, std = v.mean(axis=0), np.maximum(v.std(axis=0), min_std)
        for d in angle_dims:
            mean[d], std[d] = 0.0, 1.0
        return cls(tuple(float(x) for x in mean), tuple(float(x) for x in std),
                   tuple(int(d) for d in angle_dims))

    def to_json(self) -> dict:
        return {"mean": list(self.mean), "std": list(self.std),
                "angle_dims": list(self.angle_dims)}

    @classmethod
    def from_json(cls, d: dict) -> FeatureStats:
        return cls(tuple(float(x) for x in d["mean"]), tuple(float(x) for x in d["std"]),
                   tuple(int(x) for x in d.get("angle_dims", ())))


class Normalizer:
    """Encodes physical feature vectors for the network and decodes its outputs.

    ``encode(name, x)``: (..., D) physical -> (..., D + n_angles) normalised, float32.
    ``decode(name, y)``: the inverse. Both accept numpy arrays or torch tensors.
    """

    def __init__(self, stats: dict[str, FeatureStats]):
        self.stats = dict(stats)
        self._plans = {name: self._plan(s) for name, s in self.stats.items()}

    @staticmethod
    def _plan(s: FeatureStats):
        # For each physical dim: (kind, encoded index); angle dims take two encoded slots.
        plan, j = [], 0
        for d in range(s.dim):
            plan.append(("angle" if d in s.angle_dims else "linear", j))
            j += 2 if d in s.angle_dims else 1
        return plan

    def __contains__(self, name: str) -> bool:
        return name in self.stats

    def encoded_dim(self, name: str) -> int:
        return self.stats[name].encoded_dim

    def encode(self, name: str, x):
        s, lib = self.stats[name], _lib(x)
        if x.shape[-1] != s.dim:
            raise ValueError(f"{name}: expected last dim {s.dim}, got shape {tuple(x.shape)}")
        cols = []
        for d, (kind, _) in enumerate(self._plans[name]):
            v = x[..., d]
            if kind == "angle":
                cols += [lib.cos(v), lib.sin(v)]
            else:
                cols.append((v - s.mean[d]) / s.std[d])
        return _stack(cols, lib).astype(np.float32) if lib is np else _stack(cols, lib).float()

    def decode(self, name: str, y):
        s, lib = self.stats[name], _lib(y)
        if y.shape[-1] != s.encoded_dim:
            raise ValueError(f"{name}: expected last dim {s.encoded_dim}, "
                             f"got shape {tuple(y.shape)}")
        cols = []
        for d, (kind, j) in enumerate(self._plans[name]):
            if kind == "angle":
                cols.append(wrap_angle(_atan2(y[..., j + 1], y[..., j], lib)))
            else:
                cols.append(y[..., j] * s.std[d] + s.mean[d])
        return _stack(cols, lib)

    def to_json(self) -> dict:
        return {"schema": STATS_SCHEMA,
                "features": {n: s.to_json() for n, s in self.stats.items()}}

    @classmethod
    def from_json(cls, d: dict) -> Normalizer:
        if d.get("schema") != STATS_SCHEMA:
            raise ValueError(f"not normalisation statistics ({STATS_SCHEMA}): "
                             f"schema {d.get('schema')!r}")
        return cls({n: FeatureStats.from_json(s) for n, s in d["features"].items()})

    def save(self, path: Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_json(), indent=1))
        return path

    @classmethod
    def load(cls, path: Path) -> Normalizer:
        return cls.from_json(json.loads(Path(path).read_text()))


def _lib(x):
    return torch if isinstance(x, torch.Tensor) else np


def _stack(cols, lib):
    return lib.stack(cols, **({"dim": -1} if lib is torch else {"axis": -1}))


def _atan2(a, b, lib):
    return torch.atan2(a, b) if lib is torch else np.arctan2(a, b)
