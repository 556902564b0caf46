"""Reading a dataset: episodes' vectors, images and ground truth.

`Dataset(root)` reads meta/ once (call `refresh()` to see episodes committed since); while
a recorder is running, only committed episodes are visible, and meta files are always whole
because the writer replaces them atomically. Every failure to read a file raises
`DatasetError` naming the file.

Opening checks every file against the sha256 recorded when it was written
(`mavp.data.checksums`): an episode file that differs, or has no checksum, makes its episode
unreadable with the reason (as a missing or truncated file does), and a meta/ file that differs
is a `DatasetError` naming it. A format-2 dataset without checksums is refused with the
command that records them (`Dataset(root, verify=False)` opens it anyway, for that command);
a format-1 dataset (which never had them) reads with the size check only.

A dataset without meta/mavp/format.json and without info.json's format-1 "mavp" section was
written or rewritten by another tool (LeRobot's writer, `aggregate_datasets`, its dataset
tools). Those tools keep the episodes-table columns they do not know, so mavp's
`*/size_bytes` may be there, describing the files the tool read, not the ones it wrote: they
are not used. Its files are checked by their structure instead (a whole parquet file, an MP4
whose boxes end at the end of the file; `mavp dataset info` also counts each episode's rows
and checks its video spans), which still catches a truncated file; `file_check` says which
check a dataset gets.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq

from mavp.data import features as F
from mavp.data.checksums import (
    CHECKSUMS_NAME,
    CHECKSUMS_PATH,
    VERIFIED,
    DatasetChecksums,
    VerifiedCache,
    meta_files,
    stamp_hint,
)
from mavp.data.columns import column_array, ground_truth_arrays
from mavp.data.errors import DatasetError
from mavp.data.layout import (
    EPISODES_PATH,
    INFO_PATH,
    MAVP_DIR,
    TASKS_PATH,
    check_meta_name,
    parquet_problem,
    read_json,
    read_parquet,
    writer_active,
)
from mavp.data.meta import (
    FORMAT_NAME,
    FORMAT_VERSION,
    SIZE_COLUMN_SUFFIX,
    Packing,
    episode_files,
    format_version,
    row_stats,
    spec_from_info,
    tasks_from_table,
)
from mavp.data.video import VideoConfig, VideoReader, mp4_problem


@dataclass(frozen=True)
class Episode:
    """One episode's per-frame vectors. frames: feature key -> (T, D) float32, plus
    "timestamp" -> (T,) float64 seconds (stored as float32)."""

    index: int
    task: str
    success: bool
    fps: float
    length: int
    frames: dict[str, np.ndarray]
    extra: dict[str, Any] = field(default_factory=dict)


class Dataset:
    """A dataset folder (LeRobot v3 layout plus meta/mavp/).

    Reads what mavp writes (formats 1 and 2, `meta.FORMAT_VERSION`) and LeRobot v3 datasets
    written by other tools: several episodes per data and video file, the episodes table's
    chunk and file indices, `dataset_from_index` .. `dataset_to_index` and each video's
    `from_timestamp`. A format-1 dataset's action parts (one column each) are read as the one
    `action` feature of format 2.
    """

    def __init__(self, root: str | Path, verify: bool = True):
        self._root = Path(root)
        self._verify = verify
        if not self._root.is_dir():
            raise DatasetError(f"{self._root}: no such dataset folder")
        self.refresh()

    def refresh(self) -> None:
        """Reread meta/ (episodes committed since are then visible)."""
        info_path = self._root / INFO_PATH
        self._info = read_json(info_path)
        if not isinstance(self._info, dict):
            raise DatasetError(f"{info_path}: not a JSON object")
        self._spec = spec_from_info(self._info, info_path)
        format_path = self._root / MAVP_DIR / f"{FORMAT_NAME}.json"
        self._format = read_json(format_path) if format_path.exists() else None
        if self._format is not None and not isinstance(self._format, dict):
            raise DatasetError(f"{format_path}: not a JSON object")
        self._version = format_version(self._info, self._format, format_path)
        # mavp's writer wrote the episodes table: its size and ground-truth columns are the
        # dataset's own (else another tool's copy of them, see the module docstring).
        self._mavp_columns = self._version is not None
        stored = self._spec.vector_features
        # Format 1 stored each action part in a column of its own.
        self._legacy_action = F.ACTION not in stored and all(k in stored for k in F.ACTION_PARTS)
        self._vectors = dict(stored)
        if self._legacy_action:
            self._vectors = {}
            for key, value in stored.items():
                if key == next(iter(F.ACTION_PARTS)):
                    self._vectors[F.ACTION] = (F.ACTION_DIM, list(F.ACTION_NAMES))
                elif key not in F.ACTION_PARTS:
                    self._vectors[key] = value
        # The episodes table first: tasks.parquet is written before it, so it holds every task.
        rows = []
        for path in self._episodes_files():
            table = read_parquet(path).to_pylist()
            for column in ("episode_index", "tasks", "length", "data/chunk_index",
                           "data/file_index"):
                if table and column not in table[0]:
                    raise DatasetError(f"{path}: column {column!r} is missing")
            rows += table
        self._rows = {int(row["episode_index"]): row for row in rows}
        self._tasks = tasks_from_table(read_parquet(self._root / TASKS_PATH),
                                       self._root / TASKS_PATH)
        # after the episodes table: an entry is written before its episode's row
        self._sums = DatasetChecksums.load(self._root)
        # Checksums are part of format 2: a format-2 dataset without them is refused; a
        # format-1 or foreign (LeRobot-written) dataset has none and reads unverified, unless
        # they were recorded for it ('mavp dataset verify --stamp'), which are then checked.
        self._checked = self._verify and (self._sums is not None
                                          or self._version == FORMAT_VERSION)
        if self._checked:
            if self._sums is None:
                raise DatasetError(f"{self._root / CHECKSUMS_PATH}: missing, the dataset records no "
                                   f"checksums (written before mavp recorded them); {stamp_hint(self._root)}")
            if self._sums.meta_episodes == len(self._rows) and not writer_active(self._root):
                problem = check_meta(self._root, self._sums, VERIFIED)
                if problem:
                    raise DatasetError(problem)
        # Each file: the bytes it had after the last commit that named it, and how many
        # episodes it holds; the files the last episode names may have grown since (an
        # unfinished commit appended to them).
        self._files: dict[str, tuple[int | None, int]] = {}
        ordered = [self._rows[i] for i in sorted(self._rows)]
        for row in ordered:
            for relpath, size in self._row_files(row).values():
                users = self._files.get(relpath, (None, 0))[1]
                self._files[relpath] = (size, users + 1)
        self._growable = set()
        if ordered and self._format is not None:
            last = self._row_files(ordered[-1])
            for name, (relpath, _) in last.items():
                kind = "data" if name == "data" else "video"
                if name != "ground_truth" and self._format.get(f"{kind}_files_size_in_mb"):
                    self._growable.add(relpath)
        self._grown: set[str] = set()
        self._structure: dict[str, str | None] = {}  # relpath -> structure problem
        self._table_cache: tuple[Path, Any] | None = None
        self._index_cache: dict[Path, np.ndarray] = {}
        # Episode -> {file name: why it is unreadable}, from a size and (where recorded)
        # checksum check of every file.
        self._broken: dict[int, dict[str, str]] = {}
        for index, row in self._rows.items():
            problems = self._check_files(row)
            if problems:
                self._broken[index] = problems

    # --- metadata ---------------------------------------------------------------------------

    @property
    def root(self) -> Path:
        return self._root

    @property
    def info(self) -> dict[str, Any]:
        return self._info

    @property
    def format_version(self) -> int | None:
        """mavp's dataset format (1, 2), or None for a dataset another tool wrote."""
        return self._version

    @property
    def packing(self) -> Packing:
        """How the writer packed episodes into files (`Packing()`: one episode per file)."""
        fmt = self._format or {}
        return Packing(fmt.get("data_files_size_in_mb"), fmt.get("video_files_size_in_mb"))

    @property
    def fps(self) -> float:
        return self._spec.fps

    @property
    def robot_type(self) -> str | None:
        return self._info.get("robot_type")

    @property
    def cameras(self) -> list[str]:
        return list(self._spec.cameras)

    @property
    def camera_shapes(self) -> dict[str, tuple[int, int]]:
        """camera -> (H, W) pixels."""
        return dict(self._spec.cameras)

    @property
    def vector_features(self) -> dict[str, tuple[int, list[str]]]:
        """key -> (dim, component names) of each per-frame vector (`Episode.frames`)."""
        return dict(self._vectors)

    @property
    def video_configs(self) -> dict[str, VideoConfig]:
        """camera -> how its video was encoded."""
        return dict(self._spec.video)

    @property
    def tasks(self) -> list[str]:
        return list(self._tasks)

    @property
    def episode_indices(self) -> list[int]:
        """Committed episodes whose files are all present and whole."""
        return sorted(i for i in self._rows if i not in self._broken)

    @property
    def unreadable(self) -> dict[int, str]:
        """Committed episodes whose files are missing or truncated -> the reason."""
        return {index: next(iter(problems.values())) for index, problems in self._broken.items()}

    @property
    def grown_files(self) -> list[Path]:
        """Shared files that an unfinished commit added to (their committed episodes read;
        the writer cuts them back on append)."""
        return sorted(self._root / relpath for relpath in self._grown)

    def length(self, index: int) -> int:
        return int(self._row(index)["length"])

    def success(self, index: int) -> bool:
        return bool(self._row(index).get("success"))

    def task(self, index: int) -> str:
        tasks = self._row(index).get("tasks") or [""]
        return tasks[0]

    def has_ground_truth(self, index: int) -> bool:
        return "ground_truth" in self._row_files(self._row(index))

    def episode_stats(self, index: int) -> dict[str, dict[str, list]]:
        """The stats the episodes table holds for one episode (`stats.py`'s layout)."""
        return row_stats(self._spec, self._row(index))

    @property
    def calibration(self) -> dict[str, Any] | None:
        return self.mavp_meta("calibration")

    def mavp_meta(self, name: str) -> dict[str, Any] | None:
        """meta/mavp/<name>.json, or None where there is none."""
        name = check_meta_name(name.removesuffix(".json"), "mavp_meta")
        path = self._root / MAVP_DIR / f"{name}.json"
        return read_json(path) if path.exists() else None

    def mavp_meta_names(self) -> list[str]:
        """The meta/mavp/*.json metadata, less the writer's own format.json."""
        folder = self._root / MAVP_DIR
        if not folder.is_dir():
            return []
        return sorted(p.stem for p in folder.glob("*.json")
                      if p.stem not in (FORMAT_NAME, CHECKSUMS_NAME))

    @property
    def file_check(self) -> str:
        """How the episode files are checked when the dataset is opened: "sha256" (against
        checksums.json), "size" (the sizes the episodes table recorded: format 1) or
        "structure" (another tool's dataset: whole parquet files and MP4 boxes)."""
        if self._checked:
            return "sha256"
        return "size" if self._mavp_columns else "structure"

    @property
    def foreign_size_columns(self) -> list[str]:
        """mavp's size columns that another tool kept in the episodes table although they
        describe the files it read (not used, see the module docstring); [] otherwise."""
        if self._mavp_columns or not self._rows:
            return []
        row = next(iter(self._rows.values()))
        return sorted(k for k, v in row.items() if k.endswith(SIZE_COLUMN_SUFFIX) and v is not None)

    @property
    def checksummed(self) -> bool:
        """Whether the dataset records checksums (every mavp format-2 dataset does)."""
        return self._sums is not None

    def checksum(self, index: int, name: str) -> str | None:
        """The recorded sha256 of an episode's file (name "data", "ground_truth" or a camera)."""
        if self._sums is None:
            return None
        return self._sums.files.get(self.file_path(index, name).relative_to(self._root).as_posix())

    def mavp_file_path(self, name: str) -> Path | None:
        """Path of meta/mavp/<name> (e.g. "robot.urdf"), or None where there is none."""
        path = self._root / MAVP_DIR / check_meta_name(name, "mavp_files")
        return path if path.is_file() else None

    def mavp_file_names(self) -> list[str]:
        """Files under meta/mavp/ other than the .json metadata and ground truth."""
        folder = self._root / MAVP_DIR
        if not folder.is_dir():
            return []
        return sorted(p.name for p in folder.iterdir() if p.is_file() and p.suffix != ".json"
                      and ".tmp-" not in p.name)

    def file_path(self, index: int, name: str) -> Path:
        """Path of an episode's file: name "data", "ground_truth" or a camera. Where episodes
        share files, other episodes' frames are in it too (`video_span`, `episode`)."""
        files = self._row_files(self._row(index))
        if name not in files:
            raise DatasetError(f"episode {index} has no {name!r} file (has {sorted(files)})")
        return self._root / files[name][0]

    def shares_files(self, index: int) -> bool:
        """Whether any of the episode's data or video files holds other episodes too."""
        return any(self._files[relpath][1] > 1 for name, (relpath, _) in
                   self._row_files(self._row(index)).items() if name != "ground_truth")

    def video_span(self, index: int, camera: str) -> tuple[float, float]:
        """(from_timestamp, to_timestamp) in seconds: the episode's part of its video file."""
        row = self._row(index)
        prefix = f"videos/{F.image_key(camera)}"
        start = float(row.get(f"{prefix}/from_timestamp") or 0.0)
        end = row.get(f"{prefix}/to_timestamp")
        return start, float(end) if end is not None else start + self.length(index) / self.fps

    # --- episode contents -------------------------------------------------------------------

    def episode(self, index: int) -> Episode:
        row = self._readable_row(index, "data")
        path = self.file_path(index, "data")
        table = self._episode_rows(row, path)
        length = int(row["length"])
        frames = {key: column_array(table, key, path).astype(np.float32, copy=False)
                  for key in self._spec.vector_features}
        if self._legacy_action:
            frames[F.ACTION] = F.join_action({key: frames.pop(key) for key in F.ACTION_PARTS})
            frames = {key: frames[key] for key in self._vectors}
        frames["timestamp"] = column_array(table, "timestamp", path).astype(np.float64)
        try:
            extra = json.loads(row.get("mavp/extra") or "{}")
        except json.JSONDecodeError as e:
            raise DatasetError(f"{self._root / EPISODES_PATH}: episode {index}'s mavp/extra "
                               f"is not JSON ({e})") from None
        return Episode(index=index, task=self.task(index), success=bool(row.get("success")),
                       fps=self.fps, length=length, frames=frames, extra=extra)

    def images(self, index: int, camera: str, size: tuple[int, int] | None = None,
               frames: np.ndarray | None = None) -> np.ndarray:
        """(T, H, W, 3) uint8 RGB of one camera, in frame order; size=(W, H) resizes
        (cv2.INTER_AREA); frames: indices to decode (any order), seeking past the rest."""
        with self._video(index, camera) as reader:
            gop = self._spec.video[camera].gop
            return reader.read(frames, size=size, seek_gap=gop)

    def iter_images(self, index: int, camera: str,
                    size: tuple[int, int] | None = None) -> Iterator[np.ndarray]:
        """Each frame of one camera in order, (H, W, 3) uint8 RGB, decoded as it is read."""
        with self._video(index, camera) as reader:
            yield from reader.iter_rgb(size)

    def ground_truth(self, index: int) -> dict[str, np.ndarray] | None:
        """Simulator ground truth: key -> (T, ...) arrays, or None for a real-robot episode."""
        if not self.has_ground_truth(index):
            return None
        row = self._readable_row(index, "ground_truth")
        path = self.file_path(index, "ground_truth")
        table = read_parquet(path)
        if table.num_rows != row["length"]:
            raise DatasetError(f"{path}: {table.num_rows} rows, the episode has {row['length']}")
        return ground_truth_arrays(table, path)

    def check_episode(self, index: int) -> str | None:
        """Why an episode is not readable (its files' headers checked), or None."""
        row = self._row(index)
        problems = self._check_files(row)
        if problems:
            return next(iter(problems.values()))
        for name, (relpath, _) in self._row_files(row).items():
            path = self._root / relpath
            try:
                if name in self._spec.cameras:
                    self._video(index, name, check_size=False).close()
                elif name == "data":
                    self._episode_rows(row, path, index_only=True)
                else:
                    rows = pq.read_metadata(path).num_rows
                    if rows != row["length"]:
                        return f"{path}: {rows} rows, the episode has {row['length']}"
            except DatasetError as e:
                return str(e)
            except Exception as e:  # pyarrow's footer errors (ArrowInvalid, OSError)
                return f"{path}: not a readable parquet file ({e})"
        return None

    # --- internals --------------------------------------------------------------------------

    def _episodes_files(self) -> list[Path]:
        files = sorted((self._root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        return files or [self._root / EPISODES_PATH]  # missing: read_parquet names it

    def _row_files(self, row: dict[str, Any]) -> dict[str, tuple[str, int | None]]:
        try:
            return episode_files(self._spec, row, self._info, self._mavp_columns)
        except (KeyError, TypeError, ValueError) as e:
            raise DatasetError(f"{self._root / EPISODES_PATH}: episode {row.get('episode_index')}"
                               f" lacks its file indices ({type(e).__name__}: {e})") from None

    def _row(self, index: int) -> dict[str, Any]:
        try:
            return self._rows[int(index)]
        except KeyError:
            raise DatasetError(
                f"{self._root}: no episode {index} (committed: {len(self._rows)})"
            ) from None

    def _readable_row(self, index: int, name: str) -> dict[str, Any]:
        """The episode's row, if its file `name` passed the size check."""
        row = self._row(index)
        reason = self._broken.get(index, {}).get(name)
        if reason:
            raise DatasetError(reason)
        return row

    def _episode_rows(self, row: dict[str, Any], path: Path, index_only: bool = False):
        """The rows of `path` that are the episode's: `index` in dataset_from_index ..
        dataset_to_index (where the table has them, else `episode_index`), checked against
        its length. index_only: only count them (reads two columns)."""
        episode, length = int(row["episode_index"]), int(row["length"])
        if index_only:
            if path not in self._index_cache:
                table = read_parquet(path, columns=["episode_index"])
                self._index_cache[path] = column_array(table, "episode_index", path)
            found = int((self._index_cache[path] == episode).sum())
            if found != length:
                raise DatasetError(f"{path}: {found} rows of episode {episode}, the episode "
                                   f"has {length}")
            return None
        if self._table_cache is None or self._table_cache[0] != path:
            self._table_cache = (path, read_parquet(path))
        table = self._table_cache[1]
        if "index" in table.column_names and row.get("dataset_from_index") is not None:
            start, end = int(row["dataset_from_index"]), int(row["dataset_to_index"])
            index = table.column("index")
            mask = pc.and_(pc.greater_equal(index, start), pc.less(index, end))
        else:
            mask = pc.equal(table.column("episode_index"), episode)
        rows = table.filter(mask)
        if rows.num_rows != length:
            raise DatasetError(f"{path}: {rows.num_rows} rows of episode {episode}, the episode "
                               f"has {length}")
        if "episode_index" in rows.column_names and rows.num_rows and not pc.all(
                pc.equal(rows.column("episode_index"), episode)).as_py():
            raise DatasetError(f"{path}: rows {row['dataset_from_index']} .. "
                               f"{row['dataset_to_index']} are not all episode {episode}'s")
        return rows

    def _video(self, index: int, camera: str, check_size: bool = True) -> VideoReader:
        if camera not in self._spec.cameras:
            raise DatasetError(f"{self._root}: no camera {camera!r} (cameras: {self.cameras})")
        row = self._readable_row(index, camera) if check_size else self._row(index)
        path = self.file_path(index, camera)
        length = int(row["length"])
        start, _ = self.video_span(index, camera)
        relpath = self._row_files(row)[camera][0]
        if self._files[relpath][1] == 1 and start == 0.0 and relpath not in self._grown:
            return VideoReader(path, expected_frames=length)  # the episode's own file
        return VideoReader(path, start_s=start, length=length)

    def _check_files(self, row: dict[str, Any]) -> dict[str, str]:
        problems = {}
        for name, (relpath, _) in self._row_files(row).items():
            path = self._root / relpath
            size = self._files[relpath][0]
            try:
                actual = path.stat().st_size
            except FileNotFoundError:
                problems[name] = f"{path}: file is missing"
                continue
            if size is not None and actual != size:
                if not (actual > size and relpath in self._growable):
                    problems[name] = (f"{path}: {actual} bytes, {size} were written "
                                      "(truncated or modified)")
                    continue
                self._grown.add(relpath)
            if size is None:  # no size recorded, or another tool's: the structure check
                if relpath not in self._structure:
                    check = mp4_problem if relpath.endswith(".mp4") else parquet_problem
                    self._structure[relpath] = check(path)
                if self._structure[relpath]:
                    problems[name] = self._structure[relpath]
                    continue
            if self._checked:
                problem = self._check_sum(relpath, VERIFIED)
                if problem:
                    problems[name] = problem
        return problems

    def _check_sum(self, relpath: str, cache: VerifiedCache) -> str | None:
        sums = self._sums
        expected = sums.files.get(relpath) if sums is not None else None
        if expected is None:
            return (f"{self._root / relpath}: has no checksum in {self._root / CHECKSUMS_PATH} "
                    "(every episode file has one)")
        # A shared file that a commit under way is replacing may have its new bytes already
        # (`DatasetChecksums.pending`).
        pending = sums.pending.get(relpath)
        return cache.matches(self._root / relpath, expected if pending is None
                             else (expected, pending))

    def verify(self) -> tuple[str | None, dict[int, list[str]], dict[int, str | None]]:
        """Hash every file now (no cache): (the meta/ problem or None, episode -> files
        checked, episode -> its first problem or None). Needs the dataset's checksums."""
        if self._sums is None:
            raise DatasetError(f"{self._root / CHECKSUMS_PATH}: missing, the dataset records no "
                               f"checksums; {stamp_hint(self._root)}")
        cache = VerifiedCache()
        if self._sums.meta_episodes != len(self._rows) or writer_active(self._root):
            meta = (f"{self._root / CHECKSUMS_PATH}: meta/ checksums are not current (a recording is "
                    "in progress or was interrupted: finish it with --resume)")
        else:
            meta = check_meta(self._root, self._sums, cache)
        files, problems = {}, {}
        for index, row in sorted(self._rows.items()):
            problem = None
            rels = [rel for rel, _ in self._row_files(row).values()]
            for rel in rels:
                problem = self._check_sum(rel, cache)
                if problem:
                    break
            files[index], problems[index] = rels, problem
        return meta, files, problems

    def episode_relpaths(self) -> dict[int, list[str]]:
        """Each committed episode's files, relative to the root."""
        return {index: [rel for rel, _ in self._row_files(row).values()]
                for index, row in sorted(self._rows.items())}


def check_meta(root: Path, sums: DatasetChecksums, cache: VerifiedCache) -> str | None:
    """Why meta/ does not match its recorded checksums, or None."""
    for rel in sorted(set(meta_files(root)) | set(sums.meta)):
        expected = sums.meta.get(rel)
        if expected is None:
            return (f"{root / rel}: has no checksum in {root / CHECKSUMS_PATH} (every file the "
                    "dataset's writer puts under meta/ has one: was it added by hand?); remove it")
        problem = cache.matches(root / rel, expected)
        if problem:
            return problem + ("; restore it, re-record or re-import the dataset (an edit in place by "
                              "another tool, e.g. LeRobot's dataset tools, looks the same as damage: "
                              "'mavp dataset import' of the edited dataset takes it in)")
    return None


def readable_episodes(dataset, skip_unreadable: bool = False, stage: str = "this stage",
                      log=None) -> list[int]:
    """The dataset's readable episodes for a stage that reads all of them. An unreadable
    episode (missing or truncated files) is never left out silently: without
    ``skip_unreadable`` it is a DatasetError listing them; with it, ``log`` (default: the
    ``mavp`` logger's warning) is told which were skipped and why."""
    unreadable = dict(getattr(dataset, "unreadable", {}) or {})
    if not unreadable:
        return list(dataset.episode_indices)
    listed = "; ".join(f"episode {i}: {why}" for i, why in sorted(unreadable.items()))
    if not skip_unreadable:
        raise DatasetError(f"{getattr(dataset, 'root', 'dataset')}: {len(unreadable)} unreadable "
                           f"episode(s) ({listed}); {stage} does not leave them out silently: "
                           "repair or re-record them, or pass --skip-unreadable "
                           "(skip_unreadable=True) to go on without them")
    if log is None:
        import logging

        log = logging.getLogger("mavp").warning
    log(f"{stage}: skipping {len(unreadable)} unreadable episode(s) of "
        f"{getattr(dataset, 'root', 'the dataset')} ({listed})")
    return list(dataset.episode_indices)
