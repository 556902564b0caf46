"""Content checksums of a dataset's files: ``meta/mavp/checksums.json``.

A layer beside the layout: every file is named by its path relative to the dataset root, so
it holds whatever files the layout puts episodes in::

    {"schema": "mavp.dataset_checksums/1",
     "files": {"data/chunk-000/file-000.parquet": "sha256:...",       # episode files: data,
               "videos/observation.images.head_left/...": "sha256:..."},  # videos, ground truth
     "meta": {"meta/info.json": "sha256:...", "meta/mavp/calibration.json": "sha256:..."},
     "meta_episodes": 20,
     "pending": {}}

The writer hashes each episode file from the bytes it writes (a video right after encoding),
and adds its entries before the episode's commit point (its row in the episodes table), so a
committed episode always has them. A data or video file that several episodes share
(packing) is replaced at each commit: its new digest goes into ``pending`` before the new
bytes are renamed into place, and into ``files`` once every file of the commit is in place,
so a reader accepts either while a commit is under way; a resume that cuts such a file back
records the digest of the bytes it writes. ``meta`` holds every other file under ``meta/``, rewritten
after each commit together with ``meta_episodes``, the number of episodes it was taken at
(``null`` while a commit is under way): a reader checks ``meta`` when that number equals the
committed episodes and no writer holds the dataset, i.e. never against a commit in progress or
one a killed recorder left half done.

``Dataset`` checks every committed episode's files when it opens the dataset: an episode with
a mismatch, or without a checksum, is unreadable (and named, as a missing or truncated file
is). A file that one process has verified is not hashed again while its size, mtime and inode
stay the same (``VerifiedCache``); ``verify_dataset`` (``mavp dataset verify``) always hashes.
Checksums are part of mavp's dataset format 2: such a dataset without ``checksums.json`` is
refused with the command that records them for files one trusts (``stamp_dataset``). A
format-1 dataset or one written by another tool (LeRobot) never had them: it reads with the
size check only until they are recorded with that command.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from mavp.data.errors import DatasetError
from mavp.data.layout import GROUND_TRUTH_PATH, MAVP_DIR, STAGING_DIR, TMP_MARK, atomic_write_json, read_json
from mavp.integrity import is_digest, sha256_file

SCHEMA = "mavp.dataset_checksums/1"
CHECKSUMS_NAME = "checksums"                       # meta/mavp/checksums.json
CHECKSUMS_PATH = f"{MAVP_DIR}/{CHECKSUMS_NAME}.json"
_GROUND_TRUTH_DIR = GROUND_TRUTH_PATH.rsplit("/", 1)[0]


def stamp_hint(root: Path) -> str:
    return (f"if you trust its files as they are, record their checksums with 'mavp dataset verify "
            f"{root} --stamp'; else re-record or re-import it")


@dataclass
class DatasetChecksums:
    files: dict[str, str] = field(default_factory=dict)   # episode files
    meta: dict[str, str] = field(default_factory=dict)    # everything else under meta/
    meta_episodes: int | None = 0
    # digests of files a commit under way is replacing (see the module docstring)
    pending: dict[str, str] = field(default_factory=dict)

    @classmethod
    def load(cls, root: Path) -> DatasetChecksums | None:
        """The dataset's checksums, or None where it has none (written before them)."""
        path = Path(root) / CHECKSUMS_PATH
        if not path.exists():
            return None
        doc = read_json(path)
        try:
            if doc["schema"] != SCHEMA:
                raise ValueError(f"schema {doc['schema']!r}, expected {SCHEMA!r}")
            files, meta, count = doc["files"], doc["meta"], doc["meta_episodes"]
            pending = doc.get("pending", {})
            if not (isinstance(files, dict) and isinstance(meta, dict)
                    and isinstance(pending, dict)
                    and all(is_digest(v) for v in (*files.values(), *meta.values(),
                                                   *pending.values()))
                    and (count is None or isinstance(count, int))):
                raise ValueError("files / meta must map paths to 'sha256:...' digests")
        except (KeyError, TypeError, ValueError) as e:
            raise DatasetError(f"{path}: not a valid checksums file ({type(e).__name__}: {e}); "
                               f"{stamp_hint(Path(root))}") from None
        return cls(dict(files), dict(meta), count, dict(pending))

    def write(self, root: Path) -> None:
        atomic_write_json(Path(root) / CHECKSUMS_PATH,
                          {"schema": SCHEMA, "files": dict(sorted(self.files.items())),
                           "meta": dict(sorted(self.meta.items())),
                           "meta_episodes": self.meta_episodes,
                           "pending": dict(sorted(self.pending.items()))})


