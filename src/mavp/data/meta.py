"""The contents of meta/: info.json, tasks.parquet, the episodes table and stats.json, and
mavp's meta/mavp/format.json.

info.json follows LeRobot v3 (codebase_version "v3.0", path templates, features with video
info) and holds only the fields LeRobot's `DatasetInfo` knows, so LeRobot reads it without a
warning; what mavp adds about the layout (its format version, how episodes share files, the
ground-truth path) is meta/mavp/format.json. Per episode the table adds columns for success,
the size of each file it names after its commit (so a truncated file is found without decoding
it) and the writer's `extra` dict.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from mavp.data.errors import DatasetError
from mavp.data.features import camera_of_key, image_key
from mavp.data.layout import (
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    DATA_PATH,
    GROUND_TRUTH_PATH,
    VIDEO_PATH,
    ground_truth_relpath,
)
from mavp.data.staging import EpisodeSpec
from mavp.data.stats import STAT_NAMES, Stats
from mavp.data.video import VideoConfig

# 1: one column per action part (action.base_velocity/arm/gripper/torso), float64 timestamps,
#    a "mavp" section in info.json, vector stats only, one episode per file.
# 2: one `action` feature, float32 timestamps, meta/mavp/format.json, LeRobot's stats (images,
#    index columns, quantiles), episodes optionally packed several to a file.
FORMAT_VERSION = 2
FORMAT_NAME = "format"  # meta/mavp/format.json, written by the writer only
INDEX_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
# info.json's file sizes where episodes are not packed (LeRobot's defaults, for LeRobot tools
# that add episodes to the dataset).
UNPACKED_DATA_MB = 100
UNPACKED_VIDEO_MB = 200


@dataclass(frozen=True)
class Packing:
    """How episodes share files, as LeRobot packs them: an episode goes into the current file
    unless that file's size plus the episode's would reach the limit (MB = 2**20 bytes), then
    a new file begins. None: one episode per file (mavp's default, see docs/contract.md)."""

    data_files_size_in_mb: float | None = None
    video_files_size_in_mb: float | None = None

    def __post_init__(self) -> None:
        for name in ("data_files_size_in_mb", "video_files_size_in_mb"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)
                                      or not value > 0):
                raise ValueError(f"{name} must be a positive number of MB or None, got {value!r}")

    def limit_bytes(self, kind: str) -> float | None:
        """kind "data" or "video": the file size limit in bytes, or None (no packing)."""
        value = self.data_files_size_in_mb if kind == "data" else self.video_files_size_in_mb
        return None if value is None else value * 2**20


def build_info(spec: EpisodeSpec, robot_type: str, total_episodes: int, total_frames: int,
               total_tasks: int, packing: Packing) -> dict[str, Any]:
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
    features.update(INDEX_FEATURES)
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": total_episodes,
        "total_frames": total_frames,
        "total_tasks": total_tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": packing.data_files_size_in_mb or UNPACKED_DATA_MB,
        "video_files_size_in_mb": packing.video_files_size_in_mb or UNPACKED_VIDEO_MB,
        "fps": spec.fps,
        "splits": {"train": f"0:{total_episodes}"} if total_episodes else {},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features,
    }


def build_format(packing: Packing) -> dict[str, Any]:
    """meta/mavp/format.json."""
    return {"schema": "mavp.dataset_format/1", "format_version": FORMAT_VERSION,
            "ground_truth_path": GROUND_TRUTH_PATH, **asdict(packing)}


def format_version(info: Mapping[str, Any], format_meta: Mapping[str, Any] | None,
                   path: Path) -> int | None:
    """The mavp format a dataset was written in; None for a dataset another tool wrote
    (no meta/mavp/format.json and no "mavp" section in info.json). A newer format than this
    reader's is a DatasetError."""
    if format_meta is not None:
        version = format_meta.get("format_version")
        if not isinstance(version, int) or version < 2:
            raise DatasetError(f"{path}: format_version {version!r} is not a mavp dataset format")
        if version > FORMAT_VERSION:
            raise DatasetError(f"{path}: written in mavp's dataset format {version}; this mavp "
                               f"reads formats 1 to {FORMAT_VERSION}: update mavp")
        return version
    legacy = info.get("mavp")
    if isinstance(legacy, Mapping):
        return int(legacy.get("format_version", 1))
    return None


def spec_from_info(info: Mapping[str, Any], path: Path) -> EpisodeSpec:
    """The episode spec that info.json describes; a malformed info.json is a DatasetError.
    Features other than videos and 1-D float32 vectors (the index columns, images stored in
    parquet, strings, ...) are not part of it."""
    try:
        if info["codebase_version"] != CODEBASE_VERSION:
            raise DatasetError(f"{path}: codebase_version {info['codebase_version']!r}, "
                               f"this reader reads {CODEBASE_VERSION!r}")
        features = info["features"]
        cameras, video, vectors = {}, {}, {}
        for key, feature in features.items():
            if feature["dtype"] == "video":
                camera = camera_of_key(key)
                height, width, _ = feature["shape"]
                cameras[camera] = (int(height), int(width))
                video[camera] = VideoConfig.from_info(feature.get("info") or {})
            elif (key not in INDEX_FEATURES and feature["dtype"] == "float32"
                  and len(feature["shape"]) == 1):
                (dim,) = feature["shape"]
                names = feature.get("names")
                if isinstance(names, Mapping):  # {"motors": [...]} in some LeRobot datasets
                    names = next(iter(names.values()), None)
                names = [str(n) for n in names] if isinstance(names, list | tuple) else []
                vectors[key] = (int(dim), names if len(names) == int(dim) else [])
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

