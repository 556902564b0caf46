"""`mavp dataset info`: a summary of a dataset (docs/contract.md, `mavp.dataset_info/1`).

Works on a dataset being recorded or whose recorder was killed: episodes are those
committed whose files read; what a recorder left half-done is listed under "incomplete".
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mavp.data.layout import find_leftovers, staged_dirs, writer_active
from mavp.data.reader import Dataset

SCHEMA = "mavp.dataset_info/1"


def dataset_info(root: str | Path) -> dict[str, Any]:
    """The `mavp.dataset_info/1` summary of the dataset at `root` (raises DatasetError where
    meta/ itself cannot be read)."""
    root = Path(root)
    dataset = Dataset(root)
    committed = set(dataset.unreadable) | set(dataset.episode_indices)
    incomplete = []
    readable = []
    for index in sorted(committed):
        reason = dataset.check_episode(index)
        if reason is None:
            readable.append(index)
        else:
            incomplete.append({"episode": index, "reason": f"unreadable: {reason}"})

    # What an unfinished commit or a staging worker left: episodes after the last committed.
    next_index = max(committed, default=-1) + 1
    named = {path.relative_to(root).as_posix() for index in committed
             for path in _episode_paths(dataset, index)}
    leftovers = find_leftovers(root, named, committed)
    staged = staged_dirs(root)
    if leftovers or staged or dataset.grown_files:
        reason = "recording in progress" if writer_active(root) else "recording interrupted"
        for k in range(max(1, len(staged))):
            incomplete.append({"episode": next_index + k, "reason": reason})

    fps = dataset.fps
    per_episode = [
        {"index": i, "frames": dataset.length(i), "success": dataset.success(i),
         "duration_s": dataset.length(i) / fps, "task": dataset.task(i)}
        for i in readable
    ]
    frames = sum(item["frames"] for item in per_episode)
    successes = sum(item["success"] for item in per_episode)
    return {
        "schema": SCHEMA,
        "path": str(root),
        "format": "lerobot-v3",
        "episodes": len(readable),
        "frames": frames,
        "fps": fps,
        "duration_s": frames / fps,
        "tasks": dataset.tasks,
        "cameras": dataset.cameras,
        "camera_info": {cam: {"width": w, "height": h}
                        for cam, (h, w) in dataset.camera_shapes.items()},
        "successes": successes,
        "success_rate": successes / len(readable) if readable else 0.0,
        "incomplete": incomplete,
        "per_episode": per_episode,
        "has_ground_truth": bool(readable) and all(dataset.has_ground_truth(i) for i in readable),
        "checksums": dataset.checksummed,
        "file_check": dataset.file_check,
        "foreign_size_columns": dataset.foreign_size_columns,
        "map": dataset.mavp_meta("map"),
        "localisation_noise": dataset.mavp_meta("localisation_noise"),
    }


def _episode_paths(dataset: Dataset, index: int) -> list[Path]:
    names = ["data", *dataset.cameras]
    if dataset.has_ground_truth(index):
        names.append("ground_truth")
    return [dataset.file_path(index, name) for name in names]


def format_dataset_info(d: dict[str, Any]) -> str:
    """A human-readable rendering of a `dataset_info` dict."""
    lines = [
        f"dataset   {d['path']}  ({d['format']})",
        f"episodes  {d['episodes']}  ({d['frames']} frames, {d['duration_s']:.1f} s at "
        f"{d['fps']:g} fps)",
        f"success   {d['successes']}/{d['episodes']}  ({100 * d['success_rate']:.1f}%)",
        f"tasks     {', '.join(d['tasks']) or '-'}",
        "cameras   " + ", ".join(
            f"{cam} {info['width']}x{info['height']}" for cam, info in d["camera_info"].items()
        ),
        f"ground truth  {'yes' if d['has_ground_truth'] else 'no'}",
    ]
    check = d.get("file_check", "sha256" if d.get("checksums", True) else "size")
    if check == "size":
        lines.append("checksums none (format 1): files are size-checked only; record them with "
                     f"'mavp dataset verify {d['path']} --stamp'")
    elif check == "structure":
        lines.append("checksums none (written by another tool): files are checked by their "
                     "structure only (whole parquet and MP4 files, rows and frames per episode); "
                     f"record them with 'mavp dataset verify {d['path']} --stamp'")
    stale = d.get("foreign_size_columns") or []
    if stale:
        lines.append(f"note      the episodes table keeps mavp's size_bytes columns ({stale[0]} and "
                     f"{len(stale) - 1} more) from the dataset it was made from: another tool "
                     "rewrote the files, so they are not used")
    if d.get("map"):
        lines.append(f"map       {d['map'].get('path', '?')}  sha256 {d['map'].get('sha256', '?')}")
    noise = d.get("localisation_noise")
    if noise:
        lines.append("loc noise " + ", ".join(f"{k} {v}" for k, v in noise.items()))
    if d["incomplete"]:
        lines.append("incomplete:")
        lines += [f"  episode {item['episode']}: {item['reason']}" for item in d["incomplete"]]
    if d["per_episode"]:
        lines.append("  index  frames  duration_s  success  task")
        lines += [f"  {e['index']:5d}  {e['frames']:6d}  {e['duration_s']:10.1f}  "
                  f"{'yes' if e['success'] else 'no':>7}  {e.get('task', '')}"
                  for e in d["per_episode"]]
    return "\n".join(lines)
