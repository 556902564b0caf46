"""The contents of meta/: info.json, tasks.parquet, the episodes table and stats.json.

info.json follows LeRobot v3 (codebase_version "v3.0", path templates, features with video
info); mavp adds a "mavp" section and, per episode, columns for success, file sizes (so a
truncated file is found without decoding it) and the writer's `extra` dict.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa

from mavp.data.errors import DatasetError
from mavp.data.features import image_key
from mavp.data.layout import (
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    DATA_PATH,
    GROUND_TRUTH_PATH,
    VIDEO_PATH,
    chunk_and_file,
    data_relpath,
    ground_truth_relpath,
    video_relpath,
)
from mavp.data.staging import EpisodeSpec
from mavp.data.stats import Stats
from mavp.data.video import VideoConfig

FORMAT_VERSION = 1
STAT_NAMES = ("min", "max", "mean", "std")
_INDEX_FEATURES = {
    "timestamp": {"dtype": "float64", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


def build_info(spec: EpisodeSpec, robot_type: str, total_episodes: int, total_frames: int,
               total_tasks: int) -> dict[str, Any]:
    features: dict[str, Any] = {}
    for camera, (height, width) in spec.cameras.items():
        features[image_key(camera)] = {
            "dtype": "video",
            "shape": [height, width, 3],
            "names": ["height", "width", "channels"],
            "info": {"video.height": height, "video.width": width, "video.fps": spec.fps,
                     **spec.video[camera].to_info()},
        }
    for key, (dim, names) in spec.vector_features.items():
        features[key] = {"dtype": "float32", "shape": [dim], "names": list(names)}
    features.update(_INDEX_FEATURES)
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": total_episodes,
        "total_frames": total_frames,
        "total_tasks": total_tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": spec.fps,
        "splits": {"train": f"0:{total_episodes}"} if total_episodes else {},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features,
        "mavp": {
            "format_version": FORMAT_VERSION,
            "one_episode_per_file": True,
            "cameras": list(spec.cameras),
            "ground_truth_path": GROUND_TRUTH_PATH,
        },
    }


def spec_from_info(info: Mapping[str, Any], path: Path) -> EpisodeSpec:
    """The episode spec that info.json describes; a malformed info.json is a DatasetError."""
    try:
        if info["codebase_version"] != CODEBASE_VERSION:
            raise DatasetError(f"{path}: codebase_version {info['codebase_version']!r}, "
                               f"this reader reads {CODEBASE_VERSION!r}")
        features = info["features"]
        cameras, video, vectors = {}, {}, {}
        for key, feature in features.items():
            if feature["dtype"] == "video":
                camera = key.removeprefix("observation.images.")
                height, width, _ = feature["shape"]
                cameras[camera] = (int(height), int(width))
                video[camera] = VideoConfig.from_info(feature.get("info", {}))
            elif key not in _INDEX_FEATURES and feature["dtype"] == "float32":
                (dim,) = feature["shape"]
                vectors[key] = (int(dim), list(feature.get("names") or []))
        return EpisodeSpec(fps=float(info["fps"]), cameras=cameras, vector_features=vectors,
                           video=video)
    except DatasetError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise DatasetError(f"{path}: not a valid LeRobot v3 info.json ({type(e).__name__}: {e})"
                           ) from None


# --- tasks ----------------------------------------------------------------------------------

def tasks_table(tasks: list[str]) -> pa.Table:
    """task_index and task; the pandas metadata makes `task` the index, as LeRobot reads it."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                      "task": pa.array(tasks, pa.string())})
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def tasks_from_table(table: pa.Table, path: Path) -> list[str]:
    if not {"task_index", "task"} <= set(table.column_names):
        raise DatasetError(f"{path}: needs columns task_index and task")
    pairs = sorted(zip(table.column("task_index").to_pylist(), table.column("task").to_pylist(),
                       strict=True))
    if [i for i, _ in pairs] != list(range(len(pairs))):
        raise DatasetError(f"{path}: task_index must run 0..{len(pairs) - 1}")
    return [task for _, task in pairs]


