"""Stereo VO drift and speed on recorded episodes, with and without the base-odometry prior.

    .venv/bin/python benchmarks/bench_odometry.py DATA [DATA ...] [--episodes 0 1] [--frames N]
        [--backend stereo-klt] [--out out/bench_odometry]

Each episode of each DATA (``--episodes``: which ones, default all) is tracked twice by the
head stereo VO with the robot masked out: once with the motion prior the runtime gives it (the
camera's motion between frames from the recorded base odometry and the joint state) and once
purely visual. Reported per episode: distance travelled, final drift (% of the distance, and
the largest along the way), final rotation error, frames lost (and of them, vetoed: the prior
ruled the visual step out), keyframes and fps (tracking only). SIMULATION ONLY: drift needs
the simulator's ground truth. Prints a table and writes OUT/results.json (schema
mavp.bench_odometry/1); fps depends on what else runs on the machine, so the JSON records the
load average.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from mavp.data import Dataset  # noqa: E402
from mavp.odometry import evaluate_odometry  # noqa: E402
from mavp.provenance import dependency_versions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data", nargs="+")
    ap.add_argument("--episodes", type=int, nargs="*", default=None, help="default: every episode")
    ap.add_argument("--frames", type=int, default=None, help="the first N frames of each episode (default: all)")
    ap.add_argument("--backend", default="stereo-klt")
    ap.add_argument("--out", type=Path, default=Path("out/bench_odometry"))
    args = ap.parse_args()
    cv2.setNumThreads(1)
    load_before = os.getloadavg()
    rows = []
    for path in args.data:
        ds = Dataset(path)
        for e in (args.episodes if args.episodes is not None else ds.episode_indices):
            task = ds.task(int(e))
            row = {"data": str(ds.root), "task": task, "episode": int(e)}
            for name, prior in (("prior", True), ("visual", False)):
                r = evaluate_odometry(ds, int(e), args.frames, args.backend, motion_prior=prior)
                row[name] = r
            rows.append(row)
            p, v = row["prior"], row["visual"]
            print(f"{task} ep {e}: {p['distance_m']:.2f} m | prior {p['drift_pct']:.1f}% "
                  f"(max {p['max_drift_pct']:.1f}%) {p['final_rotation_error_deg']:.1f} deg, {p['keyframes']} kf, "
                  f"{p['lost_frames']} lost ({p['vetoed_frames']} vetoed), {p['fps']:.0f} fps | "
                  f"visual {v['drift_pct']:.1f}% "
                  f"{v['final_rotation_error_deg']:.1f} deg, {v['lost_frames']} lost", flush=True)
    summary = {name: {"median_drift_pct": float(np.median([r[name]["drift_pct"] for r in rows])),
                      "max_drift_pct": float(np.max([r[name]["drift_pct"] for r in rows])),
                      "median_fps": float(np.median([r[name]["fps"] for r in rows]))}
               for name in ("prior", "visual")}
    result = {"schema": "mavp.bench_odometry/1", "backend": args.backend, "opencv_threads": 1,
              "episodes": rows, "summary": summary,
              "versions": dependency_versions(),
              "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load_avg_before": load_before,
                          "load_avg_after": os.getloadavg()}}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=2))
    for name, s in summary.items():
        print(f"{name}: median drift {s['median_drift_pct']:.2f}%, worst {s['max_drift_pct']:.2f}%, "
              f"median {s['median_fps']:.0f} fps")
    print(f"wrote {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
