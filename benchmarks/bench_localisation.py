"""Map localisation latency per stereo query on one core, and stereo VO speed and drift.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_localisation.py MAP QUERY_DATA
        [--queries 50] [--seed 0] [--moving-masks stereo-flow] [--moving-test keypoints|pixels]
        [--max-keypoints 640,0] [--vo-episode E] [--vo-frames N]
        [--out out/bench_localisation]

Localisation: ``--queries`` held-out stereo pairs of QUERY_DATA (episodes that did not build
MAP) localised as the runtime does (robot masked, both views, gated), at the dataset's head
resolution (the mapping resolution), with OpenCV on one thread. Reported: latency per stereo
query (p50 / p95 / mean, ms) and per stage (moving masks when on, features, matching, PnP; both
views summed),
queries per second, and the acceptance / error figures of ``mavp map evaluate``.
``--max-keypoints`` (``LocaliserConfig.max_keypoints``, 0: the map's build setting) takes a
comma-separated list: each setting localises every query in turn, query by query, so that
their latencies are measured in the same conditions; the first is the headline, the others
are reported beside it with their latency as a ratio to it. VO: the CPU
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
    ap.add_argument("--max-keypoints", default=str(LocaliserConfig.max_keypoints or 0),
                    help="LocaliserConfig.max_keypoints, comma-separated settings to compare (0: the map's)")
    ap.add_argument("--vo-episode", type=int, default=None, help="default: the first held-out episode")
    ap.add_argument("--vo-frames", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("out/bench_localisation"))
    args = ap.parse_args()
    try:
        caps = [int(x) or None for x in args.max_keypoints.split(",")]
    except ValueError:
        ap.error(f"--max-keypoints takes integers separated by commas (0: the map's), got {args.max_keypoints!r}")
    cv2.setNumThreads(1)
    m, ds = load_map(args.map), Dataset(args.data)
    held = held_out_episodes(m, ds)
    load_before = os.getloadavg()
    robot = RobotModel.from_dataset(ds)
    cfgs = [LocaliserConfig(moving_masks=args.moving_masks, moving_test=args.moving_test, max_keypoints=k)
            for k in caps]
    locs = [Localiser(m, c, robot=robot) for c in cfgs]
    loc, cfg = locs[0], cfgs[0]
    picks = sample_queries(ds, held, args.queries, args.seed)
    frames = list(query_frames(ds, picks, loc))  # decode first: only localisation is timed
    names = ["moving_masks", "features", "matching", "pnp"]
    runs = [{"lat": [], "cpu": 0.0, "stages": {k: [] for k in names}} for _ in locs]
    for q in frames:
        for one, r in zip(locs, runs, strict=True):
            t0, c0 = time.perf_counter(), time.process_time()
            res = q.localise(one)
            r["lat"].append((time.perf_counter() - t0) * 1e3)
            r["cpu"] += time.process_time() - c0
            for k in names:
                r["stages"][k].append(res.timings_ms.get(k, 0.0))

    def figures(r, c):
        lat = r["lat"]
        acc = evaluate_localisation(m, ds, args.queries, args.seed, c)
        acc.pop("per_query")
        return {"max_keypoints": c.max_keypoints,
                "latency_ms_per_stereo_query": {"p50": float(np.percentile(lat, 50)),
                                                "p95": float(np.percentile(lat, 95)), "mean": float(np.mean(lat))},
                "cpu_ms_per_stereo_query": r["cpu"] * 1e3 / len(frames),
                "stereo_queries_per_s": 1e3 / float(np.mean(lat)),
                "stage_ms_mean": {k: float(np.mean(v)) for k, v in r["stages"].items()},
                "accuracy": acc}

    each = [figures(r, c) for r, c in zip(runs, cfgs, strict=True)]
    for e in each[1:]:
        e["mean_latency_ratio_to_first"] = (e["latency_ms_per_stereo_query"]["mean"]
                                            / each[0]["latency_ms_per_stereo_query"]["mean"])
    vo_ep = args.vo_episode if args.vo_episode is not None else held[0]
    vo = evaluate_odometry(ds, vo_ep, args.vo_frames)
    h, w = ds.camera_shapes["head_left"]
    result = {
        "schema": "mavp.bench_localisation/1", "map": str(m.path), "data": str(ds.root),
        "resolution": [w, h], "queries": len(frames), "opencv_threads": 1, "moving_masks": loc.moving_masks_mode,
        "moving_test": cfg.moving_test if loc.moving_masks_mode != "off" else None,
        **each[0], "compared": each[1:], "vo": vo,
        "versions": dependency_versions(),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load_avg_before": load_before,
                    "load_avg_after": os.getloadavg()},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=2))
    for e in each:
        lq, acc = e["latency_ms_per_stereo_query"], e["accuracy"]
        cap = e["max_keypoints"] or "the map's"
        ratio = f", {e['mean_latency_ratio_to_first']:.2f}x the first" if "mean_latency_ratio_to_first" in e else ""
        print(f"localisation at {w}x{h}, 1 thread, {len(frames)} stereo queries, {cap} keypoints: p50 "
              f"{lq['p50']:.0f} ms, p95 {lq['p95']:.0f} ms, mean {lq['mean']:.0f} ms "
              f"(CPU {e['cpu_ms_per_stereo_query']:.0f} ms) -> {e['stereo_queries_per_s']:.1f} stereo queries/s{ratio}")
        print("  stages (ms, both views): " + ", ".join(f"{k} {v:.0f}" for k, v in e["stage_ms_mean"].items()))
        print(f"  consistent {acc['consistent_pairs']}/{acc['queries']}, median "
              f"{acc['median_position_error_cm']} cm / {acc['median_yaw_error_deg']} deg")
    print(f"VO episode {vo_ep}: {vo['frames']} frames, {vo['fps']:.1f} fps, drift {vo['drift_pct']:.2f}% of "
          f"{vo['distance_m']:.2f} m (max {vo['max_drift_pct']:.2f}%), lost {vo['lost_frames']}")
    print(f"load average before/after: {load_before} / {result['machine']['load_avg_after']}")
    print(f"wrote {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
