"""A new dataset from an existing one with extra per-frame vectors (relabelling).

Videos and ground truth are hard-linked where the filesystem allows (else copied), or, where
episodes share a video file, the episode's span of it remuxed: they are never re-encoded, so
the derived dataset's images are the source's, bit for bit. The derived dataset packs its
episodes as the source did.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from mavp.data.columns import vector_column
from mavp.data.errors import InvalidEpisodeError
from mavp.data.features import image_key
from mavp.data.layout import STAGED_PREFIX, atomic_write_json, link_or_copy, write_parquet
from mavp.data.reader import Dataset
from mavp.data.staging import StagedEpisode, check_finite
from mavp.data.stats import compute_stats, image_stats, sample_indices
from mavp.data.video import concat_videos
from mavp.data.writer import DatasetWriter
from mavp.integrity import sha256_file


def derive_dataset(
    src: Dataset,
    out: str | Path,
    new_vectors: Mapping[int, Mapping[str, np.ndarray]],
    new_features: Mapping[str, tuple[int, list[str]]],
    mavp_meta: Mapping[str, Mapping[str, Any]] | None = None,
    episodes: list[int] | None = None,
) -> Path:
    """Write `out`: the episodes of `src` (all readable ones, or `episodes`, renumbered from
    0 in the given order) with the vector columns of `new_features` added (or replaced where
    `src` has the key). new_vectors: source episode index -> {key: (T, D) array}.
    The meta/mavp/ files of `src` are kept, `mavp_meta` entries added or replaced, and
    meta/mavp/derived_from.json records the source. Returns `out`."""
    out = Path(out)
    episodes = list(src.episode_indices if episodes is None else episodes)
    features = dict(src.vector_features)
    for key, (dim, names) in new_features.items():
        features[key] = (int(dim), list(names))
    meta = {name: src.mavp_meta(name) for name in src.mavp_meta_names()}
    meta.update(mavp_meta or {})
    meta["derived_from"] = {"path": str(src.root.resolve()), "episodes": episodes}
    files = {name: src.mavp_file_path(name) for name in src.mavp_file_names()}

    with DatasetWriter(out, src.fps, src.camera_shapes, features, mavp_meta=meta,
                       mavp_files=files, video=src.video_configs,
                       robot_type=src.robot_type or "unknown", packing=src.packing) as writer:
        spec_id = writer.spec.spec_id
        for index in episodes:
            episode = src.episode(index)
            vectors = dict(episode.frames)
            timestamps = vectors.pop("timestamp")
            vectors.update(_new_vectors(index, episode.length, new_vectors, new_features))
            staged = _stage_links(writer.staging_dir, spec_id, src, index, episode.task,
                                  episode.success, episode.extra, timestamps,
                                  {key: vectors[key] for key in features})
            writer.commit(staged)
    return out


def _new_vectors(index, length, new_vectors, new_features) -> dict[str, np.ndarray]:
    given = new_vectors.get(index)
    if given is None:
        raise InvalidEpisodeError(f"new_vectors: no entry for source episode {index}")
    unknown = sorted(set(given) - set(new_features))
    if unknown:
        raise InvalidEpisodeError(f"new_vectors[{index}]: {unknown} are not in new_features")
    out = {}
    for key, (dim, names) in new_features.items():
        if key not in given:
            raise InvalidEpisodeError(f"new_vectors[{index}]: {key!r} is missing")
        values = np.asarray(given[key])
        if values.shape != (length, dim):
            raise InvalidEpisodeError(
                f"new_vectors[{index}][{key!r}]: expected shape ({length}, {dim}), "
                f"got {values.shape}"
            )
        with np.errstate(over="ignore"):
            values = values.astype(np.float32)
        check_finite(f"new_vectors[{index}][{key!r}]", values, list(names))
        out[key] = values
    return out


def _image_stats(src: Dataset, index: int) -> dict:
    """The source episode's image stats: from its episodes table, or (a dataset written
    before they were recorded) from its decoded video's sampled frames."""
    recorded = src.episode_stats(index)
    out = {}
    for camera in src.cameras:
        key = image_key(camera)
        if key in recorded and "q01" in recorded[key]:
            out[key] = recorded[key]
        else:
            frames = src.images(index, camera, frames=sample_indices(src.length(index)))
            out[key] = image_stats(frames, sampled=True)
    return out


def _stage_links(staging_dir: Path, spec_id: str, src: Dataset, index: int, task: str,
                 success: bool, extra: dict, timestamps: np.ndarray,
                 vectors: dict[str, np.ndarray]) -> StagedEpisode:
    """A staged episode whose videos and ground truth are links to the source's files."""
    folder = Path(tempfile.mkdtemp(prefix=STAGED_PREFIX, dir=staging_dir))
    try:
        columns: dict[str, Any] = {key: vector_column(v) for key, v in vectors.items()}
        columns["timestamp"] = pa.array(timestamps, pa.float32())
        columns["frame_index"] = pa.array(np.arange(len(timestamps)), pa.int64())
        frames_file = folder / "frames.parquet"
        write_parquet(frames_file, pa.table(columns))
        video_files, checksums = {}, {}
        for camera in src.cameras:
            dst = folder / f"{camera}.mp4"
            video_files[camera] = str(dst)
            start, _ = src.video_span(index, camera)
            if src.shares_files(index) or start:
                # The episode's span of a shared file, remuxed (not re-encoded): a new file,
                # hashed as written.
                first = int(round(start * src.fps))
                concat_videos([(src.file_path(index, camera), len(timestamps), first)], dst)
                checksums[camera] = sha256_file(dst)
            else:
                link_or_copy(src.file_path(index, camera), dst)
                digest = src.checksum(index, camera)   # verified when src was opened
                if digest is not None:
                    checksums[camera] = digest
        gt_file = None
        if src.has_ground_truth(index):
            gt_file = str(folder / "ground_truth.parquet")
            link_or_copy(src.file_path(index, "ground_truth"), Path(gt_file))
            digest = src.checksum(index, "ground_truth")
            if digest is not None:
                checksums["ground_truth"] = digest
        staged = StagedEpisode(
            path=str(folder), spec_id=spec_id, length=len(timestamps), task=task,
            success=success, frames_file=str(frames_file), video_files=video_files,
            ground_truth_file=gt_file, extra=extra,
            stats={**compute_stats(vectors), **_image_stats(src, index)},
            checksums=checksums,
        )
        atomic_write_json(folder / "staged.json", asdict(staged))
        return staged
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
