"""Map localisation latency per stereo query on one core, and stereo VO speed and drift.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_localisation.py MAP QUERY_DATA
        [--queries 50] [--seed 0] [--moving-masks stereo-flow] [--moving-test keypoints|pixels]
        [--vo-episode E] [--vo-frames N]
        [--out out/bench_localisation]

Localisation: ``--queries`` held-out stereo pairs of QUERY_DATA (episodes that did not build
MAP) localised as the runtime does (robot masked, both views, gated), at the dataset's head
resolution (the mapping resolution), with OpenCV on one thread. Reported: latency per stereo
query (p50 / p95 / mean, ms) and per stage (moving masks when on, features, matching, PnP; both
views summed),
queries per second, and the acceptance / error figures of ``mavp map evaluate``. VO: the CPU
stereo VO over one held-out episode, fps and drift (% of distance, SIMULATION ONLY). Prints
the figures and writes OUT/results.json (schema mavp.bench_localisation/1). Timings depend
on what else runs on the machine: the JSON records the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("GLOG_minloglevel", "2")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from mavp.data import Dataset  # noqa: E402
from mavp.localisation import Localiser, LocaliserConfig, evaluate_localisation  # noqa: E402
from mavp.localisation.evaluate import held_out_episodes, query_frames, sample_queries  # noqa: E402
from mavp.mapping import load_map  # noqa: E402
from mavp.odometry import evaluate_odometry  # noqa: E402
from mavp.provenance import dependency_versions  # noqa: E402
from mavp.robot.kinematics import RobotModel  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("map")
    ap.add_argument("data")
    ap.add_argument("--queries", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--moving-masks", default="off", help="LocaliserConfig.moving_masks (off | stereo-flow)")
    ap.add_argument("--moving-test", default=LocaliserConfig.moving_test,
                    help="LocaliserConfig.moving_test (keypoints | pixels: the dense masks)")
    ap.add_argument("--vo-episode", type=int, default=None, help="default: the first held-out episode")
    ap.add_argument("--vo-frames", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("out/bench_localisation"))
    args = ap.parse_args()
    cv2.setNumThreads(1)
    m, ds = load_map(args.map), Dataset(args.data)
    held = held_out_episodes(m, ds)
    load_before = os.getloadavg()
    cfg = LocaliserConfig(moving_masks=args.moving_masks, moving_test=args.moving_test)
    loc = Localiser(m, cfg, robot=RobotModel.from_dataset(ds))
    picks = sample_queries(ds, held, args.queries, args.seed)
    frames = list(query_frames(ds, picks, loc))  # decode first: only localisation is timed
    lat, stages = [], {"moving_masks": [], "features": [], "matching": [], "pnp": []}
    cpu0 = time.process_time()
    for q in frames:
        t0 = time.perf_counter()
        res = q.localise(loc)
        lat.append((time.perf_counter() - t0) * 1e3)
        for k in stages:
            stages[k].append(res.timings_ms.get(k, 0.0))
    cpu_ms = (time.process_time() - cpu0) * 1e3 / len(frames)
    accuracy = evaluate_localisation(m, ds, args.queries, args.seed, cfg)
    accuracy.pop("per_query")
    vo_ep = args.vo_episode if args.vo_episode is not None else held[0]
    vo = evaluate_odometry(ds, vo_ep, args.vo_frames)
    h, w = ds.camera_shapes["head_left"]
    result = {
        "schema": "mavp.bench_localisation/1", "map": str(m.path), "data": str(ds.root),
        "resolution": [w, h], "queries": len(frames), "opencv_threads": 1, "moving_masks": loc.moving_masks_mode,
        "moving_test": cfg.moving_test if loc.moving_masks_mode != "off" else None,
        "latency_ms_per_stereo_query": {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)),
                                        "mean": float(np.mean(lat))},
        "cpu_ms_per_stereo_query": cpu_ms,
        "stereo_queries_per_s": 1e3 / float(np.mean(lat)),
        "stage_ms_mean": {k: float(np.mean(v)) for k, v in stages.items()},
        "accuracy": accuracy, "vo": vo,
        "versions": dependency_versions(),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load_avg_before": load_before,
                    "load_avg_after": os.getloadavg()},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=2))
    lq = result["latency_ms_per_stereo_query"]
    print(f"localisation at {w}x{h}, 1 thread, {len(frames)} stereo queries: p50 {lq['p50']:.0f} ms, "
          f"p95 {lq['p95']:.0f} ms, mean {lq['mean']:.0f} ms (CPU {cpu_ms:.0f} ms) -> "
          f"{result['stereo_queries_per_s']:.1f} stereo queries/s")
    print("  stages (ms, both views): " + ", ".join(f"{k} {v:.0f}" for k, v in result["stage_ms_mean"].items()))
    print(f"  consistent {accuracy['consistent_pairs']}/{accuracy['queries']}, median "
          f"{accuracy['median_position_error_cm']} cm / {accuracy['median_yaw_error_deg']} deg")
    print(f"VO episode {vo_ep}: {vo['frames']} frames, {vo['fps']:.1f} fps, drift {vo['drift_pct']:.2f}% of "
          f"{vo['distance_m']:.2f} m (max {vo['max_drift_pct']:.2f}%), lost {vo['lost_frames']}")
    print(f"load average before/after: {load_before} / {result['machine']['load_avg_after']}")
    print(f"wrote {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
