"""Reading LeRobot v3 datasets recorded on a real robot (pyarrow + PyAV; no ``lerobot`` package).

The v3 layout aggregates episodes: ``meta/info.json`` gives ``fps``, the ``features`` (dtype,
shape, component ``names``) and the ``data_path`` / ``video_path`` templates; the episodes
table ``meta/episodes/chunk-*/file-*.parquet`` gives, per episode, its ``length``, ``tasks``,
the data file (``data/chunk_index``, ``data/file_index``) whose rows with its ``episode_index``
hold its frames, and per video feature the video file (``videos/<key>/chunk_index``,
``file_index``) and the span of it (``from_timestamp`` .. ``to_timestamp``) that is the episode.

Frame times are the data file's ``timestamp`` column (seconds from the episode start); a
frame's image is the video frame at ``from_timestamp + timestamp``, or, for an image feature
stored in the data file (``dtype: image``, LeRobot's ``use_videos=False``), the PNG in that
frame's row.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from mavp.data.errors import DatasetError
from mavp.importers.config import RobotConfig, Signal
from mavp.importers.episode import RawEpisode, RawStream, pick_components

DEFAULT_NAMES = {"odometry": ["x", "y", "yaw"], "base_velocity": ["vx", "vy", "wz"]}


def _numeric(dtype) -> bool:
    """Whether a LeRobot feature dtype holds numbers (LeRobot's vector dtypes are numpy names)."""
    try:
        return np.issubdtype(np.dtype(str(dtype)), np.number) or np.dtype(str(dtype)) == np.bool_
    except TypeError:
        return False


class LeRobotSource:
    """A LeRobot v3 dataset folder, checked against the robot config on opening."""

    def __init__(self, root: str | Path, config: RobotConfig):
        self.root = Path(root)
        self.config = config
        info_path = self.root / "meta" / "info.json"
        try:
            import json

            self.info = json.loads(info_path.read_text())
        except (OSError, ValueError) as e:
            raise DatasetError(f"{info_path}: not readable JSON ({e})") from None
        version = str(self.info.get("codebase_version", ""))
        if not version.startswith("v3"):
            raise DatasetError(f"{info_path}: codebase_version {version!r}; mavp reads LeRobot v3 datasets "
                               "(convert v2.x with lerobot's convert_dataset_v21_to_v30 script)")
        for key in ("fps", "features", "data_path"):
            if key not in self.info:
                raise DatasetError(f"{info_path}: has no {key!r}")
        self.features: dict[str, Any] = self.info["features"]
        for signal in config.signals():
            if signal.kind != "feature":
                raise DatasetError(f"{config.path}: {signal.key} names topic {signal.source!r}; a LeRobot "
                                   "dataset needs feature:")
            if signal.source not in self.features:
                raise DatasetError(f"{info_path}: has no feature {signal.source!r} ({signal.key}); it has "
                                   f"{sorted(self.features)}")
            dtype = self.features[signal.source].get("dtype")
            is_image = signal.key.startswith("cameras.")
            if is_image != (dtype in ("video", "image")):
                raise DatasetError(f"{info_path}: feature {signal.source!r} ({signal.key}) has dtype {dtype}")
            if not is_image and not _numeric(dtype):
                raise DatasetError(f"{info_path}: feature {signal.source!r} ({signal.key}) has dtype {dtype}; "
                                   "a vector signal needs a numeric feature (float*, int*, uint*, bool)")
        self._picked = {s.key: self._pick(s) for s in config.signals() if not s.key.startswith("cameras.")}
        self.episodes_table = self._read_episodes()

    def _pick(self, signal: Signal) -> list[int]:
        feature = self.features[signal.source]
        shape = feature.get("shape") or [1]
        names = feature.get("names")
        if isinstance(names, dict):  # {"motors": [...]} in some datasets
            names = next(iter(names.values()), None)
        if not isinstance(names, list) or len(names) != int(np.prod(shape)):
            names = [str(i) for i in range(int(np.prod(shape)))]
        wanted = list(signal.names) or DEFAULT_NAMES.get(signal.key, [])
        return pick_components([str(n) for n in names], wanted, f"{self.root}: feature {signal.source!r} "
                               f"({signal.key})")

    def _read_episodes(self) -> list[dict[str, Any]]:
        files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            raise DatasetError(f"{self.root}: no meta/episodes/chunk-*/file-*.parquet (not a LeRobot v3 dataset)")
        rows = []
        for f in files:
            try:
                rows += pq.read_table(f).to_pylist()
            except Exception as e:  # pyarrow: ArrowInvalid, OSError
                raise DatasetError(f"{f}: not a readable parquet file ({e})") from None
        for column in ("episode_index", "length", "data/chunk_index", "data/file_index"):
            if rows and column not in rows[0]:
                raise DatasetError(f"{files[0]}: column {column!r} is missing")
        return sorted(rows, key=lambda r: r["episode_index"])

    def episodes(self) -> Iterator[RawEpisode]:
        for row in self.episodes_table:
            yield self.episode(row)

    def episode(self, row: dict[str, Any]) -> RawEpisode:
        index = int(row["episode_index"])
        name = f"{self.root} episode {index}"
        path = self.root / self.info["data_path"].format(chunk_index=row["data/chunk_index"],
                                                         file_index=row["data/file_index"])
        columns = sorted({"timestamp", "episode_index"} | {s.source for s in self.config.signals()
                                                           if not s.key.startswith("cameras.")})
        try:
            table = pq.read_table(path, columns=columns)
        except FileNotFoundError:
            raise DatasetError(f"{path}: data file of episode {index} is missing") from None
        except Exception as e:  # pyarrow: ArrowInvalid (a missing column, a truncated file), OSError
            raise DatasetError(f"{path}: cannot read episode {index} ({e})") from None
        table = table.filter(pc.equal(table["episode_index"], index))
        if table.num_rows != int(row["length"]):
            raise DatasetError(f"{path}: {table.num_rows} rows for episode {index}, the episodes table says "
                               f"{row['length']}")
        times = np.asarray(table["timestamp"].to_numpy(), np.float64)
        streams: dict[str, RawStream] = {}
        for signal in self.config.signals():
            if signal.key.startswith("cameras."):
                streams[signal.key] = RawStream(times)
                continue
            col = table[signal.source].combine_chunks()
            try:
                values = np.asarray(col.to_pylist(), np.float64).reshape(len(times), -1)
            except (TypeError, ValueError) as e:  # rows of unequal length, nulls, non-numbers
                raise DatasetError(f"{path}: feature {signal.source!r} ({signal.key}) of episode {index} is not "
                                   f"a numeric vector of one length per row ({e})") from None
            streams[signal.key] = RawStream(times, values[:, self._picked[signal.key]])
        cameras = {camera: s.source for camera, s in self.config.cameras.items()}

        def load_images(camera: str, indices: np.ndarray) -> np.ndarray:
            return self._load_images(row, cameras[camera], times, np.asarray(indices), index)

        tasks = row.get("tasks") or []
        return RawEpisode(name=name, streams=streams, load_images=load_images, task=tasks[0] if tasks else None,
                          source={"lerobot": str(self.root), "episode_index": index})

    def _load_images(self, row: dict, key: str, times: np.ndarray, indices: np.ndarray, episode: int) -> np.ndarray:
        if self.features[key].get("dtype") == "image":
            return self._parquet_images(row, key, indices, episode)
        template = self.info.get("video_path")
        prefix = f"videos/{key}"
        if not template or f"{prefix}/chunk_index" not in row:
            raise DatasetError(f"{self.root}: episode {episode} has no video of {key!r}")
        path = self.root / template.format(video_key=key, chunk_index=row[f"{prefix}/chunk_index"],
                                           file_index=row[f"{prefix}/file_index"])
        start = float(row.get(f"{prefix}/from_timestamp") or 0.0)
        fps = float(self.info["fps"])
        targets = start + times[indices]
        return decode_at(path, targets, fps, f"episode {episode}")


    def _parquet_images(self, row: dict, key: str, indices: np.ndarray, episode: int) -> np.ndarray:
        """Frames of an image feature stored in the data file (LeRobot's ``use_videos=False``): a
        struct of the encoded image ``bytes`` (PNG) and its ``path``, one per row."""
        path = self.root / self.info["data_path"].format(chunk_index=row["data/chunk_index"],
                                                         file_index=row["data/file_index"])
        what = f"episode {episode}, feature {key!r}"
        try:
            table = pq.read_table(path, columns=["episode_index", key])
        except Exception as e:  # pyarrow: ArrowInvalid (a missing column, a truncated file), OSError
            raise DatasetError(f"{path}: cannot read the images of {what} ({e})") from None
        column = table.filter(pc.equal(table["episode_index"], episode))[key].combine_chunks()
        if not pa.types.is_struct(column.type) or column.type.get_field_index("bytes") < 0:
            raise DatasetError(f"{path}: {what} is {column.type}, not LeRobot's image struct "
                               "{bytes, path}")
        encoded = column.field("bytes")
        out = []
        for i in np.asarray(indices).tolist():
            data = encoded[i].as_py() if 0 <= i < len(encoded) else None
            if not data:
                raise DatasetError(f"{path}: {what} has no image bytes at frame {i} (a dataset still being "
                                   "recorded keeps them as files; finish it with LeRobot first)")
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            if image is None:
                raise DatasetError(f"{path}: {what}, frame {i}: the image bytes do not decode")
            out.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
        return np.stack(out)


def decode_at(path: Path, targets: np.ndarray, fps: float, what: str) -> np.ndarray:
    """(M, H, W, 3) uint8 RGB: for each target time (s, in the file) the frame shown then (the
    nearest frame within half a frame period). Decodes the file once from the first target's
    keyframe."""
    order = np.argsort(targets, kind="stable")
    out: list[np.ndarray | None] = [None] * len(targets)
    tol = 0.5 / fps
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            first = float(targets[order[0]])
            container.seek(int(max(first - 1.0, 0.0) / stream.time_base), stream=stream, backward=True,
                           any_frame=False)
            k = 0
            for frame in container.decode(stream):
                t = float(frame.time)
                while k < len(order) and t > targets[order[k]] + tol:
                    k += 1  # a target this frame has passed without a match: left None, reported below
                if k >= len(order):
                    break
                if abs(t - targets[order[k]]) <= tol:
                    image = frame.to_ndarray(format="rgb24")
                    while k < len(order) and abs(t - targets[order[k]]) <= tol:
                        out[order[k]] = image
                        k += 1
    except FileNotFoundError:
        raise DatasetError(f"{path}: video of {what} is missing") from None
    except (av.FFmpegError, OSError, IndexError) as e:
        raise DatasetError(f"{path}: video of {what} cannot be decoded ({e})") from None
    missing = [i for i, im in enumerate(out) if im is None]
    if missing:
        raise DatasetError(f"{path}: {what} has no video frame at {targets[missing[0]]:.3f} s "
                           f"({len(missing)} frames missing; the file is truncated or from_timestamp is wrong)")
    return np.stack(out)  # type: ignore[arg-type]
