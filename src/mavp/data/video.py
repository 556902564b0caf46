"""Per-camera video files: encoding with PyAV (as LeRobot does) and frame-exact decoding.

Frame i of an episode is the video frame with presentation time from_timestamp + i / fps
(from_timestamp 0 where the episode has the file to itself; several episodes share a file in
LeRobot's packed layout, `concat_videos`). Decoding returns
(T, H, W, 3) uint8 RGB in frame order, and checks that the file holds exactly T frames.

Defaults (measured by `benchmarks/bench_dataset.py` on heavily textured 320x240 frames):
libx264 yuv444p crf 15 for the head stereo pair, which feeds SIFT mapping and localisation:
~38 dB RGB PSNR (44 dB luma), SIFT keypoints moved by 0.08 px median, ~16 KB per frame.
yuv420p costs the same bytes at equal crf but drops RGB PSNR to ~27 dB (chroma at half
resolution); ffv1 (lossless) is 7x larger. The wrist cameras feed only the policy and take
crf 18 (~37 dB); at 128x96 they are ~1.3 KB per frame either way.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np

from mavp.data.errors import DatasetError
from mavp.data.layout import fsync_file

# encoder -> (codec name as probed from the file, which LeRobot records, and valid crf range)
_ENCODERS: dict[str, tuple[str, tuple[int, int] | None]] = {
    "libx264": ("h264", (0, 51)),
    "libsvtav1": ("av1", (0, 63)),  # LeRobot's default encoder
    "ffv1": ("ffv1", None),          # lossless
}


@dataclass(frozen=True)
class VideoConfig:
    """How one camera's frames are encoded.

    codec: an encoder in `_ENCODERS`; pix_fmt: the stored pixel format (yuv444p keeps full
    chroma, yuv420p halves it both ways, bgr0 is ffv1's exact RGB); crf: constant quality
    (lower is better; None for the lossless ffv1); gop: frames between keyframes, bounding
    the frames decoded to reach one frame; preset: the encoder's speed/size trade-off
    (libx264 names such as "medium", libsvtav1 numbers such as "8"; None: its default).
    """

    codec: str = "libx264"
    pix_fmt: str = "yuv444p"
    crf: int | None = 15
    gop: int = 10
    preset: str | None = "medium"

    def __post_init__(self) -> None:
        if self.codec not in _ENCODERS:
            raise ValueError(f"VideoConfig.codec {self.codec!r}: choose one of {sorted(_ENCODERS)}")
        formats = [f.name for f in (av.codec.Codec(self.codec, "w").video_formats or [])]
        if self.pix_fmt not in formats:
            raise ValueError(
                f"VideoConfig.pix_fmt {self.pix_fmt!r} is not supported by {self.codec}; "
                f"choose one of {formats}"
            )
        crf_range = _ENCODERS[self.codec][1]
        if crf_range is None and self.crf is not None:
            raise ValueError(
                f"VideoConfig: {self.codec} is lossless and takes no crf; pass crf=None"
            )
        if crf_range is not None:
            low, high = crf_range
            if not isinstance(self.crf, int) or not low <= self.crf <= high:
                raise ValueError(
                    f"VideoConfig.crf for {self.codec} must be an int in [{low}, {high}]"
                )
        if not isinstance(self.gop, int) or self.gop < 1:
            raise ValueError("VideoConfig.gop must be a positive int (frames between keyframes)")
        if self.codec == "libsvtav1" and self.preset is not None and not self.preset.isdigit():
            raise ValueError("VideoConfig.preset for libsvtav1 is a number string such as '8'")
        if self.codec == "ffv1" and self.preset is not None:
            raise ValueError("VideoConfig: ffv1 has no presets; pass preset=None")

    @property
    def subsampled(self) -> bool:
        """Whether chroma is stored at reduced resolution (then H and W must be even)."""
        return self.pix_fmt.startswith(("yuv420", "yuv422", "nv"))

    def to_info(self) -> dict[str, Any]:
        """The `info` of a LeRobot video feature, plus the mavp encoder settings."""
        return {
            "video.codec": _ENCODERS[self.codec][0],
            "video.pix_fmt": self.pix_fmt,
            "video.is_depth_map": False,
            "video.channels": 3,
            "has_audio": False,
            **{f"mavp.{key}": value for key, value in asdict(self).items()},
        }

    @classmethod
    def from_info(cls, info: Mapping[str, Any]) -> VideoConfig:
        keys = ("codec", "pix_fmt", "crf", "gop", "preset")
        return cls(**{key: info[f"mavp.{key}"] for key in keys if f"mavp.{key}" in info})


HEAD_VIDEO = VideoConfig()
WRIST_VIDEO = VideoConfig(crf=18)
DEFAULT_VIDEO: dict[str, VideoConfig] = {"head": HEAD_VIDEO, "wrist": WRIST_VIDEO}


def resolve_video_configs(
    cameras: Sequence[str], video: VideoConfig | Mapping[str, VideoConfig] | None
) -> dict[str, VideoConfig]:
    """One config per camera. `video` is one config for all cameras, or a mapping whose keys
    are camera names or camera groups (the name before the first '_': "head", "wrist");
    a camera name wins over its group, and cameras not named take `DEFAULT_VIDEO`."""
    if isinstance(video, VideoConfig):
        return {camera: video for camera in cameras}
    given = dict(video or {})
    groups = {camera.split("_", 1)[0] for camera in cameras}
    unknown = sorted(set(given) - set(cameras) - groups)
    if unknown:
        raise ValueError(
            f"video config for {unknown}: not a camera {sorted(cameras)} or group {sorted(groups)}"
        )
    resolved = {}
    for camera in cameras:
        group = camera.split("_", 1)[0]
        resolved[camera] = given.get(camera) or given.get(group) or DEFAULT_VIDEO.get(
            group, HEAD_VIDEO
        )
    return resolved


def encode_video(path: Path, images: np.ndarray, fps: float, config: VideoConfig) -> int:
    """Encode (T, H, W, 3) uint8 RGB frames into an mp4 at `path`, fsync it; returns bytes."""
    t, height, width, _ = images.shape
    if config.subsampled and (height % 2 or width % 2):
        raise ValueError(
            f"{config.pix_fmt} needs an even width and height, got {width}x{height}; "
            "use yuv444p or crop the image"
        )
    # A resumed recording must write the bytes an uninterrupted one does, and recordings encode
    # in several processes: so one encoder thread, and x264's assembly capped below AVX-512,
    # whose routines gave other bytes for the same frames in some processes (docs/platform_notes.md).
    options = {"g": str(config.gop), "threads": "1"}
    if config.codec == "libx264" and _has_avx512():
        options["x264-params"] = "asm=AVX2"
    if config.crf is not None:
        options["crf"] = str(config.crf)
    if config.preset is not None:
        options["preset"] = config.preset
    if config.codec == "libx264":
        options["bf"] = "0"  # decode order = frame order: cheap, simple seeking
    elif config.codec == "ffv1":
        options["slicecrc"] = "1"  # corruption is detected when decoding
    with av.open(str(path), "w", format="mp4") as container:
        stream = container.add_stream(config.codec, rate=_rate(fps), options=options)
        stream.width, stream.height, stream.pix_fmt = width, height, config.pix_fmt
        for i in range(t):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(images[i]), format="rgb24")
            frame.pts = i
            container.mux(stream.encode(frame))
        container.mux(stream.encode(None))
    fsync_file(path)
    return os.path.getsize(path)


@functools.cache
def _has_avx512() -> bool:
    """Whether this CPU has AVX-512 (Linux's /proc/cpuinfo; elsewhere assumed not)."""
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx512f" in line for line in f)
    except OSError:
        return False


def _rate(fps: float):
    from fractions import Fraction

    return Fraction(fps).limit_denominator(1001)


def concat_videos(parts: Sequence[tuple[Path, int | None] | tuple[Path, int | None, int]],
                  out: Path) -> None:
    """Write at `out` the frames of `parts` one after another, without re-encoding (packets
    remuxed, as LeRobot concatenates episodes' videos): each part is (file, how many frames
    to take, None: all) or (file, how many, the first frame taken: a keyframe, as each
    episode's first frame is). Every part must come from the same encoder settings. Frame i of
    the output is at i / fps. The output's bytes depend only on the packets taken, so cutting
    a file back to its first parts gives the file those parts made."""
    inputs = [av.open(str(part[0]), "r") for part in parts]
    try:
        template = inputs[0].streams.video[0]
        time_base = template.time_base
        rate = template.average_rate or template.guessed_rate
        step = int(round(1 / float(rate) / time_base))  # one frame in time-base units
        with av.open(str(out), "w", format="mp4") as container:
            stream = container.add_stream_from_template(template)
            stream.time_base = time_base
            stream.bit_rate = 0  # else the muxer's btrt box carries the template's bit rate
            offset = 0
            for part, source in zip(parts, inputs, strict=True):
                path, take = part[0], part[1]
                first = part[2] if len(part) > 2 else 0
                src = source.streams.video[0]
                if src.time_base != time_base:
                    raise DatasetError(f"{path}: time base {src.time_base} differs from "
                                       f"{parts[0][0]}'s {time_base}; cannot concatenate")
                count = int(src.frames) - first if take is None else int(take)
                begin, end = first * step, (first + count) * step
                for packet in source.demux(src):
                    if packet.dts is None or packet.pts is None:
                        continue  # the demuxer's flush packet
                    if not begin <= packet.pts < end:
                        continue
                    packet.pts += offset - begin
                    packet.dts += offset - begin
                    packet.stream = stream
                    container.mux(packet)
                offset += count * step
    except (av.FFmpegError, OSError) as e:
        raise DatasetError(f"{out}: concatenating {[str(p) for p, _ in parts]} failed ({e})"
                           ) from None
    finally:
        for source in inputs:
            source.close()
    fsync_file(out)


_MP4_TOP = {b"ftyp", b"styp"}  # the first box of an ISO-BMFF file as ffmpeg's mp4 muxer writes it


def mp4_problem(path: Path) -> str | None:
    """Why `path` is not a whole MP4 file by its structure, or None: its top-level boxes
    (ftyp, moov, mdat, ...) must end exactly at the end of the file and include moov and
    mdat. The check left for a file whose size was not recorded; it reads 8 to 16 bytes per
    box and catches a truncation wherever the moov box is (ffmpeg's default puts it last,
    LeRobot's faststart first, where opening the file does not notice a cut mdat). A file
    that does not start with an ftyp box gets no verdict (None): the decoder judges it."""
    import struct

    try:
        size = path.stat().st_size
        found, pos = set(), 0
        with open(path, "rb") as f:
            while pos < size:
                f.seek(pos)
                head = f.read(8)
                if len(head) < 8:
                    return f"{path}: {size} bytes, ends inside an MP4 box header (truncated)"
                length, kind = struct.unpack(">I4s", head)
                if pos == 0 and kind not in _MP4_TOP:
                    return None
                if length == 1:  # a 64-bit size follows
                    large = f.read(8)
                    if len(large) < 8:
                        return f"{path}: {size} bytes, ends inside an MP4 box header (truncated)"
                    (length,) = struct.unpack(">Q", large)
                elif length == 0:  # the box runs to the end of the file
                    length = size - pos
                if length < 8:
                    return f"{path}: malformed MP4 box at byte {pos} (modified or damaged)"
                if pos + length > size:
                    return (f"{path}: {size} bytes, its MP4 box {kind.decode('latin-1')!r} at byte "
                            f"{pos} needs {pos + length} (truncated)")
                found.add(kind)
                pos += length
    except FileNotFoundError:
        return f"{path}: file is missing"
    except OSError as e:
        return f"{path}: not readable ({e})"
    missing = sorted(k.decode() for k in {b"moov", b"mdat"} - found)
    if missing:
        return f"{path}: {size} bytes, has no {' or '.join(missing)} box (truncated or modified)"
    return None


class VideoReader:
    """An open video file; `expected_frames` is checked against the file's frame count.

    With `start_s` (a file holding several episodes), the reader is one episode's span of it:
    its `length` frames from time `start_s` on (the episodes table's from_timestamp), and frame
    indices count from the span's start."""

    def __init__(self, path: Path, expected_frames: int | None = None,
                 start_s: float | None = None, length: int | None = None):
        self.path = Path(path)
        try:
            self._container = av.open(str(self.path), "r")
        except FileNotFoundError:
            raise DatasetError(f"{self.path}: file is missing") from None
        except (av.FFmpegError, OSError) as e:
            raise DatasetError(f"{self.path}: not a readable video ({e})") from None
        if not self._container.streams.video:
            self.close()
            raise DatasetError(f"{self.path}: has no video stream")
        self._stream = self._container.streams.video[0]
        self.frames = int(self._stream.frames)
        if expected_frames is not None and self.frames != expected_frames:
            self.close()
            raise DatasetError(
                f"{self.path}: holds {self.frames} frames, the episode has {expected_frames}"
            )
        rate = self._stream.average_rate or self._stream.guessed_rate
        if not rate:
            self.close()
            raise DatasetError(f"{self.path}: the video stream has no frame rate")
        self.fps = float(rate)
        self._start = 0.0
        if start_s is not None:
            if length is None:
                raise ValueError("VideoReader: start_s needs length")
            self._start = float(start_s)
            first = int(round(self._start * self.fps))
            if self.frames and first + length > self.frames:
                self.close()
                raise DatasetError(
                    f"{self.path}: holds {self.frames} frames, the episode needs frames "
                    f"{first} .. {first + length - 1} (from_timestamp {self._start:.3f} s)"
                )
            self.frames = int(length)

    def close(self) -> None:
        self._container.close()

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _index(self, frame: av.VideoFrame) -> int:
        return int(round((frame.time - self._start) * self.fps))

    def _frames(self) -> Iterator[av.VideoFrame]:
        try:
            yield from self._container.decode(self._stream)
        except (av.FFmpegError, OSError) as e:
            raise DatasetError(f"{self.path}: decoding failed ({e})") from None

    def iter_rgb(self, size: tuple[int, int] | None = None) -> Iterator[np.ndarray]:
        """Every frame in order as (H, W, 3) uint8 RGB; size=(W, H) resizes (INTER_AREA)."""
        self._stream.thread_type = "AUTO"
        count = 0
        if self._start:
            self._seek(0)
        for frame in self._frames():
            index = self._index(frame)
            if index < 0:
                continue  # the episode before this one in the file
            if index >= self.frames:
                break  # the episode after
            if index != count:
                raise DatasetError(
                    f"{self.path}: frame {count} is missing (found time {frame.time:.3f} s)"
                )
            yield _to_rgb(frame, size)
            count += 1
        if count != self.frames:
            raise DatasetError(f"{self.path}: decoded {count} of {self.frames} frames")

    def read(self, indices: np.ndarray | None = None, size: tuple[int, int] | None = None,
             seek_gap: int = 10) -> np.ndarray:
        """(N, H, W, 3) uint8: all frames, or those in `indices` (any order, repeats allowed).
        A jump further ahead than `seek_gap` frames (the gop) seeks instead of decoding on."""
        width, height = size or (self._stream.width, self._stream.height)
        if indices is None:
            images = list(self.iter_rgb(size))
            return np.stack(images) if images else np.zeros((0, height, width, 3), np.uint8)
        indices = np.asarray(indices)
        if indices.ndim != 1 or not np.issubdtype(indices.dtype, np.integer):
            raise ValueError("frames must be a 1-D array of integer frame indices")
        if len(indices) and (indices.min() < 0 or indices.max() >= self.frames):
            raise ValueError(f"frame indices must lie in [0, {self.frames}), got "
                             f"[{indices.min()}, {indices.max()}]")
        wanted = sorted(set(indices.tolist()))
        decoded: dict[int, np.ndarray] = {}
        frames: Iterator[av.VideoFrame] | None = None
        last = None
        for target in wanted:
            if frames is None or last is None or target - last > seek_gap:
                self._seek(target)
                frames = self._frames()
            for frame in frames:
                last = self._index(frame)
                if last == target:
                    decoded[target] = _to_rgb(frame, size)
                    break
                if last > target:
                    raise DatasetError(f"{self.path}: frame {target} is missing")
            else:
                raise DatasetError(f"{self.path}: frame {target} is missing (file ends early)")
        if not wanted:
            return np.zeros((0, height, width, 3), np.uint8)
        return np.stack([decoded[i] for i in indices.tolist()])

    def _seek(self, index: int) -> None:
        pts = int(round((self._start + index / self.fps) / self._stream.time_base))
        try:
            self._container.seek(pts, stream=self._stream, backward=True, any_frame=False)
        except (av.FFmpegError, OSError) as e:
            raise DatasetError(f"{self.path}: seeking to frame {index} failed ({e})") from None


def _to_rgb(frame: av.VideoFrame, size: tuple[int, int] | None) -> np.ndarray:
    image = frame.to_ndarray(format="rgb24")
    if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
        image = cv2.resize(image, tuple(size), interpolation=cv2.INTER_AREA)
    return image