# --- episodes -------------------------------------------------------------------------------

def episodes_schema(spec: EpisodeSpec) -> pa.Schema:
    fields = [
        ("episode_index", pa.int64()), ("tasks", pa.list_(pa.string())), ("length", pa.int64()),
        ("data/chunk_index", pa.int64()), ("data/file_index", pa.int64()),
        ("dataset_from_index", pa.int64()), ("dataset_to_index", pa.int64()),
    ]
    for camera in spec.cameras:
        prefix = f"videos/{image_key(camera)}"
        fields += [(f"{prefix}/chunk_index", pa.int64()), (f"{prefix}/file_index", pa.int64()),
                   (f"{prefix}/from_timestamp", pa.float64()),
                   (f"{prefix}/to_timestamp", pa.float64())]
    fields += [("meta/episodes/chunk_index", pa.int64()), ("meta/episodes/file_index", pa.int64())]
    for key in spec.vector_features:
        fields += [(f"stats/{key}/{name}", pa.list_(pa.float64())) for name in STAT_NAMES]
        fields.append((f"stats/{key}/count", pa.list_(pa.int64())))
    fields += [("success", pa.bool_()), ("data/size_bytes", pa.int64())]
    fields += [(f"videos/{image_key(camera)}/size_bytes", pa.int64()) for camera in spec.cameras]
    fields += [("mavp/ground_truth/size_bytes", pa.int64()), ("mavp/extra", pa.string())]
    return pa.schema(fields)


def episode_row(spec: EpisodeSpec, episode_index: int, task: str, length: int, from_index: int,
                success: bool, stats: Stats, sizes: Mapping[str, int | None],
                extra: Mapping[str, Any]) -> dict[str, Any]:
    """One row of the episodes table. sizes: bytes of "data", each camera, "ground_truth"."""
    chunk, file = chunk_and_file(episode_index)
    row: dict[str, Any] = {
        "episode_index": episode_index, "tasks": [task], "length": length,
        "data/chunk_index": chunk, "data/file_index": file,
        "dataset_from_index": from_index, "dataset_to_index": from_index + length,
    }
    for camera in spec.cameras:
        prefix = f"videos/{image_key(camera)}"
        row.update({f"{prefix}/chunk_index": chunk, f"{prefix}/file_index": file,
                    f"{prefix}/from_timestamp": 0.0, f"{prefix}/to_timestamp": length / spec.fps,
                    f"{prefix}/size_bytes": sizes[camera]})
    row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
    for key in spec.vector_features:
        for name in (*STAT_NAMES, "count"):
            row[f"stats/{key}/{name}"] = stats[key][name]
    row.update({"success": bool(success), "data/size_bytes": sizes["data"],
                "mavp/ground_truth/size_bytes": sizes.get("ground_truth"),
                "mavp/extra": json.dumps(dict(extra))})
    return row


def row_stats(spec: EpisodeSpec, row: Mapping[str, Any]) -> Stats:
    return {key: {name: row[f"stats/{key}/{name}"] for name in (*STAT_NAMES, "count")}
            for key in spec.vector_features}


def episode_files(spec: EpisodeSpec, row: Mapping[str, Any]) -> dict[str, tuple[str, int | None]]:
    """name ("data", a camera, "ground_truth") -> (path relative to the root, expected bytes)."""
    episode = int(row["episode_index"])
    files = {"data": (data_relpath(episode), row.get("data/size_bytes"))}
    for camera in spec.cameras:
        key = image_key(camera)
        files[camera] = (video_relpath(episode, key), row.get(f"videos/{key}/size_bytes"))
    gt_size = row.get("mavp/ground_truth/size_bytes")
    if gt_size is not None:
        files["ground_truth"] = (ground_truth_relpath(episode), gt_size)
    return files
