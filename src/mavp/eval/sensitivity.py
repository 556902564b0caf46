"""Offline pose-input sensitivity (paper Fig. 8, part of Q4).

Holding the recorded images and proprioception of dataset frames fixed, perturb only the
map-frame pose input with Gaussian noise at the Q4 levels and measure how far each checkpoint's
predicted base target at a fixed horizon moves from its own unperturbed prediction: planar
displacement dp (cm) and wrapped yaw change dpsi (deg). Every checkpoint sees identical frames
and identical perturbation samples. A policy that reads the pose as "where am I" should move its
target less than the noise; one that copies the pose into the target moves it with the noise.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mavp.control.runtime import POSE_NOISE_LEVELS
from mavp.geometry import wrap_angle

HORIZON_S = 0.267  # the paper's nominal horizon


def sample_frames(dataset, count: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """(episode, frame) pairs drawn uniformly over the dataset's frames."""
    eps = list(dataset.episode_indices)
    lengths = np.array([dataset.length(i) for i in eps])
    flat = rng.choice(int(lengths.sum()), size=min(count, int(lengths.sum())), replace=False)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    out = []
    for f in np.sort(flat):
        k = int(np.searchsorted(starts, f, side="right") - 1)
        out.append((eps[k], int(f - starts[k])))
    return out


def pose_sensitivity(runs: dict[str, str | Path], dataset, frames: int = 32, samples: int = 4, seed: int = 0,
                     levels=("low", "medium", "high")) -> dict:
    """{"levels": [...], "horizon_step": k, "runs": {name: {level: {"dp_cm_mean", "dpsi_deg_mean", "n"}}}}.

    ``runs``: name -> training run of a pose-input map-pose variant; ``dataset``: a relabelled
    ``mavp.data.Dataset`` (its recorded frames are the fixed observations)."""
    from mavp.data import features as F
    from mavp.policy import load_policy

    rng = np.random.default_rng(seed)
    picks = sample_frames(dataset, frames, rng)
    noise = rng.standard_normal((len(picks), samples, 3))  # shared by every run and level
    policies = {name: load_policy(run) for name, run in runs.items()}
    for name, pol in policies.items():
        if not (pol.spec.has_pose_input and pol.spec.base_is_pose):
            raise ValueError(f"{name}: pose sensitivity needs a variant with pose input and pose targets, "
                             f"got {pol.variant!r}")
    fps = float(dataset.fps)
    k = max(0, int(round(HORIZON_S * fps)) - 1)
    cams = sorted({c for p in policies.values() for c in p.cameras})
    by_ep: dict[int, list[int]] = {}
    for e, f in picks:
        by_ep.setdefault(e, []).append(f)
    obs = []
    for e, fs in by_ep.items():
        ep = dataset.episode(e)
        imgs = {c: dataset.images(e, c, frames=np.array(fs)) for c in cams}
        for j, f in enumerate(fs):
            obs.append({"images": {c: imgs[c][j] for c in cams}, "state": ep.frames[F.STATE][f],
                        "base_pose": ep.frames[F.BASE_POSE_MAP][f].astype(float)})
    result = {"levels": list(levels), "horizon_step": k, "horizon_s": (k + 1) / fps, "frames": len(obs),
              "samples_per_frame": samples, "runs": {}}
    for name, pol in policies.items():
        rows = {}
        for level in levels:
            s_xy, s_yaw = POSE_NOISE_LEVELS[level]
            dps, dpsis = [], []
            for i, o in enumerate(obs):
                pol.reset()
                ref = pol.predict(o)["base"][min(k, pol.chunk_size - 1)]
                for s in range(samples):
                    pose = o["base_pose"] + noise[i, s] * np.array([s_xy, s_xy, s_yaw])
                    pose[2] = wrap_angle(pose[2])
                    pol.reset()
                    got = pol.predict(o | {"base_pose": pose})["base"][min(k, pol.chunk_size - 1)]
                    dps.append(100 * float(np.hypot(*(got[:2] - ref[:2]))))
                    dpsis.append(float(np.degrees(abs(wrap_angle(got[2] - ref[2])))))
            rows[level] = {"dp_cm_mean": float(np.mean(dps)), "dpsi_deg_mean": float(np.mean(dpsis)), "n": len(dps),
                           "noise_cm": 100 * s_xy, "noise_deg": float(np.degrees(s_yaw))}
        result["runs"][name] = rows
    return result


def plot_sensitivity(results: dict[str, dict], path: str | Path) -> None:
    """results: title (e.g. a task) -> ``pose_sensitivity`` output; one row of two panels each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 2, figsize=(8, 3 * len(results)), squeeze=False)
    for row, (title, res) in zip(axes, results.items(), strict=True):
        for name, rows in res["runs"].items():
            x = [rows[lv]["noise_cm"] for lv in res["levels"]]
            row[0].plot(x, [rows[lv]["dp_cm_mean"] for lv in res["levels"]], "o-", label=name)
            row[1].plot(x, [rows[lv]["dpsi_deg_mean"] for lv in res["levels"]], "o-", label=name)
        row[0].set_ylabel("mean target change dp (cm)")
        row[1].set_ylabel("mean target change dpsi (deg)")
        for ax in row:
            ax.set_xlabel("pose-input noise sigma_xy (cm)")
            ax.set_title(title, fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle(f"offline pose sensitivity at {res['horizon_s']:.2f} s (Fig. 8)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(results: dict[str, dict], out: str | Path) -> None:
    out = Path(out)
    (out / "pose_sensitivity.json").write_text(json.dumps(results, indent=2))
    plot_sensitivity(results, out / "pose_sensitivity.png")