@dataclass(frozen=True)
class Placement:
    """Where one episode's frames went: its data file's (chunk, file) and, per camera, its
    video file's (chunk, file, from_timestamp in seconds)."""

    data: tuple[int, int]
    videos: dict[str, tuple[int, int, float]]


def stats_keys(spec: EpisodeSpec) -> dict[str, str]:
    """Every feature with stats -> its kind: "vector", "image" or "index"."""
    keys = {key: "vector" for key in spec.vector_features}
    keys.update({image_key(camera): "image" for camera in spec.cameras})
    keys.update({key: "index" for key in INDEX_FEATURES})
    return keys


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
    for key, kind in stats_keys(spec).items():
        value = pa.list_(pa.float64())
        if kind == "image":  # (3, 1, 1) per channel
            value = pa.list_(pa.list_(pa.list_(pa.float64())))
        fields += [(f"stats/{key}/{name}", value) for name in STAT_NAMES]
        fields.append((f"stats/{key}/count", pa.list_(pa.int64())))
    fields += [("success", pa.bool_()), ("data/size_bytes", pa.int64())]
    fields += [(f"videos/{image_key(camera)}/size_bytes", pa.int64()) for camera in spec.cameras]
    fields += [("mavp/ground_truth/size_bytes", pa.int64()), ("mavp/extra", pa.string())]
    return pa.schema(fields)


def episode_row(spec: EpisodeSpec, episode_index: int, task: str, length: int, from_index: int,
                success: bool, stats: Stats, placement: Placement,
                sizes: Mapping[str, int | None], extra: Mapping[str, Any]) -> dict[str, Any]:
    """One row of the episodes table. sizes: bytes of "data", each camera, "ground_truth"
    (of the whole file, after this episode's commit)."""
    row: dict[str, Any] = {
        "episode_index": episode_index, "tasks": [task], "length": length,
        "data/chunk_index": placement.data[0], "data/file_index": placement.data[1],
        "dataset_from_index": from_index, "dataset_to_index": from_index + length,
    }
    for camera in spec.cameras:
        prefix = f"videos/{image_key(camera)}"
        chunk, file, start = placement.videos[camera]
        row.update({f"{prefix}/chunk_index": chunk, f"{prefix}/file_index": file,
                    f"{prefix}/from_timestamp": start,
                    f"{prefix}/to_timestamp": start + length / spec.fps,
                    f"{prefix}/size_bytes": sizes[camera]})
    row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
    for key in stats_keys(spec):
        for name in (*STAT_NAMES, "count"):
            row[f"stats/{key}/{name}"] = stats[key][name]
    row.update({"success": bool(success), "data/size_bytes": sizes["data"],
                "mavp/ground_truth/size_bytes": sizes.get("ground_truth"),
                "mavp/extra": json.dumps(dict(extra))})
    return row


def row_stats(spec: EpisodeSpec, row: Mapping[str, Any]) -> Stats:
    """The stats an episodes-table row holds (those it has: older rows hold fewer)."""
    out: Stats = {}
    for key in stats_keys(spec):
        item = {name: row.get(f"stats/{key}/{name}") for name in (*STAT_NAMES, "count")}
        item = {name: value for name, value in item.items() if value is not None}
        if {"min", "max", "mean", "std", "count"} <= set(item):
            out[key] = item
    return out


SIZE_COLUMN_SUFFIX = "/size_bytes"


def episode_files(spec: EpisodeSpec, row: Mapping[str, Any], info: Mapping[str, Any],
                  mavp_columns: bool = True) -> dict[str, tuple[str, int | None]]:
    """name ("data", a camera, "ground_truth") -> (path relative to the root, bytes the file
    had after this episode's commit, None where not recorded), from info.json's templates.

    mavp_columns False: the row's mavp columns (the sizes, the ground truth's) are not the
    dataset's own: another tool (LeRobot's `aggregate_datasets`, its dataset tools) rewrote
    the files and the episodes table and kept the columns it did not know, which describe the
    files it read. Then no size is given and there is no ground truth (mavp's per-episode
    files, which those tools do not copy, and whose episode indices they renumber)."""
    episode = int(row["episode_index"])
    if not mavp_columns:
        row = {k: v for k, v in row.items()
               if not (k.endswith(SIZE_COLUMN_SUFFIX) or k.startswith("mavp/"))}
    data_path = info.get("data_path", DATA_PATH)
    video_path = info.get("video_path") or VIDEO_PATH
    files = {"data": (data_path.format(chunk_index=int(row["data/chunk_index"]),
                                       file_index=int(row["data/file_index"])),
                      row.get("data/size_bytes"))}
    for camera in spec.cameras:
        key = image_key(camera)
        relpath = video_path.format(video_key=key,
                                    chunk_index=int(row[f"videos/{key}/chunk_index"]),
                                    file_index=int(row[f"videos/{key}/file_index"]))
        files[camera] = (relpath, row.get(f"videos/{key}/size_bytes"))
    gt_size = row.get("mavp/ground_truth/size_bytes")
    if gt_size is not None:
        files["ground_truth"] = (ground_truth_relpath(episode), gt_size)
    return files
