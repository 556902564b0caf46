"""Phase two of recording: `DatasetWriter.commit` moves a staged episode into place under
the next episode index and rewrites meta/ atomically.

Crash safety: the episode's files are put into place first (`_place_files`: renamed, or, when
episodes share files, the shared file rewritten under a temporary name with the new episode
after the committed ones and renamed over the old), each hashed from the bytes written and
its checksum added to meta/mavp/checksums.json (`mavp.data.checksums`; a shared file's new
digest is recorded as pending before its rename, so a reader accepts the old bytes or the
new), then tasks.parquet, then the episodes table (the commit point: an episode exists once
its row does), then stats.json, info.json and the checksums of meta/. A recorder killed at
any moment leaves every committed episode readable; on `append=True` the writer deletes what
an unfinished commit left, cuts a shared file that an unfinished commit grew back to its
committed episodes (the bytes it had after the last commit, whose checksum it records again),
and rewrites stats and info from the episodes table.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from mavp.data.checksums import CHECKSUMS_PATH, DatasetChecksums, hash_meta, stamp_hint
from mavp.data.errors import DatasetError
from mavp.data.features import image_key
from mavp.data.layout import (
    DATA_PATH,
    EPISODES_PATH,
    INFO_PATH,
    MAVP_DIR,
    STAGING_DIR,
    STAGING_SPEC,
    STATS_PATH,
    TASKS_PATH,
    VIDEO_PATH,
    WriterLock,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_parquet,
    check_meta_name,
    find_leftovers,
    fsync_dir,
    ground_truth_relpath,
    move_into_place,
    next_file,
    read_json,
    read_parquet,
    staged_dirs,
    temp_path,
    write_parquet,
)
from mavp.data.meta import (
    FORMAT_NAME,
    FORMAT_VERSION,
    Packing,
    Placement,
    build_format,
    build_info,
    episode_files,
    episode_row,
    episodes_schema,
    format_version,
    row_stats,
    spec_from_info,
    tasks_from_table,
    tasks_table,
)
from mavp.data.staging import EpisodeSpec, StagedEpisode, stage_episode
from mavp.data.stats import compute_stats, merge_stats
from mavp.data.video import VideoConfig, concat_videos, resolve_video_configs
from mavp.integrity import sha256_file

MetaFile = str | bytes | os.PathLike


class DatasetWriter:
    """Records episodes into a dataset folder (LeRobot v3 layout).

    cameras: name -> (H, W) pixels; vector_features: key -> (dim, component names), e.g.
    `features.VECTOR_FEATURES`; mavp_meta: name -> dict, written as meta/mavp/<name>.json;
    mavp_files: file name -> text (str), bytes, or a path (os.PathLike) to copy, written under
    meta/mavp/; video: one VideoConfig, or a mapping of camera or group ("head", "wrist") to
    VideoConfig (see `video.resolve_video_configs`); packing: how episodes share data and
    video files (`meta.Packing`; None: one episode per file, or on append the dataset's own).

    A non-empty `root` is an error unless append=True, which resumes after the last committed
    episode (the fps, cameras, features, video configs and packing must match the dataset's)
    and deletes leftovers of a killed recorder. One writer per dataset at a time (a file
    lock). Use it as a context manager, or call `close()`: closing removes DATA/.staging.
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
        packing: Packing | None = None,
    ):
        self.root = Path(root)
        self._spec = _make_spec(fps, cameras, vector_features, video)
        if packing is not None and not isinstance(packing, Packing):
            raise TypeError(f"packing must be a mavp.data.Packing or None, got {packing!r}")
        self._packing = packing or Packing()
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
                self._resume(packing)
            self._delete_leftovers()
            for name, meta in (mavp_meta or {}).items():
                self.set_mavp_meta(name, meta)
            for name, content in (mavp_files or {}).items():
                self.set_mavp_file(name, content)
            atomic_write_json(self.root / MAVP_DIR / f"{FORMAT_NAME}.json",
                              build_format(self._packing))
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
    def packing(self) -> Packing:
        return self._packing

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
        if staged.task not in self._tasks:
            self._tasks.append(staged.task)
            atomic_write_parquet(self.root / TASKS_PATH, tasks_table(self._tasks))
        placement, sizes, index_stats = self._place_files(staged, episode)
        stats = {**staged.stats, **index_stats}
        row = episode_row(self._spec, episode, staged.task, staged.length, self.num_frames,
                          staged.success, stats, placement, sizes, staged.extra)
        self._write_episodes([*self._rows, row])  # the commit point
        self._rows.append(row)
        # From every row, not the previous total and this episode: a resumed recording
        # then sums in the same order and writes the same bytes.
        self._stats = merge_stats(row_stats(self._spec, r) for r in self._rows)
        self._write_meta()
        shutil.rmtree(staged.path, ignore_errors=True)
        return episode

    def set_mavp_meta(self, name: str, meta: Mapping[str, Any]) -> Path:
        """Write (or replace) meta/mavp/<name>.json."""
        self._check_open()
        name = check_meta_name(name.removesuffix(".json"), "mavp_meta")
        if name == FORMAT_NAME:
            raise ValueError(f"mavp_meta name {name!r} is reserved for the dataset format")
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
        """Release the lock and remove the staging folder's spec and lock (the folder too,
        unless staged episodes that were never committed remain in it)."""
        if self._lock is not None:
            (self.staging_dir / STAGING_SPEC).unlink(missing_ok=True)
            self._lock.release()
            self._lock = None
            try:
                self.staging_dir.rmdir()
            except OSError:
                pass  # not empty: uncommitted staged episodes, reported by dataset_info

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- internals --------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._lock is None:
            raise DatasetError(f"{self.root}: this DatasetWriter is closed")

    def _place_files(self, staged: StagedEpisode,
                     episode: int) -> tuple[Placement, dict[str, int | None], dict]:
        """Put a staged episode's files into place (before its row is written): its data
        rows, with the index columns known only now, into a new data file or after the rows
        of the current one; each video into a new file or after the current one's frames;
        ground truth into its own file. Returns where they went, each file's bytes after it,
        and the index columns' stats."""
        first_frame, t = self.num_frames, staged.length
        last = self._rows[-1] if self._rows else None
        frames = read_parquet(Path(staged.frames_file))
        if frames.num_rows != t:
            raise DatasetError(f"{staged.frames_file}: {frames.num_rows} rows, staged {t}")
        task_index = self._tasks.index(staged.task)
        frames = frames.append_column("episode_index", pa.array(np.full(t, episode), pa.int64()))
        frames = frames.append_column("index", pa.array(first_frame + np.arange(t), pa.int64()))
        frames = frames.append_column("task_index", pa.array(np.full(t, task_index), pa.int64()))
        index_stats = compute_stats({key: frames.column(key).to_numpy() for key in
                                     ("timestamp", "frame_index", "episode_index", "index",
                                      "task_index")})

        data_place, append = self._next_place("data", last, "data",
                                              os.path.getsize(staged.frames_file))
        data_rel = self._relpath("data", data_place)
        data_path = self.root / data_rel
        if append:
            # The shared file is rewritten: the committed rows, then this episode's.
            kept = read_parquet(data_path)
            kept = kept.filter(pc.less(kept.column("index"), first_frame))
            frames = pa.concat_tables([kept, frames.cast(kept.schema)]).combine_chunks()
        sums = {data_rel: self._install(data_rel, lambda tmp: write_parquet(tmp, frames))}
        sizes: dict[str, int | None] = {"data": data_path.stat().st_size}

        videos = {}
        for camera, src in staged.video_files.items():
            key = image_key(camera)
            place, append = self._next_place(camera, last, f"videos/{key}",
                                             os.path.getsize(src))
            rel = self._relpath(camera, place)
            dst = self.root / rel
            start = 0
            if append:
                start = int(round(last[f"videos/{key}/to_timestamp"] * self._spec.fps))
                sums[rel] = self._install(rel, _concat_into([(dst, start), (Path(src), None)]))
            elif self._packing.limit_bytes("video") is None:
                # staged by this version: hashed as encoded; else (an older staging) here
                sums[rel] = staged.checksums.get(camera) or sha256_file(src)
                move_into_place(Path(src), dst)
            else:
                # Remuxed like every later append, so that cutting the file back to its
                # first episodes (`_cut_back`) reproduces it byte for byte.
                sums[rel] = self._install(rel, _concat_into([(Path(src), None)]))
            videos[camera] = (*place, start / self._spec.fps)
            sizes[camera] = dst.stat().st_size
        if staged.ground_truth_file is not None:
            rel = ground_truth_relpath(episode)
            src = Path(staged.ground_truth_file)
            sums[rel] = staged.checksums.get("ground_truth") or sha256_file(src)
            move_into_place(src, self.root / rel)
            sizes["ground_truth"] = (self.root / rel).stat().st_size
        self._sums.files.update(sums)
        self._sums.pending = {}
        self._sums.meta_episodes = None   # meta/ is rewritten from here to _write_meta's end
        self._sums.write(self.root)       # before the commit point: a committed episode has them
        return Placement(data=data_place, videos=videos), sizes, index_stats

    def _install(self, rel: str, write: Callable[[Path], str]) -> str:
        """Write a file under a temporary name (`write` returns the sha256 of what it wrote)
        and rename it to `rel`; the digest. Where it replaces a file that committed episodes
        share, the new digest is recorded as pending first, so that a reader finds the file
        matching its checksums before and after the rename."""
        dst = self.root / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmp = temp_path(dst)
        try:
            digest = write(tmp)
            if rel in self._sums.files:
                self._sums.pending[rel] = digest
                self._sums.write(self.root)
            os.replace(tmp, dst)
        finally:
            tmp.unlink(missing_ok=True)
        fsync_dir(dst.parent)
        return digest

    def _next_place(self, name: str, last: Mapping[str, Any] | None, prefix: str,
                    size: int) -> tuple[tuple[int, int], bool]:
        """The (chunk, file) for the next episode's file `name` ("data" or a camera), and
        whether it goes after the current file's contents: it does when packing and the file
        would stay under the limit (LeRobot's rule: a new file once size + added >= limit)."""
        if last is None:
            return (0, 0), False
        current = (int(last[f"{prefix}/chunk_index"]), int(last[f"{prefix}/file_index"]))
        limit = self._packing.limit_bytes("data" if name == "data" else "video")
        current_size = last[f"{prefix}/size_bytes"]
        if limit is None or current_size is None or current_size + size >= limit:
            return next_file(*current), False
        return current, True

    def _relpath(self, name: str, place: tuple[int, int]) -> str:
        chunk, file = place
        if name == "data":
            return DATA_PATH.format(chunk_index=chunk, file_index=file)
        return VIDEO_PATH.format(video_key=image_key(name), chunk_index=chunk, file_index=file)

    def _resume(self, packing: Packing | None) -> None:
        info_path = self.root / INFO_PATH
        info = read_json(info_path)
        format_path = self.root / MAVP_DIR / f"{FORMAT_NAME}.json"
        format_meta = read_json(format_path) if format_path.exists() else None
        version = format_version(info, format_meta, format_path)
        if version != FORMAT_VERSION:
            what = "another tool" if version is None else f"mavp's dataset format {version}"
            raise DatasetError(f"{self.root}: cannot append, the dataset was written by {what}; "
                               f"this writer appends to format {FORMAT_VERSION} only: record "
                               "into a new folder")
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
        theirs = Packing(format_meta.get("data_files_size_in_mb"),
                         format_meta.get("video_files_size_in_mb"))
        if packing is not None and packing != theirs:
            raise DatasetError(f"{self.root}: cannot append, packing differs: dataset has "
                               f"{theirs}, writer was given {packing}")
        self._packing = theirs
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
        committed = {rel for row in rows
                     for rel, _ in episode_files(self._spec, row, {}).values()}
        sums.files = {rel: d for rel, d in sums.files.items() if rel in committed}
        sums.pending = {}   # an unfinished commit's; `_cut_back` records what it writes
        self._sums = sums

    def _delete_leftovers(self) -> None:
        """What a killed recorder left: staged episodes, temporary files, files of an
        episode whose commit did not finish, and in a shared file the part it had added."""
        for folder in staged_dirs(self.root):
            shutil.rmtree(folder, ignore_errors=True)
        info = {}  # mavp's own templates
        named = {relpath for row in self._rows
                 for relpath, _ in episode_files(self._spec, row, info).values()}
        for path in find_leftovers(self.root, named, set(range(len(self._rows)))):
            path.unlink(missing_ok=True)
        if self._rows:
            self._cut_back(self._rows[-1])

    def _cut_back(self, last: Mapping[str, Any]) -> None:
        """Cut the files the last committed episode names back to the bytes they had after
        its commit, where a later, unfinished commit added to them (packing only)."""
        files = episode_files(self._spec, last, {})
        data_path, data_size = files["data"]
        path = self.root / data_path
        cut = {}   # relpath -> sha256 of the bytes written
        if self._packing.limit_bytes("data") is not None and _grown(path, data_size):
            table = read_parquet(path)
            table = table.filter(pc.less(table.column("index"), int(last["dataset_to_index"])))
            table = table.combine_chunks()
            cut[data_path] = self._install(data_path, lambda tmp: write_parquet(tmp, table))
        if self._packing.limit_bytes("video") is not None:
            for camera in self._spec.cameras:
                relpath, size = files[camera]
                path = self.root / relpath
                if _grown(path, size):
                    end = int(round(last[f"videos/{image_key(camera)}/to_timestamp"]
                                    * self._spec.fps))
                    cut[relpath] = self._install(relpath, _concat_into([(path, end)]))
        if cut:
            self._sums.files.update(cut)
            self._sums.pending = {}
            self._sums.write(self.root)

    def _write_episodes(self, rows: list[dict[str, Any]]) -> None:
        table = pa.Table.from_pylist(rows, schema=episodes_schema(self._spec))
        atomic_write_parquet(self.root / EPISODES_PATH, table)

    def _write_meta(self) -> None:
        if not (self.root / EPISODES_PATH).exists():
            self._write_episodes(self._rows)
        atomic_write_json(self.root / STATS_PATH, self._stats)
        info = build_info(self._spec, self._robot_type, len(self._rows), self.num_frames,
                          len(self._tasks), self._packing)
        atomic_write_json(self.root / INFO_PATH, info)
        self._write_meta_checksums()

    def _write_meta_checksums(self) -> None:
        """The checksums of meta/ as it is now, taken at the committed episode count."""
        self._sums.meta = hash_meta(self.root)
        self._sums.meta_episodes = len(self._rows)
        self._sums.write(self.root)


def _grown(path: Path, size: int | None) -> bool:
    try:
        return size is not None and path.stat().st_size > size
    except FileNotFoundError:
        return False


def _concat_into(parts: list[tuple[Path, int | None]]) -> Callable[[Path], str]:
    """A writer for `DatasetWriter._install`: `video.concat_videos` of `parts` into the
    temporary file, then the sha256 of the file it wrote."""
    def write(tmp: Path) -> str:
        concat_videos(parts, tmp)
        return sha256_file(tmp)
    return write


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
