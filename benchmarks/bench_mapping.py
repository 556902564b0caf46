"""Map construction (Table IV variants) on a recorded dataset, against simulator ground truth.

    .venv/bin/python benchmarks/bench_mapping.py DATA [--episodes 10] [--pairs 6]
        [--variants full,no-arm-mask,temporal-only,no-temporal,nn-matching]
        [--threads 1] [--out out/bench_mapping]

For each variant: complete or not, images registered / selected, points, mean reprojection
error and track length, reference-camera pose errors and metric scale error against ground
truth (SIMULATION ONLY: SE(3)/Sim(3) fit on the reference images), wall and CPU time per
stage, and the relative cost against ``full`` (matching + reconstruction, the paper's
definition; CPU time, which stays comparable when other processes share the cores). Once per
run: arm-mask IoU and dynamic-mask recall / precision against re-rendered simulator
segmentation (SIMULATION ONLY). The variants share the stages they do not change: each
starts from a copy of the full map's folder and reruns only what its settings invalidate.
Writes OUT/results.json (schema mavp.bench_mapping/1) and OUT/<variant>/ (the map folders).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("GLOG_minloglevel", "2")

from mavp.data import Dataset  # noqa: E402
from mavp.eval.segmentation import evaluate_masks  # noqa: E402
from mavp.mapping import VARIANTS, MapConfig, build_map, evaluate_reference_poses, load_map  # noqa: E402

COST_STAGES = ("matching", "reconstruction")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data")
    ap.add_argument("--episodes", type=int, default=10, help="first N readable episodes")
    ap.add_argument("--pairs", type=int, default=6, help="stereo pairs sampled per episode")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--threads", type=int, default=1, help="COLMAP threads")
    ap.add_argument("--out", default="out/bench_mapping")
    ap.add_argument("--no-mask-eval", action="store_true")
    args = ap.parse_args()

    dataset = Dataset(args.data)
    episodes = tuple(dataset.episode_indices[:args.episodes])
    config = MapConfig(episodes=episodes, pairs_per_episode=args.pairs, num_threads=args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    variants = [v for v in args.variants.split(",") if v]
    if variants[0] != "full":
        variants = ["full"] + [v for v in variants if v != "full"]
    results = {}
    t_all = time.perf_counter()
    for name in variants:
        folder = out / name
        if name != "full" and not folder.exists():
            shutil.copytree(out / "full", folder)
        t0 = time.perf_counter()
        build_map(dataset, folder, name, config, progress=True)
        wall = time.perf_counter() - t0
        m = load_map(folder)
        q = m.quality
        row = {"complete": q["complete"], "components": q["components"],
               "registered_images": q["registered_images"],
               "selected_images": q["selected_images"], "points": q["points"],
               "moving_landmarks_removed": q.get("moving_landmarks_removed", 0),
               "mean_reprojection_error_px": q["mean_reprojection_error_px"],
               "mean_track_length": q["mean_track_length"],
               "pairs": m.meta["pairs"], "matching": m.meta["matching"],
               "timings_s": m.meta["timings_s"], "cpu_s": m.meta["cpu_s"],
               "skipped_stages": m.meta["skipped_stages"], "build_wall_s": round(wall, 1),
               "reference_poses": evaluate_reference_poses(m, dataset)}
        results[name] = row
        print(f"{name:14s} complete={q['complete']!s:5s} "
              f"registered={q['registered_images']}/{q['selected_images']} "
              f"points={q['points']} (moving removed {q.get('moving_landmarks_removed', 0)}) "
              f"reproj={q['mean_reprojection_error_px']:.3f}px "
              f"pos={row['reference_poses'].get('median_position_error_cm', float('nan')):.2f}cm "
              f"scale_err={row['reference_poses'].get('scale_error_pct', float('nan')):.3f}% "
              f"build={wall:.0f}s", flush=True)
    full_cost = _cost(results["full"])
    for row in results.values():
        c = _cost(row)
        row["relative_cost_cpu"] = c["cpu"] / full_cost["cpu"] if full_cost["cpu"] else None
        row["relative_cost_wall"] = c["wall"] / full_cost["wall"] if full_cost["wall"] else None
    report = {"schema": "mavp.bench_mapping/1", "data": str(Path(args.data).resolve()),
              "episodes": list(episodes), "pairs_per_episode": args.pairs,
              "config": config.to_dict(), "machine": {"platform": platform.platform(),
                                                      "cpus": os.cpu_count()},
              "variants": results}
    if not args.no_mask_eval:
        t0 = time.perf_counter()
        report["masks"] = evaluate_masks(out / "full", dataset)  # SIMULATION ONLY
        report["masks"]["seconds"] = round(time.perf_counter() - t0, 1)
        print("masks:", json.dumps(report["masks"]), flush=True)
    report["wall_s"] = round(time.perf_counter() - t_all, 1)
    (out / "results.json").write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {out / 'results.json'}")
    for name, row in results.items():
        print(f"{name:14s} rel. cost cpu {row['relative_cost_cpu']:.2f} "
              f"wall {row['relative_cost_wall']:.2f}")


def _cost(row) -> dict[str, float]:
    return {"cpu": sum(row["cpu_s"].get(s) or 0.0 for s in COST_STAGES),
            "wall": sum(row["timings_s"].get(s) or 0.0 for s in COST_STAGES)}


if __name__ == "__main__":
    main()
