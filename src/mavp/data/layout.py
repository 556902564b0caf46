"""Where each file of a dataset lives (LeRobot v3 layout), and how files are replaced safely.

Data and video files are numbered as LeRobot numbers them: file indices run 0 .. 999 in a
chunk, then the next chunk begins (`next_file`). By default each episode has its own data file
and videos (episode i in chunk i // 1000, file i % 1000); a packing writer puts several
episodes into one file, and the episodes table says which file, which rows
(dataset_from_index .. dataset_to_index) and which span of each video (from_timestamp ..
to_timestamp) is each episode's. Every file that a reader may open is written under a
temporary name, fsynced and renamed into place, so a killed recorder leaves only whole files
behind (plus temporary leftovers, which `find_leftovers` reports and the writer deletes on
resume).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import shutil
import time
import uuid
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from mavp.data.errors import DatasetError
from mavp.integrity import write_hashed

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
GROUND_TRUTH_PATH = "meta/mavp/ground_truth/episode_{episode_index:06d}.parquet"
INFO_PATH = "meta/info.json"
TASKS_PATH = "meta/tasks.parquet"
STATS_PATH = "meta/stats.json"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
MAVP_DIR = "meta/mavp"
STAGING_DIR = ".staging"
STAGING_SPEC = "spec.json"
WRITER_LOCK = "writer.lock"
STAGED_PREFIX = "episode-"
TMP_MARK = ".tmp-"

_DATA_RE = re.compile(r"^data/chunk-(\d+)/file-(\d+)\.parquet$")
_VIDEO_RE = re.compile(r"^videos/[^/]+/chunk-(\d+)/file-(\d+)\.mp4$")
_GT_RE = re.compile(r"^meta/mavp/ground_truth/episode_(\d+)\.parquet$")


def chunk_and_file(episode_index: int) -> tuple[int, int]:
    """The (chunk, file) of an episode that has files of its own."""
    return episode_index // CHUNKS_SIZE, episode_index % CHUNKS_SIZE


def next_file(chunk: int, file: int) -> tuple[int, int]:
    """The (chunk, file) after (chunk, file) (LeRobot's `update_chunk_file_indices`)."""
    return (chunk + 1, 0) if file + 1 >= CHUNKS_SIZE else (chunk, file + 1)


def data_relpath(episode_index: int) -> str:
    chunk, file = chunk_and_file(episode_index)
    return DATA_PATH.format(chunk_index=chunk, file_index=file)


def video_relpath(episode_index: int, video_key: str) -> str:
    chunk, file = chunk_and_file(episode_index)
    return VIDEO_PATH.format(video_key=video_key, chunk_index=chunk, file_index=file)


def ground_truth_relpath(episode_index: int) -> str:
    return GROUND_TRUTH_PATH.format(episode_index=episode_index)


def is_episode_file(relpath: str) -> bool:
    """Whether a path (relative to the root) names a data or video file."""
    return bool(_DATA_RE.match(relpath) or _VIDEO_RE.match(relpath))


def ground_truth_episode(relpath: str) -> int | None:
    """The episode a ground-truth file belongs to, else None."""
    match = _GT_RE.match(relpath)
    return int(match.group(1)) if match else None


def is_dataset_folder(root: str | Path) -> bool:
    """Whether ``root`` holds a mavp dataset (meta/info.json and meta/mavp/), or only what a
    writer killed before its first commit left (the staging folder): the markers by which the
    writing commands recognise a dataset of their own (``mavp.io_safety``)."""
    root = Path(root)
    if (root / INFO_PATH).is_file() and (root / MAVP_DIR).is_dir():
        return True
    return root.is_dir() and {p.name for p in root.iterdir()} == {STAGING_DIR}


def check_meta_name(name: str, what: str) -> str:
    """A file name under meta/mavp/: one path component, not the ground-truth folder."""
    if (not name or "/" in name or "\\" in name or name.startswith(".")
            or name in ("ground_truth", "checksums", "checksums.json")):
        raise ValueError(
            f"{what} name {name!r} must be a plain file name (no '/', not hidden, "
            "not 'ground_truth' or 'checksums')"
        )
    return name


# --- durable writes -------------------------------------------------------------------------

def temp_path(path: Path) -> Path:
    return path.with_name(f"{path.name}{TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_parquet(path: Path, table: pa.Table) -> str:
    """Write and fsync `table` at `path` (no rename: for files private to one process);
    returns the sha256 of the bytes written (see `mavp.data.checksums`)."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return write_hashed(path, sink.getvalue().to_pybytes())


def atomic_write_parquet(path: Path, table: pa.Table) -> str:
    """`write_parquet` under a temporary name, then renamed into place; the sha256."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        digest = write_parquet(tmp, table)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    fsync_dir(path.parent)
    return digest


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    fsync_dir(path.parent)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def move_into_place(src: Path, dst: Path) -> None:
    """Rename `src` to `dst`; across filesystems, copy to a temporary name and rename."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.replace(src, dst)
    except OSError as e:
        if e.errno != errno.EXDEV:
            raise
        tmp = temp_path(dst)
        try:
            shutil.copyfile(src, tmp)
            fsync_file(tmp)
            os.replace(tmp, dst)
        finally:
            tmp.unlink(missing_ok=True)
        src.unlink()
    fsync_dir(dst.parent)


def link_or_copy(src: Path, dst: Path) -> None:
    """Hard-link `src` at `dst` where the filesystem allows it, else copy it."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)
        fsync_file(dst)


# --- reads that name the file on failure ----------------------------------------------------

def read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: file is missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: not readable JSON ({e})") from None


def parquet_problem(path: Path) -> str | None:
    """Why `path` is not a whole parquet file by its structure (the "PAR1" magic at both ends,
    a footer that fits in the file), or None: the check that is left for a file whose size
    was not recorded, cheap (12 bytes read) and catching any truncation."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(4)
            f.seek(max(size - 8, 0))
            tail = f.read(8)
    except FileNotFoundError:
        return f"{path}: file is missing"
    except OSError as e:
        return f"{path}: not readable ({e})"
    if size < 12 or head != b"PAR1" or tail[4:] != b"PAR1":
        return f"{path}: {size} bytes, not a whole parquet file (no PAR1 footer: truncated or modified)"
    footer = int.from_bytes(tail[:4], "little")
    if footer + 12 > size:
        return f"{path}: {size} bytes, its parquet footer claims {footer} (truncated or modified)"
    return None


def read_parquet(path: Path, columns: list[str] | None = None) -> pa.Table:
    try:
        return pq.read_table(path, columns=columns)
    except FileNotFoundError:
        raise DatasetError(f"{path}: file is missing") from None
    except (OSError, pa.ArrowException) as e:
        raise DatasetError(f"{path}: not a readable parquet file ({e})") from None


# --- the recorder's lock and its leftovers --------------------------------------------------

class WriterLock:
    """An exclusive flock on DATA/.staging/writer.lock, held while a writer is open; the lock
    file is deleted on release, so a finished recording leaves no staging files."""

    def __init__(self, staging_dir: Path):
        staging_dir.mkdir(parents=True, exist_ok=True)
        self._path = staging_dir / WRITER_LOCK
        self._fd: int | None = None
        # A few tries: `writer_active` (dataset_info) holds a shared lock for a moment.
        for attempt in range(10):
            fd = os.open(self._path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                if attempt < 9:
                    time.sleep(0.05)
                continue
            # A writer that released meanwhile deleted the file we locked: lock the new one.
            try:
                same = os.fstat(fd).st_ino == os.stat(self._path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._fd = fd
                return
            os.close(fd)
        raise DatasetError(
            f"{self._path}: another DatasetWriter is recording into this dataset; close it first"
        )

    def release(self) -> None:
        if self._fd is not None:
            self._path.unlink(missing_ok=True)  # while still locked: no one else holds it
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def writer_active(root: Path) -> bool:
    """Whether a DatasetWriter holds this dataset's lock now (same machine or a shared FS)."""
    path = root / STAGING_DIR / WRITER_LOCK
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def staged_dirs(root: Path) -> list[Path]:
    """Episodes staged (whole or in part) but not committed."""
    staging = root / STAGING_DIR
    if not staging.is_dir():
        return []
    return sorted(p for p in staging.iterdir() if p.name.startswith(STAGED_PREFIX))


def find_leftovers(root: Path, committed_files: set[str], committed: set[int]) -> list[Path]:
    """Temporary files, data and video files that no committed episode names
    (`committed_files`: paths relative to the root), and ground truth of episodes that were
    never committed."""
    found: list[Path] = []
    for top in ("data", "videos", "meta"):
        for dirpath, _dirnames, filenames in os.walk(root / top):
            for name in filenames:
                path = Path(dirpath) / name
                if TMP_MARK in name:
                    found.append(path)
                    continue
                relpath = path.relative_to(root).as_posix()
                if is_episode_file(relpath) and relpath not in committed_files:
                    found.append(path)
                episode = ground_truth_episode(relpath)
                if episode is not None and episode not in committed:
                    found.append(path)
    return sorted(found)
