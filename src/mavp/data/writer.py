"""Phase two of recording: `DatasetWriter.commit` moves a staged episode into place under
the next episode index and rewrites meta/ atomically.

Crash safety: episode files are renamed into place first, their checksums added to
meta/mavp/checksums.json (`mavp.data.checksums`), then tasks.parquet, then the episodes table
(the commit point: an episode exists once its row does), then stats.json, info.json and the
checksums of meta/. A recorder killed at any moment leaves every committed episode readable; on
`append=True` the writer deletes what an unfinished commit left and rewrites stats and info
from the episodes table.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from mavp.data.checksums import CHECKSUMS_PATH, DatasetChecksums, hash_meta, stamp_hint
from mavp.data.errors import DatasetError
from mavp.data.features import image_key
from mavp.data.layout import (
    EPISODES_PATH,
    INFO_PATH,
    MAVP_DIR,
    STAGING_DIR,
    STATS_PATH,
    TASKS_PATH,
    WriterLock,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_parquet,
    check_meta_name,
    data_relpath,
    find_leftovers,
    ground_truth_relpath,
    move_into_place,
    read_json,
    read_parquet,
    staged_dirs,
    video_relpath,
)
from mavp.data.meta import (
    build_info,
    episode_files,
    episode_row,
    episodes_schema,
    row_stats,
    spec_from_info,
    tasks_from_table,
    tasks_table,
)
from mavp.data.staging import EpisodeSpec, StagedEpisode, stage_episode
from mavp.data.stats import merge_stats
from mavp.data.video import VideoConfig, resolve_video_configs
from mavp.integrity import sha256_file

MetaFile = str | bytes | os.PathLike


class DatasetWriter:
    """Records episodes into a dataset folder (LeRobot v3 layout).

    cameras: name -> (H, W) pixels; vector_features: key -> (dim, component names), e.g.
    `features.VECTOR_FEATURES`; mavp_meta: name -> dict, written as meta/mavp/<name>.json;
    mavp_files: file name -> text (str), bytes, or a path (os.PathLike) to copy, written under
    meta/mavp/; video: one VideoConfig, or a mapping of camera or group ("head", "wrist") to
    VideoConfig (see `video.resolve_video_configs`).

    A non-empty `root` is an error unless append=True, which resumes after the last committed
    episode (the fps, cameras, features and video configs must match the dataset's) and
    deletes leftovers of a killed recorder. One writer per dataset at a time (a file lock).
    Use it as a context manager, or call `close()`.
    """

    def __init__(
        self,
        root: str | Path,
        fps: float,
        cameras: Mapping[str, tuple[int, int]],
        vector_features: Mapping[str, tuple[int, list[str]]],
        mavp_meta: Mapping[str, Mapping[str, Any]] | None = None,
        mavp_files: Mapping[str, MetaFile] | None = None,
        video: VideoConfig | Mapping[str, VideoConfig] | None = None,
        robot_type: str = "mavp_sim",
        append: bool = False,
    ):
        self.root = Path(root)
        self._spec = _make_spec(fps, cameras, vector_features, video)
        self._robot_type = robot_type
        has_info = (self.root / INFO_PATH).exists()
        contents = set(os.listdir(self.root)) if self.root.is_dir() else set()
        if contents and not append:
            raise DatasetError(
                f"{self.root}: folder is not empty; pass append=True to resume recording into "
                "it, or choose a new folder"
            )
        if contents - {STAGING_DIR} and not has_info:
            raise DatasetError(f"{self.root}: not empty and not a dataset (no {INFO_PATH})")
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock: WriterLock | None = WriterLock(self.root / STAGING_DIR)
        try:
            self._rows: list[dict[str, Any]] = []
            self._tasks: list[str] = []
            self._stats: dict = {}
            self._sums = DatasetChecksums()
            if has_info:
                self._resume()
            self._delete_leftovers()
            for name, meta in (mavp_meta or {}).items():
                self.set_mavp_meta(name, meta)
            for name, content in (mavp_files or {}).items():
                self.set_mavp_file(name, content)
            atomic_write_parquet(self.root / TASKS_PATH, tasks_table(self._tasks))
            self._write_meta()
            self._spec.write(self.staging_dir)
        except BaseException:
            self.close()
            raise

    # --- public API -------------------------------------------------------------------------

    @property
    def staging_dir(self) -> Path:
        """Where `stage_episode` writes (same filesystem as the dataset, so commit renames)."""
        return self.root / STAGING_DIR

    @property
    def spec(self) -> EpisodeSpec:
        """fps, cameras, vector features and video configs of every episode."""
        return self._spec

    @property
    def num_episodes(self) -> int:
        return len(self._rows)

    @property
    def num_frames(self) -> int:
        return sum(row["length"] for row in self._rows)

    def add_episode(
        self,
        frames: Mapping[str, np.ndarray],
        timestamps: np.ndarray,
        images: Mapping[str, np.ndarray],
        task: str,
        success: bool,
        ground_truth: Mapping[str, np.ndarray] | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> int:
        """`stage_episode` into this writer's staging folder, then `commit`; the index."""
        self._check_open()
        staged = stage_episode(self.staging_dir, frames, timestamps, images, task, success,
                               ground_truth, extra)
        return self.commit(staged)

    def commit(self, staged: StagedEpisode) -> int:
        """Move a staged episode into place as the next episode; returns its index."""
        self._check_open()
        if staged.spec_id != self._spec.spec_id:
            raise DatasetError(
                f"{staged.path}: staged for another dataset spec (fps, cameras, features or "
                f"video configs differ from {self.root}'s)"
            )
        files = [staged.frames_file, *staged.video_files.values()]
        if staged.ground_truth_file is not None:
            files.append(staged.ground_truth_file)
        for path in files:
            if not Path(path).exists():
                raise DatasetError(f"{path}: staged file is missing (committed twice, or deleted)")
        if set(staged.video_files) != set(self._spec.cameras):
            raise DatasetError(f"{staged.path}: staged cameras {sorted(staged.video_files)} "
                               f"differ from {sorted(self._spec.cameras)}")

        episode = len(self._rows)
        first_frame = self.num_frames
        if staged.task not in self._tasks:
            self._tasks.append(staged.task)
            atomic_write_parquet(self.root / TASKS_PATH, tasks_table(self._tasks))
        task_index = self._tasks.index(staged.task)

        frames = read_parquet(Path(staged.frames_file))
        if frames.num_rows != staged.length:
            raise DatasetError(f"{staged.frames_file}: {frames.num_rows} rows, staged "
                               f"{staged.length}")
        t = staged.length
        frames = frames.append_column("episode_index", pa.array(np.full(t, episode), pa.int64()))
        frames = frames.append_column("index", pa.array(first_frame + np.arange(t), pa.int64()))
        frames = frames.append_column("task_index", pa.array(np.full(t, task_index), pa.int64()))
        # The data file is rewritten, not renamed: its index columns are known only now.
        data_path = self.root / data_relpath(episode)
        sums = {data_relpath(episode): atomic_write_parquet(data_path, frames)}
        sizes: dict[str, int | None] = {"data": data_path.stat().st_size}
        moves = [(camera, Path(src), video_relpath(episode, image_key(camera)))
                 for camera, src in staged.video_files.items()]
        if staged.ground_truth_file is not None:
            moves.append(("ground_truth", Path(staged.ground_truth_file),
                          ground_truth_relpath(episode)))
        for name, src, rel in moves:
            # staged by this version: hashed as written; else (an older staging) hashed here
            sums[rel] = staged.checksums.get(name) or sha256_file(src)
            move_into_place(src, self.root / rel)
            sizes[name] = (self.root / rel).stat().st_size
        self._sums.files.update(sums)
        self._sums.meta_episodes = None   # meta/ is rewritten from here to _write_meta's end
        self._sums.write(self.root)       # before the commit point: a committed episode has them

        row = episode_row(self._spec, episode, staged.task, t, first_frame, staged.success,
                          staged.stats, sizes, staged.extra)
        self._write_episodes([*self._rows, row])  # the commit point
        self._rows.append(row)
        self._stats = merge_stats([self._stats, staged.stats])
        self._write_meta()
        shutil.rmtree(staged.path, ignore_errors=True)
        return episode

    def set_mavp_meta(self, name: str, meta: Mapping[str, Any]) -> Path:
        """Write (or replace) meta/mavp/<name>.json."""
        self._check_open()
        name = check_meta_name(name.removesuffix(".json"), "mavp_meta")
        path = self.root / MAVP_DIR / f"{name}.json"
        try:
            atomic_write_json(path, dict(meta))
        except (TypeError, ValueError) as e:
            raise ValueError(f"mavp_meta[{name!r}]: not JSON-serialisable ({e})") from None
        self._write_meta_checksums()
        return path

    def set_mavp_file(self, name: str, content: MetaFile) -> Path:
        """Write (or replace) meta/mavp/<name>: text, bytes, or a copy of a file (a path)."""
        self._check_open()
        check_meta_name(name, "mavp_files")
        if isinstance(content, os.PathLike):
            data = Path(content).read_bytes()
        elif isinstance(content, str):
            data = content.encode()
        elif isinstance(content, bytes):
            data = content
        else:
            raise TypeError(f"mavp_files[{name!r}]: give str, bytes or a path, "
                            f"not {type(content).__name__}")
        path = self.root / MAVP_DIR / name
        atomic_write_bytes(path, data)
        self._write_meta_checksums()
        return path

    def close(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- internals --------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._lock is None:
            raise DatasetError(f"{self.root}: this DatasetWriter is closed")

    def _resume(self) -> None:
        info_path = self.root / INFO_PATH
        info = read_json(info_path)
        existing = spec_from_info(info, info_path)
        for part in ("fps", "cameras", "vector_features", "video"):
            ours, theirs = self._spec.to_json()[part], existing.to_json()[part]
            if ours != theirs:
                raise DatasetError(
                    f"{self.root}: cannot append, {part} differ: dataset has {theirs}, "
                    f"writer was given {ours}"
                )
        if info.get("robot_type") != self._robot_type:
            raise DatasetError(f"{self.root}: cannot append, robot_type is "
                               f"{info.get('robot_type')!r}, writer was given {self._robot_type!r}")
        self._tasks = tasks_from_table(read_parquet(self.root / TASKS_PATH),
                                       self.root / TASKS_PATH)
        episodes_path = self.root / EPISODES_PATH
        rows = read_parquet(episodes_path).to_pylist()
        if [row["episode_index"] for row in rows] != list(range(len(rows))):
            raise DatasetError(f"{episodes_path}: episode_index must run 0..{len(rows) - 1}")
        self._rows = rows
        self._stats = merge_stats(row_stats(self._spec, row) for row in rows)
        sums = DatasetChecksums.load(self.root)
        if sums is None and not rows:
            sums = DatasetChecksums()   # killed before its first checksums: nothing to lose
        if sums is None:
            raise DatasetError(f"{self.root / CHECKSUMS_PATH}: missing, cannot append to a dataset "
                               f"without checksums; {stamp_hint(self.root)}")
        # only the committed episodes' files: entries of an unfinished commit are stale
        committed = {rel for row in rows for rel, _ in episode_files(self._spec, row).values()}
        sums.files = {rel: d for rel, d in sums.files.items() if rel in committed}
        self._sums = sums

    def _delete_leftovers(self) -> None:
        """What a killed recorder left: staged episodes, temporary files, and files of an
        episode whose commit did not finish."""
        for folder in staged_dirs(self.root):
            shutil.rmtree(folder, ignore_errors=True)
        for path in find_leftovers(self.root, set(range(len(self._rows)))):
            path.unlink(missing_ok=True)

    def _write_episodes(self, rows: list[dict[str, Any]]) -> None:
        table = pa.Table.from_pylist(rows, schema=episodes_schema(self._spec))
        atomic_write_parquet(self.root / EPISODES_PATH, table)

    def _write_meta(self) -> None:
        if not (self.root / EPISODES_PATH).exists():
            self._write_episodes(self._rows)
        atomic_write_json(self.root / STATS_PATH, self._stats)
        info = build_info(self._spec, self._robot_type, len(self._rows), self.num_frames,
                          len(self._tasks))
        atomic_write_json(self.root / INFO_PATH, info)
        self._write_meta_checksums()

    def _write_meta_checksums(self) -> None:
        """The checksums of meta/ as it is now, taken at the committed episode count."""
        self._sums.meta = hash_meta(self.root)
        self._sums.meta_episodes = len(self._rows)
        self._sums.write(self.root)


def _make_spec(fps, cameras, vector_features, video) -> EpisodeSpec:
    if not isinstance(fps, int | float) or not fps > 0:
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    if not cameras:
        raise ValueError("cameras: give at least one camera name -> (H, W)")
    checked_cameras = {}
    for camera, shape in cameras.items():
        if not isinstance(camera, str) or not camera or "/" in camera:
            raise ValueError(f"camera name {camera!r} must be a non-empty name without '/'")
        if len(shape) != 2 or not all(isinstance(x, int | np.integer) and x > 0 for x in shape):
            raise ValueError(f"cameras[{camera!r}] must be (H, W) positive ints, got {shape!r}")
        checked_cameras[camera] = (int(shape[0]), int(shape[1]))
    checked_vectors = {}
    for key, (dim, names) in vector_features.items():
        if key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
            raise ValueError(f"vector feature {key!r} is a reserved column name")
        if not isinstance(dim, int | np.integer) or dim < 1:
            raise ValueError(f"vector_features[{key!r}]: dim must be a positive int, got {dim!r}")
        names = list(names) if names is not None else []
        if names and len(names) != dim:
            raise ValueError(f"vector_features[{key!r}]: {len(names)} names for dim {dim}")
        checked_vectors[key] = (int(dim), names)
    configs = resolve_video_configs(list(checked_cameras), video)
    for camera, (height, width) in checked_cameras.items():
        if configs[camera].subsampled and (height % 2 or width % 2):
            raise ValueError(f"cameras[{camera!r}] = {height}x{width}: {configs[camera].pix_fmt} "
                             "needs an even height and width; use yuv444p")
    return EpisodeSpec(fps=float(fps), cameras=checked_cameras, vector_features=checked_vectors,
                       video=configs)
