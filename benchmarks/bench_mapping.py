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

A peer in the same run (``--peer colmap``, the default; ``--peer none`` skips it): COLMAP's
stock pipeline on the same reference images (``full``'s ``images/``, one camera per folder,
SIMPLE_RADIAL intrinsics estimated, no masks, no rig): pycolmap feature extraction, exhaustive
matching and incremental mapping, with the same thread count. Its largest model's cameras are
measured against the truth like the maps' (its scale is arbitrary: compare the Sim(3) errors),
and its wall time, registered images and errors are reported beside ``full``'s and as ratios.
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
from mavp.provenance import dependency_versions  # noqa: E402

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
    ap.add_argument("--peer", default="colmap", choices=("colmap", "none"),
                    help="also reconstruct the same images with COLMAP's stock pipeline")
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
              "config": config.to_dict(),
              "versions": dependency_versions(), "machine": {"platform": platform.platform(),
                                                      "cpus": os.cpu_count()},
              "variants": results}
    if args.peer == "colmap":
        report["peer"] = colmap_stock(out, dataset, args.threads, results["full"])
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


def colmap_stock(out: Path, dataset, threads: int, full: dict) -> dict:
    """COLMAP's stock pipeline on ``out/full/images`` (see the module docstring), against the
    truth and against ``full``'s row."""
    import numpy as np
    import pycolmap

    work = out / "colmap_stock"
    if work.exists():
        shutil.rmtree(work)
    (work / "sparse").mkdir(parents=True)
    images = out / "full" / "images"
    db = work / "database.db"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.num_threads = threads
    timings = {}
    t0 = time.perf_counter()
    pycolmap.extract_features(db, images, camera_mode=pycolmap.CameraMode.PER_FOLDER,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    timings["features"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pycolmap.match_exhaustive(db, matching_options=matching, device=pycolmap.Device.cpu)
    timings["matching"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    models = pycolmap.incremental_mapping(db, images, work / "sparse", options=mapping)
    timings["reconstruction"] = time.perf_counter() - t0
    timings["total"] = sum(timings.values())
    n_images = sum(1 for p in images.rglob("*") if p.is_file())
    row = {"pipeline": "pycolmap extract_features (per folder) + match_exhaustive + incremental_mapping",
           "models": len(models), "selected_images": n_images,
           "timings_s": {k: round(v, 1) for k, v in timings.items()}}
    if not models:
        row |= {"registered_images": 0, "complete": False}
    else:
        best = max(models.values(), key=lambda r: r.num_reg_images())
        world_from_cam = {}
        for img in best.images.values():
            if img.has_pose:
                cam_from_world = np.eye(4)
                cam_from_world[:3] = img.cam_from_world().matrix()
                world_from_cam[img.name] = np.linalg.inv(cam_from_world)
        row |= {"registered_images": len(world_from_cam), "complete": len(world_from_cam) == n_images,
                "points": best.num_points3D(),
                "reference_poses": evaluate_reference_poses(load_map(out / "full"), dataset, world_from_cam)}
    ref, mine = row.get("reference_poses") or {}, full.get("reference_poses") or {}
    ratio = (lambda a, b: None if a is None or not b else a / b)  # noqa: E731
    row["vs_full"] = {
        "wall_time": ratio(timings["total"], full["build_wall_s"]),
        "registered_images": ratio(row["registered_images"], full["registered_images"]),
        "median_position_error_sim3": ratio(ref.get("median_position_error_sim3_cm"),
                                            mine.get("median_position_error_sim3_cm")),
        "median_rotation_error": ratio(ref.get("median_rotation_error_deg"), mine.get("median_rotation_error_deg")),
    }
    print(f"colmap stock   registered={row['registered_images']}/{n_images} models={len(models)} "
          f"pos(sim3)={ref.get('median_position_error_sim3_cm', float('nan')):.2f}cm "
          f"rot={ref.get('median_rotation_error_deg', float('nan')):.3f}deg build={timings['total']:.0f}s; "
          f"against full: {json.dumps(row['vs_full'])}", flush=True)
    return row


def _cost(row) -> dict[str, float]:
    return {"cpu": sum(row["cpu_s"].get(s) or 0.0 for s in COST_STAGES),
            "wall": sum(row["timings_s"].get(s) or 0.0 for s in COST_STAGES)}


if __name__ == "__main__":
    main()
