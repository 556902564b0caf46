"""The label-variation diagnostic (the paper's Fig. 5) of a relabelled dataset.

Nearby demonstration states: frames of two different demonstrations whose base stood at
nearly the same place (within ``radius_m`` and ``yaw_deg``), judged in a reference frame: the
simulator's true pose where the dataset has it (SIMULATION), else the map pose. For every such
pair the position gap is measured in three coordinate systems: raw odometry (each episode's
own odom frame), aligned odometry (odometry put in the map by the episode's first map pose
only, no later correction) and map coordinates (the relabelled ``observation.base_pose_map``).
A consistent frame gives small gaps. The labels of the same pairs are compared too: the
fraction whose commanded velocities differ by more than ``velocity_gap_m_s`` and whose
stop/move state (speed below ``stop_speed_m_s``) differs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mavp.data import Dataset
from mavp.data import features as F
from mavp.geometry import se2_compose, se2_inverse, wrap_angle

SCHEMA = "mavp.label_variation/1"


def _aligned_odometry(odom: np.ndarray, map_pose: np.ndarray) -> np.ndarray:
    """Odometry (T, 3) put in the map by the first frame's map pose only."""
    map_from_odom = se2_compose(map_pose[0], se2_inverse(odom[0]))
    return np.stack([se2_compose(map_from_odom, p) for p in odom])


def label_variation(data, every_n_frames: int = 5, radius_m: float = 0.05, yaw_deg: float = 10.0,
                    velocity_gap_m_s: float = 0.05, stop_speed_m_s: float = 0.01,
                    out_dir: str | Path | None = None) -> dict[str, Any]:
    """Fig. 5 figures of a relabelled dataset (needs ``observation.base_pose_map``); with
    ``out_dir``, writes label_variation.json and label_variation.png there."""
    ds = data if isinstance(data, Dataset) else Dataset(data)
    if F.BASE_POSE_MAP not in ds.vector_features:
        raise ValueError(f"{ds.root}: no {F.BASE_POSE_MAP}; relabel the dataset first (mavp relabel --map)")
    ref, coords, vel, ep_of = [], {"raw_odometry": [], "aligned_odometry": [], "map": []}, [], []
    reference = "simulator ground truth"
    for i in ds.episode_indices:
        ep = ds.episode(i)
        idx = np.arange(0, ep.length, every_n_frames)
        odom = ep.frames[F.ODOM_POSE].astype(float)
        mp = ep.frames[F.BASE_POSE_MAP].astype(float)
        gt = ds.ground_truth(i)
        if gt is None or F.GT_BASE_POSE not in gt:
            reference = "map pose"
            r = mp
        else:
            r = gt[F.GT_BASE_POSE].astype(float)
        ref.append(r[idx])
        coords["raw_odometry"].append(odom[idx])
        coords["aligned_odometry"].append(_aligned_odometry(odom, mp)[idx])
        coords["map"].append(mp[idx])
        vel.append(F.action_part(ep.frames, F.BASE_VELOCITY).astype(float)[idx])
        ep_of.append(np.full(len(idx), i))
    ref_a, vel_a, ep_a = np.concatenate(ref), np.concatenate(vel), np.concatenate(ep_of)
    d = np.linalg.norm(ref_a[:, None, :2] - ref_a[None, :, :2], axis=-1)
    dyaw = np.abs(wrap_angle(ref_a[:, None, 2] - ref_a[None, :, 2]))
    near = (d <= radius_m) & (dyaw <= np.radians(yaw_deg)) & (ep_a[:, None] != ep_a[None, :])
    a, b = np.nonzero(np.triu(near, 1))
    out: dict[str, Any] = {"schema": SCHEMA, "data": str(ds.root), "reference": reference, "pairs": int(len(a)),
                           "radius_m": radius_m, "yaw_deg": yaw_deg, "every_n_frames": every_n_frames,
                           "velocity_gap_m_s": velocity_gap_m_s, "stop_speed_m_s": stop_speed_m_s}
    gaps = {}
    # the true gap of the selected pairs (bounded by radius_m): the floor the others approach
    out["median_gap_reference_cm"] = float(np.median(d[a, b]) * 100) if len(a) else None
    for name, c in coords.items():
        c = np.concatenate(c)
        g = np.linalg.norm(c[a, :2] - c[b, :2], axis=1) if len(a) else np.zeros(0)
        gaps[name] = g
        out[f"median_gap_{name}_cm"] = float(np.median(g) * 100) if len(g) else None
    if len(a):
        dv = np.linalg.norm(vel_a[a] - vel_a[b], axis=1)
        stop_a = np.hypot(*vel_a[a, :2].T) < stop_speed_m_s
        stop_b = np.hypot(*vel_a[b, :2].T) < stop_speed_m_s
        out["velocity_label_differs_fraction"] = float(np.mean(dv > velocity_gap_m_s))
        out["stop_move_label_differs_fraction"] = float(np.mean(stop_a != stop_b))
    else:
        out["velocity_label_differs_fraction"] = out["stop_move_label_differs_fraction"] = None
    if out_dir is not None:
        import json

        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        od = Path(out_dir)
        od.mkdir(parents=True, exist_ok=True)
        (od / "label_variation.json").write_text(json.dumps(out, indent=2))
        fig, ax = plt.subplots(1, 2, figsize=(8, 3.2))
        names = list(gaps)
        ax[0].boxplot([gaps[n] * 100 for n in names], showfliers=False)
        ax[0].set_xticks(range(1, len(names) + 1), [n.replace("_", "\n") for n in names])
        ax[0].set_ylabel("position gap of nearby states (cm)")
        if out["median_gap_reference_cm"] is not None:
            ax[0].axhline(out["median_gap_reference_cm"], color="grey", ls="--", lw=0.8,
                          label=f"{reference} (median)")
            ax[0].legend(fontsize=8)
        fr = [out["velocity_label_differs_fraction"] or 0.0, out["stop_move_label_differs_fraction"] or 0.0]
        ax[1].bar(["velocity differs", "stop/move differs"], fr)
        ax[1].set_ylim(0, 1)
        ax[1].set_ylabel(f"fraction of {len(a)} nearby pairs")
        fig.tight_layout()
        fig.savefig(od / "label_variation.png", dpi=120)
        plt.close(fig)
    return out
