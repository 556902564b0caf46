"""Map completeness over demo-sized builds: N recordings of other seeds, N maps, how many complete.

    .venv/bin/python benchmarks/bench_map_completeness.py [--builds 10] [--seeds 0,8,...]
        [--episodes 8] [--pairs 8] [--threads -1] [--work out/bench_map_completeness]
        [--out out/bench_map_completeness/results.json]

Each build is the map ``mavp demo`` builds (``mavp.eval.gate``: its task, the first
``map_episodes`` demos, the default ``MapConfig``), on a recording of another seed: build k records
``--episodes`` demos starting at seed ``k * --episodes`` (the demo's own seed 0 first; no two
builds share a demo), unless ``--seeds`` names the first seeds. Recordings and maps are kept in
``--work`` (WORK/seed<S>/ and WORK/map_seed<S>/); a recording of that task and seed with enough
episodes is reused, a map folder is rebuilt. Per build: complete or not, images registered /
selected, points, build time, the failed checks, and every image left out of the map with why
(never registered by COLMAP, deregistered as weakly linked, or as an odometry outlier), and the
frames re-registered after the mapper (``quality.reregistered``). Writes OUT (schema
mavp.bench_map_completeness/1) with the versions and the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("GLOG_minloglevel", "2")

from mavp.data import Dataset  # noqa: E402
from mavp.mapping import MapConfig, build_map, load_map  # noqa: E402
from mavp.provenance import dependency_versions, machine_info  # noqa: E402


def _recording(work: Path, task: str, seed: int, episodes: int) -> tuple[Path, float]:
    """WORK/seed<seed>: ``episodes`` demos of ``task`` from ``seed`` (reused when there); the
    seconds spent recording."""
    from mavp.sim.record import record_dataset

    path = work / f"seed{seed}"
    sim = path / "meta" / "mavp" / "sim.json"
    if sim.exists():
        meta = json.loads(sim.read_text())
        if meta.get("task") != task or meta.get("seed") != seed:
            raise SystemExit(f"mavp: error: {path} holds a recording of {meta.get('task')!r} seed "
                             f"{meta.get('seed')!r}, not {task!r} seed {seed}; move it or pick another --work")
        try:
            if len(Dataset(path).episode_indices) >= episodes:
                return path, 0.0
        except Exception:  # noqa: BLE001 (a partial recording: resume it below)
            pass
    t0 = time.perf_counter()
    record_dataset(task, episodes, path, seed=seed, resume=path.exists(), progress=False)
    return path, time.perf_counter() - t0


def _left_out(folder: Path, q: dict) -> list[dict]:
    """Every selected image that is not in the map, with why."""
    from mavp.mapping.layout import MapLayout
    from mavp.mapping.reconstruction import read_reconstruction

    layout = MapLayout(folder)
    names = [r["name"] for r in layout.read_references()["images"]]
    rec = read_reconstruction(layout.sparse_dir)
    registered = {im.name for im in rec.images.values() if im.has_pose} if rec is not None else set()
    weak = set(q.get("weakly_linked_images_removed", []))
    off = set(q.get("odometry_outliers_removed", []))
    out = []
    for n in names:
        if n in registered:
            continue
        why = ("weakly linked (deregistered)" if n in weak else "odometry outlier (deregistered)" if n in off
               else "not registered by the mapper")
        out.append({"image": n, "why": why})
    return out


def main() -> None:
    from mavp.eval.experiments import DEMO_PROFILES
    from mavp.eval.experiments import GATE_TASK as TASK

    demo = DEMO_PROFILES["demo"]
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--builds", type=int, default=10)
    ap.add_argument("--seeds", default=None, help="comma-separated first seeds (default: 0, E, 2E, ... for E episodes)")
    ap.add_argument("--episodes", type=int, default=demo.map_episodes, help="demos per map (the demo's)")
    ap.add_argument("--pairs", type=int, default=MapConfig().pairs_per_episode, help="stereo pairs per demo")
    ap.add_argument("--threads", type=int, default=MapConfig().num_threads, help="COLMAP threads (-1: all, the demo's)")
    ap.add_argument("--work", default="out/bench_map_completeness")
    ap.add_argument("--out", default=None, help="results JSON (default WORK/results.json)")
    args = ap.parse_args()
    if args.builds < 1 or args.episodes < 1:
        raise SystemExit("mavp: error: --builds and --episodes must be >= 1")
    try:
        seeds = ([int(s) for s in args.seeds.split(",") if s] if args.seeds
                 else [k * args.episodes for k in range(args.builds)])
    except ValueError:
        raise SystemExit(f"mavp: error: --seeds must be comma-separated integers, got {args.seeds!r}") from None
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    out = Path(args.out) if args.out else work / "results.json"
    config = MapConfig(episodes=tuple(range(args.episodes)), pairs_per_episode=args.pairs, num_threads=args.threads)
    report = {"schema": "mavp.bench_map_completeness/1", "task": TASK, "episodes": args.episodes,
              "config": config.to_dict(), "versions": dependency_versions(), "machine": machine_info(),
              "load_average_start": list(os.getloadavg()), "builds": []}
    t_all = time.perf_counter()
    for seed in seeds:
        data, record_s = _recording(work, TASK, seed, args.episodes)
        folder = work / f"map_seed{seed}"
        if folder.exists():
            shutil.rmtree(folder)
        t0 = time.perf_counter()
        build_map(data, folder, config=config, progress=False)
        wall = time.perf_counter() - t0
        m = load_map(folder)
        q = m.quality
        recon = json.loads((folder / "work" / "reconstruction.json").read_text())
        row = {"seed": seed, "data": str(data.resolve()), "complete": q["complete"],
               "registered_images": q["registered_images"], "selected_images": q["selected_images"],
               "points": q["points"], "components": q["component_sizes"],
               "failed_checks": sorted(k for k, c in q["checks"].items() if not c["passed"]),
               "left_out": _left_out(folder, q), "reregistered": q.get("reregistered", []),
               "odometry_outliers_reseated": q.get("odometry_outliers_reseated", []),
               # the mapper and the checks alone (the map before any re-registration)
               "before_reregistering": recon.get("before_reregistering", {}),
               "reregister_rounds": recon.get("reregister_rounds", []),
               "build_wall_s": round(wall, 1), "record_wall_s": round(record_s, 1),
               "timings_s": m.meta["timings_s"], "cpu_s": m.meta["cpu_s"],
               "load_average": list(os.getloadavg())}
        report["builds"].append(row)
        print(f"seed {seed:4d}: {'complete' if row['complete'] else 'INCOMPLETE'} "
              f"{row['registered_images']}/{row['selected_images']} images, {row['points']} points, "
              f"build {wall:.0f} s (record {record_s:.0f} s)"
              + (f"; failed {row['failed_checks']}" if row["failed_checks"] else "")
              + (f"; left out {[(x['image'], x['why']) for x in row['left_out']]}" if row["left_out"] else "")
              + (f"; re-registered {row['reregistered']}" if row["reregistered"] else ""), flush=True)
        # written after every build, so an interrupted run keeps what it measured
        report["complete_builds"] = sum(b["complete"] for b in report["builds"])
        report["wall_s"] = round(time.perf_counter() - t_all, 1)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=1) + "\n")
    print(f"complete: {report['complete_builds']}/{len(report['builds'])} builds; wrote {out}")


if __name__ == "__main__":
    main()
