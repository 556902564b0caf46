"""Open-loop replay: a trained policy fed the recorded frames of one episode, its chunks set
beside the episode's own action labels.

A policy that fails in closed loop either cannot fit the demonstrations (its chunks on their
own frames are wrong: capacity, budget or labels) or fits them and drifts off them once its own
actions choose the frames (compounding error). Replaying the recorded frames tells the two
apart. Every ``every``-th frame t: the policy's chunk from frame t (no temporal ensembling, the
history of earlier frames for policies with several observation steps) and the label chunk
that training would ask for at t (``per_frame_actions`` / ``target_chunk``), both in physical
units. Per action part (base, torso, arm, gripper), the mean absolute error of the chunk and
the **motion** over the chunk (last step minus first, summed over the part's dimensions):
a policy that underfits predicts less motion than the labels (it keeps still where the demo
moves). A simulated episode (its ``steps_done`` ground truth, or that of the recording a
relabelled dataset was derived from) also gets the figures per task step: the step each
replayed frame was working on.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mavp.data import features as F
from mavp.geometry import wrap_angle
from mavp.policy.variants import ACTION_PARTS, per_frame_actions, target_chunk

SCHEMA = "mavp.replay/1"


def replay(run: str | Path, dataset, episode: int, every: int = 5, checkpoint: str | Path | None = None) -> dict:
    """Replay episode ``episode`` of ``dataset`` (a ``mavp.data.Dataset`` holding the features
    the run's variant reads) through the policy of training run ``run``.

    Returns ``{"schema", "run", "variant", "episode", "every", "chunk", "frames": [t, ...],
    "parts": {part: {"mae": [...], "motion_pred": [...], "motion_label": [...]}},
    "summary": {"frames", part: {"mae", "motion_pred", "motion_label", "motion_ratio"}},
    "by_step": {step name: like "summary"}}``: per replayed
    frame, the chunk's mean absolute error (angles wrapped) and the summed absolute motion over
    the chunk of prediction and label (last step minus first; for base velocities, the distance
    they drive over the chunk); ``motion_ratio`` = mean predicted / mean label motion
    (1: moves as the demo does; near 0: keeps still)."""
    from mavp.policy import load_policy

    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    if episode not in dataset.episode_indices:
        raise ValueError(f"episode {episode} is not in {getattr(dataset, 'root', 'the dataset')}; "
                         f"it has {list(dataset.episode_indices)}")
    pol = load_policy(run, checkpoint=checkpoint)
    spec = pol.spec
    ep = dataset.episode(episode)
    frames = ep.frames
    labels = per_frame_actions(frames, spec)
    T, H = len(labels), pol.chunk_size
    images = {c: dataset.images(episode, c, size=pol.image_size) for c in pol.cameras}
    pose_key = spec.pose_input_key
    angle = np.zeros(labels.shape[1], bool)
    angle[list(spec.action_angle_dims)] = True

    def obs(t: int) -> dict:
        return {"images": {c: images[c][t] for c in pol.cameras}, "state": frames[F.STATE][t],
                "base_pose": None if pose_key is None else frames[pose_key][t].astype(float)}

    fps = float(dataset.fps)
    picks = list(range(0, T, every))
    parts = {name: {"mae": [], "motion_pred": [], "motion_label": []} for name in ACTION_PARTS}
    for t in picks:
        pol.reset(seed=t)
        for s in range(max(0, t - pol.n_obs_steps + 1), t):
            pol.observe(obs(s))
        chunk = pol.predict(obs(t))
        pred = np.zeros((H, labels.shape[1]), labels.dtype)
        for name, sl in ACTION_PARTS.items():
            pred[:, sl] = chunk[name]
        label = target_chunk(labels, t, H)
        diff = pred - label
        diff[:, angle] = wrap_angle(diff[:, angle])
        for name, sl in ACTION_PARTS.items():
            d = np.abs(diff[:, sl])
            if name == "base" and not spec.base_is_pose:  # velocities: the distance they drive
                move_p, move_l = pred[:, sl].sum(0) / fps, label[:, sl].sum(0) / fps
            else:
                move_p, move_l = pred[-1, sl] - pred[0, sl], label[-1, sl] - label[0, sl]
                a = angle[sl]
                move_p[a], move_l[a] = wrap_angle(move_p[a]), wrap_angle(move_l[a])
            parts[name]["mae"].append(float(d.mean()))
            parts[name]["motion_pred"].append(float(np.abs(move_p).sum()))
            parts[name]["motion_label"].append(float(np.abs(move_l).sum()))
    summary = _summary(parts, np.ones(len(picks), bool))
    by_step = {}
    steps_done = _steps_done(dataset, episode, frames)
    if steps_done is not None:
        done = steps_done[picks] > 0.5
        working = np.where(done.all(1), done.shape[1], np.argmin(done, axis=1))  # first undone step
        names = _step_names(dataset, done.shape[1])
        by_step = {names[k]: _summary(parts, working == k) for k in np.unique(working)}
    return {"schema": SCHEMA, "run": str(Path(run).resolve()), "variant": pol.variant, "policy": pol.policy,
            "step_trained": pol.step_trained, "dataset": str(getattr(dataset, "root", "")), "episode": int(episode),
            "every": int(every), "chunk": int(H), "fps": fps, "frames": picks,
            "base_units": "m, m, rad (targets)" if spec.base_is_pose else "m/s, m/s, rad/s (velocity)",
            "parts": parts, "summary": summary, "by_step": by_step}


def _summary(parts: dict, sel: np.ndarray) -> dict:
    out = {"frames": int(sel.sum())}
    for name, p in parts.items():
        mp, ml = float(np.mean(np.asarray(p["motion_pred"])[sel])), float(np.mean(np.asarray(p["motion_label"])[sel]))
        out[name] = {"mae": float(np.mean(np.asarray(p["mae"])[sel])), "motion_pred": mp, "motion_label": ml,
                     "motion_ratio": mp / ml if ml > 1e-9 else None}
    return out


def _steps_done(dataset, episode: int, frames: dict) -> np.ndarray | None:
    """(T, n_steps) task-step ground truth of the episode: in its frames, its ground-truth file
    (``Dataset.ground_truth``), or that of the recording it was relabelled from
    (meta/mavp/derived_from.json); None where there is none (not simulated)."""
    n = len(frames[F.STATE])

    def of(ds, index: int) -> np.ndarray | None:
        gt = ds.ground_truth(index) if hasattr(ds, "ground_truth") else None
        got = None if gt is None else gt.get(F.GT_STEPS_DONE)
        return None if got is None or len(got) != n else np.asarray(got)

    if F.GT_STEPS_DONE in frames:
        return np.asarray(frames[F.GT_STEPS_DONE])
    own = of(dataset, episode)
    if own is not None:
        return own
    src = dataset.mavp_meta("derived_from") if hasattr(dataset, "mavp_meta") else None
    if not src or not Path(src.get("path", "")).is_dir():
        return None
    from mavp.data import Dataset, DatasetError

    try:
        source = Dataset(src["path"])
        eps = src.get("episodes") or source.episode_indices
        return of(source, eps[episode] if episode < len(eps) else episode)
    except (DatasetError, OSError, IndexError, KeyError, ValueError):
        return None


def _step_names(dataset, n: int) -> list[str]:
    """The task's step names from a simulated recording's meta/mavp/sim.json (else "step k"),
    and "done" after the last."""
    sim = dataset.mavp_meta("sim") if hasattr(dataset, "mavp_meta") else None
    steps = [s.get("name") for s in (sim or {}).get("steps", [])]
    names = steps if len(steps) == n and all(steps) else [f"step {k}" for k in range(n)]
    return [*names, "done"]


def plot_replay(result: dict, path: str | Path) -> None:
    """Per action part: predicted and label motion over the chunk, and the chunk's error,
    along the episode's time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["parts"])
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.1 * len(names)), sharex=True)
    t = np.asarray(result["frames"]) / result["fps"]
    for ax, name in zip(axes, names, strict=True):
        p, s = result["parts"][name], result["summary"][name]
        ax.plot(t, p["motion_label"], color="k", lw=1.2, label="label motion over the chunk")
        ax.plot(t, p["motion_pred"], color="tab:blue", lw=1.2, label="predicted motion over the chunk")
        ax.plot(t, p["mae"], color="tab:red", lw=1.0, ls="--", label="chunk mean abs error")
        ratio = "-" if s["motion_ratio"] is None else f"{s['motion_ratio']:.2f}"
        ax.set_ylabel(name)
        ax.set_title(f"{name}: motion ratio {ratio}, mae {s['mae']:.3g}", fontsize=8, loc="left")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("episode time (s)")
    fig.suptitle(f"open-loop replay: {result['policy']} {result['variant']} ({result['step_trained']} steps), "
                 f"episode {result['episode']}; base in {result['base_units']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_replay(result: dict, out: str | Path) -> Path:
    """OUT/replay.json and OUT/replay.png; returns OUT."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "replay.json").write_text(json.dumps(result, indent=1))
    plot_replay(result, out / "replay.png")
    return out
