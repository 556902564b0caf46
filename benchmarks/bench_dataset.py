"""Benchmark of the episode dataset: video codec options and one whole 300-frame episode.

For each codec option it encodes 300 frames of synthetic textured images with camera
motion (head 320x240, wrist 128x96) and reports bytes per episode, encode and decode time
per frame, PSNR of the decoded frames (RGB and luma) and the repeatability of SIFT keypoints
(the features mapping uses) between original and decoded head images. It then records one
episode with the default configs through `DatasetWriter` and reads it back.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_dataset.py [--frames 300]
        [--out out/bench/bench_dataset.json] [--noise 0]

Images: a 1024x1024 world texture (smooth multi-scale colour noise plus sharp-edged
rectangles and lines, like a textured room rendered without sensor noise) viewed through a
moving, rotating window; head_right sees the same view shifted by a disparity; the wrist
cameras see a closer, faster-moving view. `--noise SIGMA` adds Gaussian sensor noise
(a real camera); noise costs bits, so real-robot videos are larger than these figures.

Measured 300 frames, no noise, on the 2-core shared development machine (CPU ms per frame
summed over encoder threads; wall times there were unreliable under load):

| head 320x240, gop 10   | KB/frame | enc ms | dec ms | RGB dB | luma dB | SIFT  | px    | GB   |
|------------------------|---------:|-------:|-------:|-------:|--------:|------:|------:|-----:|
| x264 crf 10 yuv444p    |     27.8 |   14.5 |    4.6 |   41.9 |    47.7 | 0.884 | 0.048 | 0.93 |
| x264 crf 12 yuv444p    |     22.5 |   14.0 |    3.6 |   40.5 |    46.4 | 0.872 | 0.057 | 0.76 |
| x264 crf 15 yuv444p *  |     16.0 |   12.7 |    2.9 |   38.2 |    44.3 | 0.839 | 0.077 | 0.54 |
| x264 crf 15 veryfast   |     16.2 |    3.3 |    2.8 |   36.2 |    43.5 | 0.829 | 0.086 | 0.55 |
| x264 crf 18 yuv444p    |     11.0 |    9.7 |    2.3 |   35.9 |    42.0 | 0.804 | 0.102 | 0.38 |
| x264 crf 23 yuv444p    |      5.7 |    8.3 |    1.5 |   32.6 |    38.2 | 0.727 | 0.170 | 0.20 |
| x264 crf 15 yuv420p    |     15.9 |    9.5 |    2.2 |   26.5 |    42.5 | 0.849 | 0.075 | 0.54 |
| x264 crf 18 yuv420p    |     11.6 |    8.3 |    1.5 |   26.4 |    41.2 | 0.812 | 0.097 | 0.40 |
| x264 crf 0 yuv444p     |     68.2 |   14.2 |    7.5 |   52.0 |    53.2 | 0.941 | 0.018 | 2.41 |
| ffv1 yuv444p           |     88.7 |    4.0 |    5.2 |   52.0 |    53.2 | 0.941 | 0.018 | 3.02 |
| ffv1 bgr0 (lossless)   |    109.5 |    4.4 |    5.8 |  exact |   exact | 1.000 | 0.000 | 3.74 |
| svtav1 crf 30 420 g2 + |     10.1 |   22.8 |    1.9 |   26.0 |    38.0 | 0.756 | 0.131 | 0.34 |

(* the default; + LeRobot's default encoding. gop 30 saves 17% of the bytes at crf 18, gop 2
doubles them. SIFT: the fraction of the original's keypoints found within 1.5 px after
decoding; px: their median shift; the 0.941 of the RGB->YUV->RGB conversion alone is the
floor for any YUV storage. GB: 50 episodes x 300 frames, 4 cameras all in that option.)
The default episode (head crf 15 yuv444p, wrist crf 18 yuv444p): 4.9 MB per head camera,
0.31-0.38 MB per wrist camera, 10.8 MB per episode in all (0.54 GB for 50), writing 27 ms CPU
(17 ms wall) per frame for all four cameras, reading 2.3 ms CPU per head frame.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from mavp.data import Dataset, DatasetWriter, VideoConfig
from mavp.data.features import CAMERAS, VECTOR_FEATURES
from mavp.data.video import DEFAULT_VIDEO, VideoReader, encode_video
from mavp.provenance import dependency_versions

FPS = 10.0
HEAD = (240, 320)
WRIST = (96, 128)

OPTIONS = {
    "x264_crf0_444 (lossless YUV)": VideoConfig(crf=0, pix_fmt="yuv444p"),
    "x264_crf10_444": VideoConfig(crf=10, pix_fmt="yuv444p"),
    "x264_crf12_444": VideoConfig(crf=12, pix_fmt="yuv444p"),
    "x264_crf15_444": VideoConfig(crf=15, pix_fmt="yuv444p"),
    "x264_crf15_444_fast": VideoConfig(crf=15, pix_fmt="yuv444p", preset="fast"),
    "x264_crf15_444_veryfast": VideoConfig(crf=15, pix_fmt="yuv444p", preset="veryfast"),
    "x264_crf18_444": VideoConfig(crf=18, pix_fmt="yuv444p"),
    "x264_crf20_444": VideoConfig(crf=20, pix_fmt="yuv444p"),
    "x264_crf23_444": VideoConfig(crf=23, pix_fmt="yuv444p"),
    "x264_crf15_420": VideoConfig(crf=15, pix_fmt="yuv420p"),
    "x264_crf18_420": VideoConfig(crf=18, pix_fmt="yuv420p"),
    "x264_crf23_420": VideoConfig(crf=23, pix_fmt="yuv420p"),
    "x264_crf18_444_gop30": VideoConfig(crf=18, pix_fmt="yuv444p", gop=30),
    "x264_crf18_444_gop2": VideoConfig(crf=18, pix_fmt="yuv444p", gop=2),
    "ffv1_bgr0_lossless": VideoConfig(codec="ffv1", pix_fmt="bgr0", crf=None, preset=None),
    "ffv1_yuv444p": VideoConfig(codec="ffv1", pix_fmt="yuv444p", crf=None, preset=None),
    "svtav1_crf30_420_gop2 (LeRobot)": VideoConfig(
        codec="libsvtav1", pix_fmt="yuv420p", crf=30, gop=2, preset="8"),
}


# --- synthetic images -----------------------------------------------------------------------

def world_texture(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    texture = np.zeros((size, size, 3), np.float32)
    for scale, weight in ((64, 0.5), (16, 0.3), (4, 0.2)):
        small = rng.random((size // scale + 2, size // scale + 2, 3)).astype(np.float32)
        texture += weight * cv2.resize(small, (size, size), interpolation=cv2.INTER_CUBIC)
    texture = np.clip(texture, 0, 1) * 200 + 20
    for _ in range(150):  # sharp-edged objects: corners and edges for features
        x, y = rng.integers(0, size, 2)
        w, h = rng.integers(8, 80, 2)
        cv2.rectangle(texture, (int(x), int(y)), (int(x + w), int(y + h)),
                      rng.uniform(0, 255, 3).tolist(), -1)
    for _ in range(100):
        p, q = rng.integers(0, size, (2, 2))
        cv2.line(texture, tuple(map(int, p)), tuple(map(int, q)),
                 rng.uniform(0, 255, 3).tolist(), int(rng.integers(1, 4)))
    return np.clip(texture, 0, 255).astype(np.uint8)


def camera_frames(texture: np.ndarray, t: int, shape: tuple[int, int], zoom: float,
                  speed: float, disparity: float, rng: np.random.Generator,
                  noise: float) -> np.ndarray:
    """(t, H, W, 3) views of `texture` through a window moving on a smooth path."""
    height, width = shape
    size = texture.shape[0]
    frames = np.empty((t, height, width, 3), np.uint8)
    phase = rng.uniform(0, 2 * np.pi, 3)
    for i in range(t):
        s = i * speed / FPS
        cx = size / 2 + 250 * np.sin(0.11 * s + phase[0]) + disparity
        cy = size / 2 + 250 * np.sin(0.07 * s + phase[1])
        angle = 15 * np.sin(0.05 * s + phase[2])
        m = cv2.getRotationMatrix2D((cx, cy), angle, zoom)
        m[:, 2] += (width / 2 - cx, height / 2 - cy)
        frame = cv2.warpAffine(texture, m, (width, height), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REFLECT)
        if noise > 0:
            frame = np.clip(frame + rng.normal(0, noise, frame.shape), 0, 255).astype(np.uint8)
        frames[i] = frame
    return frames


def episode_images(t: int, noise: float, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    texture = world_texture(rng)
    head_rng, wrist_rng = np.random.default_rng(seed + 1), np.random.default_rng(seed + 2)
    head_left = camera_frames(texture, t, HEAD, 1.0, 3.0, 0.0, head_rng, noise)
    head_rng = np.random.default_rng(seed + 1)
    head_right = camera_frames(texture, t, HEAD, 1.0, 3.0, 12.0, head_rng, noise)
    wrist_left = camera_frames(texture, t, WRIST, 2.0, 6.0, 0.0, wrist_rng, noise)
    wrist_right = camera_frames(texture, t, WRIST, 2.0, 6.0, 300.0, wrist_rng, noise)
    return dict(zip(CAMERAS, (head_left, head_right, wrist_left, wrist_right), strict=True))


# --- quality --------------------------------------------------------------------------------

def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def luma(images: np.ndarray) -> np.ndarray:
    return np.stack([cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) for im in images])


def sift_repeatability(original: np.ndarray, decoded: np.ndarray,
                       radius: float = 1.5) -> tuple[float, float]:
    """Fraction of SIFT keypoints of the original images found again (within `radius` px)
    in the decoded images, and the median shift (px) of those found."""
    sift = cv2.SIFT_create(nfeatures=1000)
    found = total = 0
    shifts = []
    for a, b in zip(original, decoded, strict=True):
        ka = sift.detect(cv2.cvtColor(a, cv2.COLOR_RGB2GRAY), None)
        kb = sift.detect(cv2.cvtColor(b, cv2.COLOR_RGB2GRAY), None)
        if not ka or not kb:
            continue
        pa = np.array([k.pt for k in ka])
        pb = np.array([k.pt for k in kb])
        d = np.linalg.norm(pa[:, None] - pb[None], axis=2).min(axis=1)
        found += int((d <= radius).sum())
        total += len(pa)
        shifts.append(d[d <= radius])
    if not total:
        return float("nan"), float("nan")
    return found / total, float(np.median(np.concatenate(shifts)))


class _Timer:
    """Wall time and CPU time (all threads of this process); on a shared machine the CPU
    time is the steadier figure of the two."""

    def __enter__(self) -> _Timer:
        self._wall, self._cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall_s = time.perf_counter() - self._wall
        self.cpu_s = time.process_time() - self._cpu

    def per(self, n: int) -> dict[str, float]:
        return {"wall": round(1000 * self.wall_s / n, 2), "cpu": round(1000 * self.cpu_s / n, 2)}


def bench_option(name: str, config: VideoConfig, images: dict[str, np.ndarray],
                 folder: Path) -> dict:
    result = {"config": {k: getattr(config, k) for k in ("codec", "pix_fmt", "crf", "gop",
                                                          "preset")}}
    for group, camera in (("head", "head_left"), ("wrist", "wrist_left")):
        frames = images[camera]
        t = len(frames)
        path = folder / f"{group}.mp4"
        with _Timer() as encode:
            size = encode_video(path, frames, FPS, config)
        with _Timer() as decode, VideoReader(path, expected_frames=t) as reader:
            decoded = reader.read()
        picks = np.random.default_rng(0).choice(t, min(20, t), replace=False)  # 20 random frames
        with _Timer() as random, VideoReader(path, expected_frames=t) as reader:
            reader.read(picks, seek_gap=config.gop)
        per_frame = [psnr(a, b) for a, b in zip(frames, decoded, strict=True)]
        entry = {
            "bytes_per_episode": size,
            "kb_per_frame": round(size / t / 1024, 2),
            "encode_ms_per_frame": encode.per(t),
            "decode_ms_per_frame": decode.per(t),
            "random_access_ms_per_frame": random.per(len(picks)),
            "psnr_rgb_db": round(float(np.mean(per_frame)), 2),
            "psnr_rgb_min_db": round(float(np.min(per_frame)), 2),
            "psnr_luma_db": round(psnr(luma(frames), luma(decoded)), 2),
        }
        if group == "head":
            sample = np.linspace(0, t - 1, 8).astype(int)
            repeatability, shift = sift_repeatability(frames[sample], decoded[sample])
            entry["sift_repeatability"] = round(repeatability, 3)
            entry["sift_median_shift_px"] = round(shift, 3)
        result[group] = entry
    per_episode = 2 * result["head"]["bytes_per_episode"] + 2 * result["wrist"]["bytes_per_episode"]
    result["four_cameras_mb_per_episode"] = round(per_episode / 1e6, 2)
    result["fifty_episodes_gb"] = round(50 * per_episode / 1e9, 2)
    return result


def bench_episode(images: dict[str, np.ndarray], folder: Path) -> dict:
    """One episode through DatasetWriter with the default configs, then read back."""
    t = len(images["head_left"])
    rng = np.random.default_rng(0)
    frames = {k: rng.normal(size=(t, d)).astype(np.float32) for k, (d, _) in
              VECTOR_FEATURES.items()}
    cameras = {cam: images[cam].shape[1:3] for cam in CAMERAS}
    root = folder / "dataset"
    with _Timer() as write, DatasetWriter(root, FPS, cameras, VECTOR_FEATURES) as writer:
        writer.add_episode(frames, np.arange(t) / FPS, images, "bench", True,
                           {"sim_qpos": rng.normal(size=(t, 60))})
    dataset = Dataset(root)
    bytes_per_camera = {cam: dataset.file_path(0, cam).stat().st_size for cam in CAMERAS}
    decode = {}
    quality = {}
    for cam in CAMERAS:
        with _Timer() as timer:
            decoded = dataset.images(0, cam)
        decode[cam] = timer.per(t)
        quality[cam] = round(psnr(images[cam], decoded), 2)
    total = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    return {
        "frames": t,
        "video": {group: vars(cfg) for group, cfg in DEFAULT_VIDEO.items()},
        "bytes_per_camera": bytes_per_camera,
        "bytes_data_parquet": dataset.file_path(0, "data").stat().st_size,
        "bytes_ground_truth": dataset.file_path(0, "ground_truth").stat().st_size,
        "bytes_total_dataset": total,
        "fifty_episodes_gb": round(50 * total / 1e9, 2),
        "write_ms_per_frame_all_cameras": write.per(t),
        "decode_ms_per_frame": decode,
        "psnr_rgb_db": quality,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--noise", type=float, default=0.0, help="sensor noise sigma (0-255)")
    parser.add_argument("--out", type=Path, default=Path("out/bench/bench_dataset.json"))
    parser.add_argument("--only", nargs="*", help="option names to run (default: all)")
    args = parser.parse_args()
    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its configuration otherwise

    images = episode_images(args.frames, args.noise)
    folder = Path(tempfile.mkdtemp(prefix="mavp-bench-"))
    try:
        options = {}
        for name, config in OPTIONS.items():
            if args.only and name not in args.only:
                continue
            options[name] = bench_option(name, config, images, folder)
            head, wrist = options[name]["head"], options[name]["wrist"]
            print(f"{name:32s} head {head['kb_per_frame']:6.2f} KB/f "
                  f"cpu ms/f enc {head['encode_ms_per_frame']['cpu']:5.2f} "
                  f"dec {head['decode_ms_per_frame']['cpu']:5.2f} "
                  f"rand {head['random_access_ms_per_frame']['cpu']:5.2f} "
                  f"PSNR {head['psnr_rgb_db']:6.2f} (Y {head['psnr_luma_db']:6.2f}) dB "
                  f"SIFT {head['sift_repeatability']:.3f} {head['sift_median_shift_px']:.3f}px | "
                  f"wrist {wrist['kb_per_frame']:5.2f} KB/f {wrist['psnr_rgb_db']:6.2f} dB | "
                  f"50 ep {options[name]['fifty_episodes_gb']:5.2f} GB", flush=True)
        episode = bench_episode(images, folder)
        print("episode with the default configs:", json.dumps(episode, indent=1))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    result = {
        "schema": "mavp.bench/dataset/1",
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()}, "versions": dependency_versions(),
        "frames": args.frames, "noise_sigma": args.noise,
        "head_shape_hw": list(HEAD), "wrist_shape_hw": list(WRIST),
        "options": options, "episode": episode,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
