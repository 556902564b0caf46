"""`cpu` preset of ACT, DP and FM: training throughput and batch-1 inference latency per
chunk, fp32 and bf16 autocast (DP / FM with their default sampling steps).

    .venv/bin/python benchmarks/bench_policy.py [--policies act,dp,fm] [--threads 2]
        [--accuracy-steps 0] [--out out/bench_policy.json]

Data: synthetic in-memory episodes with 3 cameras at 64x48 (the preset's cameras and size),
so the figures measure the policy, not video decoding. Throughput comes from
``train_policy``'s own metrics (the whole step: batch assembly, image shift, forward,
backward, AdamW). ``--accuracy-steps N`` also trains fp32 and bf16 for N steps on the same
20 x 300-frame data and reports validation errors, to check that bf16 keeps accuracy.
Do not run it beside another CPU-heavy process: thread oversubscription slows torch 10-50x.

Measured 2026-12-13, ``--threads 1 --repeats 1``, niced beside a long CPU-heavy experiment
(so noisy, and slow rather than fast), torch 2.13 CPU, batch 32, map-pose-aug:
ACT 1.65 M params: 96 samples/s fp32, 131 bf16; predict 5.4 ms p50.
DP 2.06 M params: 127 samples/s fp32, 126 bf16; predict (10 DDIM steps) 47 ms p50, 58 p95.
FM 2.06 M params: 125 samples/s fp32, 115 bf16; predict (10 Euler steps) 39 ms p50, 42 p95.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mavp.data import features as F
from mavp.policy.runtime import load_policy
from mavp.policy.samples import ArrayDataset, EpisodeArrays
from mavp.policy.train import train_policy
from mavp.provenance import dependency_versions

CAMERAS = ("head_left", "wrist_left", "wrist_right")
SIGMA = {"sigma_x_m": 0.01, "sigma_y_m": 0.01, "sigma_yaw_rad": 0.005, "samples": 100}


def synthetic_dataset(n_episodes: int, length: int, seed: int = 0) -> ArrayDataset:
    """Base drives start -> goal, arms follow per-episode sinusoids, grippers close halfway;
    each camera shows a fixed texture with a marker that moves with time."""
    rng = np.random.default_rng(seed)
    t = np.arange(length)
    eps = []
    for _ in range(n_episodes):
        s = 0.5 - 0.5 * np.cos(np.pi * t / (length - 1))
        start = rng.uniform([-1, -1, -np.pi], [1, 1, np.pi])
        pose = start + s[:, None] * rng.uniform([0.5, -0.5, -0.5], [1.0, 0.5, 0.5])
        pose[:, 2] = np.angle(np.exp(1j * pose[:, 2]))
        vel = np.diff(pose, axis=0, append=pose[-1:]) * 10.0
        arm = 0.5 * np.sin(0.05 * t[:, None] + rng.uniform(0, 2 * np.pi, 14))
        grip = np.repeat((t >= length // 2)[:, None], 2, axis=1).astype(float)
        torso = np.stack([0.1 * s, np.zeros(length)], axis=1)
        nxt = np.minimum(t + 1, length - 1)
        frames = {F.STATE: np.concatenate([arm, grip, torso], 1), F.ODOM_POSE: pose - start,
                  F.BASE_POSE_MAP: pose,
                  F.ACTION: F.join_action({F.BASE_VELOCITY: vel, F.ARM: arm[nxt],
                                           F.GRIPPER: grip[nxt], F.TORSO: torso[nxt]})}
        images = {}
        for cam in CAMERAS:
            video = np.repeat(rng.integers(0, 160, (1, 48, 64, 3), dtype=np.uint8), length, 0)
            for i in range(length):
                x = int(56 * i / (length - 1))
                video[i, 20:28, x:x + 8] = 255
            images[cam] = video
        eps.append(EpisodeArrays({k: v.astype(np.float32) for k, v in frames.items()},
                                 images))
    return ArrayDataset(eps, meta={"localisation_noise": SIGMA})


def _metrics(run: Path) -> list[dict]:
    return [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]


def train_throughput(ds, work: Path, policy: str, autocast: str, steps: int) -> dict:
    run = train_policy(ds, work / f"thr_{policy}_{autocast}", policy=policy,
                       variant="map-pose-aug", steps=steps,
                       overrides={"autocast": autocast, "log_every": 5, "progress": False,
                                  "checkpoint_every": steps, "eval_every": steps})
    rows = [r for r in _metrics(run) if "samples_per_s" in r][1:]   # first window warms up
    sps = float(np.median([r["samples_per_s"] for r in rows]))
    batch = json.loads((run / "config.json").read_text())["hyper"]["train"]["batch_size"]
    return {"samples_per_s": sps, "batch_size": batch, "step_s": batch / sps, "run": run}


def inference_latency(run: Path, ds, autocast: str, calls: int) -> dict:
    policy = load_policy(run)
    ep = ds.episode(0)
    small = {c: ep.images[c][10] for c in CAMERAS}
    large = {c: np.ascontiguousarray(np.repeat(np.repeat(im, 5, 0), 5, 1))
             for c, im in small.items()}                                # 320 x 240
    obs = {"state": ep.frames[F.STATE][10], "base_pose": ep.frames[F.BASE_POSE_MAP][10]}

    def timed(fn) -> dict:
        for _ in range(5):
            fn()
        ts = []
        for _ in range(calls):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        return {"p50_ms": 1e3 * float(np.median(ts)), "p95_ms": 1e3 * float(np.quantile(ts, 0.95))}

    out = {}
    if autocast == "none":
        out["predict_64x48"] = timed(lambda: policy.predict({**obs, "images": small}))
        out["predict_320x240_with_resize"] = timed(lambda: policy.predict({**obs,
                                                                          "images": large}))
    batch = policy.prepare({**obs, "images": small})
    ctx = torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast == "bf16")

    def model_only():
        with ctx:
            policy.model.predict(batch, generator=policy.generator)

    out["model_only"] = timed(model_only)
    return out


def accuracy(ds, work: Path, policy: str, autocast: str, steps: int) -> dict:
    t0 = time.perf_counter()
    run = train_policy(ds, work / f"acc_{policy}_{autocast}", policy=policy,
                       variant="map-pose-aug", steps=steps,
                       overrides={"autocast": autocast, "progress": False,
                                  "eval_every": max(steps // 4, 1),
                                  "checkpoint_every": steps})
    val = [r for r in _metrics(run) if "val_l1" in r]
    return {"steps": steps, "wall_s": time.perf_counter() - t0,
            "val_curve": [(r["step"], round(r["val_l1"], 4)) for r in val],
            "val_l1": val[-1]["val_l1"], "val_arm_mae_rad": val[-1]["val_arm_mae_rad"],
            "val_gripper_mae": val[-1]["val_gripper_mae"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policies", default="act,dp,fm")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=30, help="training steps per throughput run")
    ap.add_argument("--calls", type=int, default=50, help="inference calls per measurement")
    ap.add_argument("--repeats", type=int, default=2, help="alternating repeats; best kept")
    ap.add_argument("--accuracy-steps", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("out/bench_policy.json"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    policies = args.policies.split(",")
    result = {"schema": "mavp.bench_policy/2", "repeats": args.repeats, "preset": "cpu",
              "variant": "map-pose-aug", "cameras": list(CAMERAS), "image_size": [64, 48],
              "threads": args.threads, "torch": torch.__version__,
              "machine": platform.processor() or platform.machine(), "versions": dependency_versions(),
              "families": {p: {"modes": {}} for p in policies}}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        ds = synthetic_dataset(4, 120)
        # modes and families alternate, best of --repeats: other processes on a shared
        # machine only ever slow a measurement down.
        for rep in range(args.repeats):
            for policy in policies:
                fam = result["families"][policy]
                for autocast in ("none", "bf16"):
                    name = "fp32" if autocast == "none" else "bf16"
                    thr = train_throughput(ds, work / f"r{rep}", policy, autocast, args.steps)
                    run = thr.pop("run")
                    lat = inference_latency(run, ds, autocast, args.calls)
                    best = fam["modes"].setdefault(name, {"train": thr, "inference_batch1": lat})
                    if thr["samples_per_s"] > best["train"]["samples_per_s"]:
                        best["train"] = thr
                    for k, v in lat.items():
                        if v["p50_ms"] < best["inference_batch1"][k]["p50_ms"]:
                            best["inference_batch1"][k] = v
                    if "params" not in fam:
                        loaded = load_policy(run)
                        hyper = loaded.config["hyper"][policy]
                        fam["params"] = sum(p.numel() for p in loaded.model.parameters())
                        fam["chunk_size"] = loaded.chunk_size
                        fam["sampling_steps"] = hyper.get("num_inference_steps")
                    print(policy, name, f"repeat {rep}",
                          json.dumps({"train": thr, "inference": lat}), flush=True)
        if args.accuracy_steps > 0:
            big = synthetic_dataset(20, 300, seed=1)
            for policy in policies:
                for autocast in ("none", "bf16"):
                    name = "fp32" if autocast == "none" else "bf16"
                    acc = accuracy(big, work, policy, autocast, args.accuracy_steps)
                    result["families"][policy]["modes"][name]["accuracy"] = acc
                    print(policy, name, "accuracy", json.dumps(acc), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
