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


def bench_option(name: str, config: VideoConfig, images: dict[str, np.ndarray],
                 folder: Path) -> dict:
    result = {"config": {k: getattr(config, k) for k in ("codec", "pix_fmt", "crf", "gop",
                                                          "preset")}}
    for group, camera in (("head", "head_left"), ("wrist", "wrist_left")):
        frames = images[camera]
        t = len(frames)
        path = folder / f"{group}.mp4"
        start = time.perf_counter()
        size = encode_video(path, frames, FPS, config)
        encode_s = time.perf_counter() - start
        start = time.perf_counter()
        with VideoReader(path, expected_frames=t) as reader:
            decoded = reader.read()
        decode_s = time.perf_counter() - start
        picks = np.random.default_rng(0).choice(t, 20, replace=False)
        start = time.perf_counter()
        with VideoReader(path, expected_frames=t) as reader:
            reader.read(picks, seek_gap=config.gop)
        random_s = time.perf_counter() - start
        per_frame = [psnr(a, b) for a, b in zip(frames, decoded, strict=True)]
        entry = {
            "bytes_per_episode": size,
            "kb_per_frame": round(size / t / 1024, 2),
            "encode_ms_per_frame": round(1000 * encode_s / t, 2),
            "decode_ms_per_frame": round(1000 * decode_s / t, 2),
            "random_access_ms_per_frame": round(1000 * random_s / len(picks), 2),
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
    start = time.perf_counter()
    with DatasetWriter(root, FPS, cameras, VECTOR_FEATURES) as writer:
        writer.add_episode(frames, np.arange(t) / FPS, images, "bench", True,
                           {"sim_qpos": rng.normal(size=(t, 60))})
    write_s = time.perf_counter() - start
    dataset = Dataset(root)
    bytes_per_camera = {cam: dataset.file_path(0, cam).stat().st_size for cam in CAMERAS}
    decode = {}
    quality = {}
    for cam in CAMERAS:
        start = time.perf_counter()
        decoded = dataset.images(0, cam)
        decode[cam] = round(1000 * (time.perf_counter() - start) / t, 2)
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
        "write_ms_per_frame_all_cameras": round(1000 * write_s / t, 2),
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
            print(f"{name:30s} head {head['kb_per_frame']:7.2f} KB/f  "
                  f"enc {head['encode_ms_per_frame']:5.2f} dec {head['decode_ms_per_frame']:5.2f} "
                  f"rand {head['random_access_ms_per_frame']:5.2f} ms/f  "
                  f"PSNR {head['psnr_rgb_db']:6.2f} (Y {head['psnr_luma_db']:6.2f}) dB  "
                  f"SIFT {head['sift_repeatability']:.3f} {head['sift_median_shift_px']:.3f}px | "
                  f"wrist {wrist['kb_per_frame']:6.2f} KB/f PSNR {wrist['psnr_rgb_db']:6.2f} dB | "
                  f"50 ep "
                  f"{options[name]['fifty_episodes_gb']:6.2f} GB", flush=True)
        episode = bench_episode(images, folder)
        print("episode with the default configs:", json.dumps(episode, indent=1))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    result = {
        "schema": "mavp.bench/dataset/1",
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "frames": args.frames, "noise_sigma": args.noise,
        "head_shape_hw": list(HEAD), "wrist_shape_hw": list(WRIST),
        "options": options, "episode": episode,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
