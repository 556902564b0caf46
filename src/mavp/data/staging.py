"""Phase one of recording an episode: validate it and encode its files into a private
folder under DATA/.staging. Runs in any process (a recording worker); the writer's
`commit` then moves the files into place under the next episode index.

The writer leaves `spec.json` in the staging folder (fps, cameras and their video configs,
vector features), so a worker needs nothing but the folder's path.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from mavp.data.columns import ground_truth_table, vector_column
from mavp.data.errors import DatasetError, InvalidEpisodeError
from mavp.data.features import image_key
from mavp.data.layout import (
    STAGED_PREFIX,
    STAGING_SPEC,
    atomic_write_json,
    read_json,
    write_parquet,
)
from mavp.data.stats import Stats, compute_stats, image_stats
from mavp.data.video import VideoConfig, encode_video
from mavp.integrity import sha256_file

RESERVED_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


@dataclass(frozen=True)
class EpisodeSpec:
    """What every episode of one dataset holds. cameras: name -> (H, W) pixels;
    vector_features: key -> (dim, component names)."""

    fps: float
    cameras: dict[str, tuple[int, int]]
    vector_features: dict[str, tuple[int, list[str]]]
    video: dict[str, VideoConfig]

    def to_json(self) -> dict[str, Any]:
        return {
            "fps": self.fps,
            "cameras": {cam: list(hw) for cam, hw in self.cameras.items()},
            "vector_features": {k: [d, list(n)] for k, (d, n) in self.vector_features.items()},
            "video": {cam: asdict(cfg) for cam, cfg in self.video.items()},
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> EpisodeSpec:
        return cls(
            fps=float(d["fps"]),
            cameras={cam: (int(h), int(w)) for cam, (h, w) in d["cameras"].items()},
            vector_features={
                key: (int(dim), list(names)) for key, (dim, names) in d["vector_features"].items()
            },
            video={cam: VideoConfig(**cfg) for cam, cfg in d["video"].items()},
        )

    @property
    def spec_id(self) -> str:
        canonical = json.dumps(self.to_json(), sort_keys=True).encode()
        return hashlib.sha256(canonical).hexdigest()[:16]

    def write(self, staging_dir: Path) -> None:
        atomic_write_json(staging_dir / STAGING_SPEC, {**self.to_json(), "spec_id": self.spec_id})

    @classmethod
    def read(cls, staging_dir: Path) -> EpisodeSpec:
        path = Path(staging_dir) / STAGING_SPEC
        if not path.exists():
            raise DatasetError(
                f"{path}: missing; stage episodes into a DatasetWriter's `staging_dir`"
            )
        try:
            return cls.from_json(read_json(path))
        except (KeyError, TypeError, ValueError) as e:
            raise DatasetError(f"{path}: not a valid staging spec ({e})") from None


@dataclass(frozen=True)
class StagedEpisode:
    """An encoded, validated episode waiting for `DatasetWriter.commit`. Small and
    picklable: paths and metadata only."""

    path: str                      # the staged episode's folder
    spec_id: str
    length: int                    # T frames
    task: str
    success: bool
    frames_file: str               # parquet: timestamp, frame_index, vector features
    video_files: dict[str, str]    # camera -> mp4
    ground_truth_file: str | None
    extra: dict[str, Any] = field(default_factory=dict)
    stats: Stats = field(default_factory=dict)
    # camera / "ground_truth" -> sha256 of the staged file, taken as it was written
    checksums: dict[str, str] = field(default_factory=dict)


def stage_episode(
    staging_dir: str | Path,
    frames: Mapping[str, np.ndarray],
    timestamps: np.ndarray,
    images: Mapping[str, np.ndarray],
    task: str,
    success: bool,
    ground_truth: Mapping[str, np.ndarray] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> StagedEpisode:
    """Validate and encode one episode into `staging_dir` (a writer's `staging_dir`).

    frames: key -> (T, D) per vector feature; timestamps: (T,) seconds, strictly increasing
    (stored as float32);
    images: camera -> (T, H, W, 3) uint8 RGB; ground_truth: simulator-only key -> (T, ...)
    arrays (dtype kept); extra: a JSON-serialisable dict stored with the episode.
    """
    staging_dir = Path(staging_dir)
    spec = EpisodeSpec.read(staging_dir)
    checked = _validate(spec, frames, timestamps, images, task, success, ground_truth, extra)
    vectors, ts, gt, extra_dict = checked
    t = len(ts)
    folder = Path(tempfile.mkdtemp(prefix=STAGED_PREFIX, dir=staging_dir))
    try:
        columns = {key: vector_column(vectors[key]) for key in spec.vector_features}
        columns["timestamp"] = pa.array(ts, pa.float32())
        columns["frame_index"] = pa.array(np.arange(t), pa.int64())
        frames_file = folder / "frames.parquet"
        write_parquet(frames_file, pa.table(columns))
        video_files, checksums = {}, {}
        for camera in spec.cameras:
            path = folder / f"{camera}.mp4"
            encode_video(path, images[camera], spec.fps, spec.video[camera])
            video_files[camera] = str(path)
            checksums[camera] = sha256_file(path)  # the encoder's file, as it was just written
        gt_file = None
        if gt is not None:
            gt_file = folder / "ground_truth.parquet"
            checksums["ground_truth"] = write_parquet(gt_file, ground_truth_table(gt, ts))
        staged = StagedEpisode(
            path=str(folder), spec_id=spec.spec_id, length=t, task=task, success=bool(success),
            frames_file=str(frames_file), video_files=video_files,
            ground_truth_file=None if gt_file is None else str(gt_file),
            extra=extra_dict, stats=episode_stats(vectors, images), checksums=checksums,
        )
        atomic_write_json(folder / "staged.json", asdict(staged))
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return staged


def episode_stats(vectors: Mapping[str, np.ndarray], images: Mapping[str, np.ndarray]) -> Stats:
    """The stats a staged episode carries: its vector features' and cameras' (keyed by the
    image feature); the index columns' are added when it is committed."""
    stats = compute_stats(vectors)
    stats.update({image_key(camera): image_stats(frames) for camera, frames in images.items()})
    return stats


def discard_staged(staged: StagedEpisode) -> None:
    """Delete a staged episode that will not be committed."""
    shutil.rmtree(staged.path, ignore_errors=True)


# --- validation -----------------------------------------------------------------------------

def _validate(spec, frames, timestamps, images, task, success, ground_truth, extra):
    if not isinstance(task, str) or not task.strip():
        raise InvalidEpisodeError(f"task must be a non-empty string, got {task!r}")
    if not isinstance(success, bool | np.bool_):
        raise InvalidEpisodeError(f"success must be a bool, got {type(success).__name__}")
    ts = _numeric("timestamps", timestamps)
    if ts.ndim != 1 or len(ts) == 0:
        raise InvalidEpisodeError(f"timestamps: expected shape (T,) with T >= 1, got {ts.shape}")
    check_finite("timestamps", ts.astype(np.float64))
    ts = ts.astype(np.float32)  # stored as LeRobot stores it; checked after the cast
    check_finite("timestamps", ts)
    steps = np.diff(ts)
    if (steps <= 0).any():
        k = int(np.argmax(steps <= 0)) + 1
        raise InvalidEpisodeError(
            f"timestamps: must increase strictly; frame {k} has {ts[k]} after {ts[k - 1]}"
        )
    t = len(ts)
    _check_keys("frames", frames, spec.vector_features)
    vectors = {}
    for key, (dim, names) in spec.vector_features.items():
        values = _numeric(key, frames[key])
        if values.shape != (t, dim):
            raise InvalidEpisodeError(
                f"{key}: expected shape ({t}, {dim}) (T={t} from timestamps), got {values.shape}"
            )
        with np.errstate(over="ignore"):  # an overflow becomes inf, reported just below
            values = values.astype(np.float32)
        check_finite(key, values, names)
        vectors[key] = values
    _check_keys("images", images, spec.cameras)
    for camera, (height, width) in spec.cameras.items():
        key = image_key(camera)
        array = images[camera]
        if not isinstance(array, np.ndarray) or array.dtype != np.uint8:
            dtype = getattr(array, "dtype", type(array).__name__)
            raise InvalidEpisodeError(f"{key}: images must be a uint8 numpy array, got {dtype}")
        if array.shape != (t, height, width, 3):
            raise InvalidEpisodeError(
                f"{key}: expected shape ({t}, {height}, {width}, 3) (T, H, W, RGB), "
                f"got {array.shape}"
            )
    gt = None
    if ground_truth is not None:
        gt = {}
        for key, values in ground_truth.items():
            if not isinstance(key, str) or not key or key in RESERVED_COLUMNS:
                raise InvalidEpisodeError(f"ground_truth key {key!r} is empty or reserved")
            values = _numeric(f"ground_truth[{key!r}]", values)
            if values.ndim == 0 or values.shape[0] != t:
                raise InvalidEpisodeError(
                    f"ground_truth[{key!r}]: expected shape ({t}, ...), got {values.shape}"
                )
            check_finite(f"ground_truth[{key!r}]", values.reshape(t, -1))
            gt[key] = values
    try:
        # numpy arrays and scalars become lists and numbers; the dict is stored as JSON.
        extra_dict = json.loads(json.dumps(dict(extra or {}), allow_nan=False, default=_to_json))
    except (TypeError, ValueError) as e:
        raise InvalidEpisodeError(f"extra: must be a JSON-serialisable dict ({e})") from None
    return vectors, ts, gt, extra_dict


def _to_json(value: Any) -> Any:
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _check_keys(what: str, given: Mapping[str, Any], expected: Mapping[str, Any]) -> None:
    missing = [k for k in expected if k not in given]
    unknown = [k for k in given if k not in expected]
    if missing or unknown:
        raise InvalidEpisodeError(
            f"{what}: missing {missing}, unknown {unknown}; this dataset has {list(expected)}"
        )


def _numeric(what: str, values: Any) -> np.ndarray:
    array = np.asarray(values)
    if not (np.issubdtype(array.dtype, np.number) or array.dtype == np.bool_):
        raise InvalidEpisodeError(f"{what}: expected numbers, got dtype {array.dtype}")
    return array


def check_finite(what: str, values: np.ndarray, names: list[str] | None = None) -> None:
    if not np.issubdtype(values.dtype, np.floating):
        return
    bad = ~np.isfinite(values)
    if bad.any():
        where = np.argwhere(bad)[0]
        frame = int(where[0])
        detail = f"frame {frame}"
        if values.ndim == 2:
            component = int(where[1])
            name = f" ({names[component]!r})" if names else ""
            detail += f", component {component}{name}"
        value = values[tuple(where)]
        raise InvalidEpisodeError(
            f"{what}: non-finite value {value} at {detail} ({int(bad.sum())} in all)"
        )