def meta_files(root: Path) -> list[str]:
    """Every file under meta/ that ``meta`` covers: all but the checksums file, the per-episode
    ground truth (in ``files``) and temporary files; relative paths, sorted."""
    root = Path(root)
    found = []
    for dirpath, _dirs, names in os.walk(root / "meta"):
        for name in names:
            rel = (Path(dirpath) / name).relative_to(root).as_posix()
            if TMP_MARK in name or rel == CHECKSUMS_PATH or rel.startswith(_GROUND_TRUTH_DIR + "/"):
                continue
            found.append(rel)
    return sorted(found)


def hash_meta(root: Path) -> dict[str, str]:
    return {rel: sha256_file(Path(root) / rel) for rel in meta_files(root)}


def record_file(root: str | Path, path: str | Path) -> None:
    """Add the checksum of ``path``, a file just written under the dataset's meta/ by someone
    other than its writer (a command's record of its options), to the dataset's checksums."""
    root = Path(root)
    sums = DatasetChecksums.load(root)
    if sums is None:
        return  # a dataset without checksums stays one (the reader refuses it with the hint)
    rel = Path(path).resolve().relative_to(root.resolve()).as_posix()
    sums.meta[rel] = sha256_file(root / rel)
    sums.write(root)


class VerifiedCache:
    """Files this process has hashed and found as recorded: path -> (size, mtime_ns, inode,
    digest). A file changed since (size, mtime or inode differ) is hashed again."""

    def __init__(self):
        self._seen: dict[str, tuple[int, int, int, str]] = {}

    def clear(self) -> None:
        self._seen.clear()

    def matches(self, path: Path, expected: str | tuple[str, ...]) -> str | None:
        """None if ``path`` has the ``expected`` digest (or one of them), else why not."""
        accepted = (expected,) if isinstance(expected, str) else tuple(expected)
        try:
            st = path.stat()
        except FileNotFoundError:
            return f"{path}: file is missing"
        seen = self._seen.get(str(path))
        if seen is not None and seen[:3] == (st.st_size, st.st_mtime_ns, st.st_ino) \
                and seen[3] in accepted:
            return None
        actual = sha256_file(path)
        if actual not in accepted:
            return (f"{path}: checksum mismatch (sha256 differs from the one recorded when it was "
                    "written: the file was modified or damaged)")
        self._seen[str(path)] = (st.st_size, st.st_mtime_ns, st.st_ino, actual)
        return None


VERIFIED = VerifiedCache()


def stamp_dataset(root: str | Path, episode_files: dict[int, list[str]]) -> bool:
    """Record checksums for a dataset written before mavp recorded them, trusting its files
    as they are now; ``episode_files``: each committed episode's files (relative paths).
    False (nothing written) where it has checksums already."""
    root = Path(root)
    if DatasetChecksums.load(root) is not None:
        return False
    if (root / STAGING_DIR).is_dir() and any((root / STAGING_DIR).iterdir()):
        from mavp.data.layout import writer_active

        if writer_active(root):
            raise DatasetError(f"{root}: a writer is recording into it; stamp it once it is closed")
    files = {rel: sha256_file(root / rel) for rels in episode_files.values() for rel in rels
             if (root / rel).is_file()}
    DatasetChecksums(files, hash_meta(root), len(episode_files)).write(root)
    return True
