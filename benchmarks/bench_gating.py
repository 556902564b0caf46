"""Localiser gates swept offline: which thresholds keep held-out queries and reject other scenes?

    .venv/bin/python benchmarks/bench_gating.py MAP QUERY_DATA [--wrong-scene NAME=DATA ...]
        [--queries 100] [--seed 0] [--moving-masks stereo-flow] [--out out/bench_gating]

Every query (``--queries`` held-out stereo pairs of QUERY_DATA, and as many from each
``--wrong-scene`` dataset) is localised once with every gate open; the per-view figures the
gates look at (inliers, inlier fraction, reprojection error, camera-centre sigma) and the
stereo disagreement are kept, so each gate setting of the grid is applied afterwards without
localising again (the PnP + RANSAC result does not depend on the gates). For each setting:
held-out pairs accepted, their position error (median and max; SIMULATION ONLY, after the
SE(3) fit of the map on its reference images), and per wrong scene the pairs accepted and, for
a scene that shares the simulator's world, how far those accepted poses lie from the truth.
The default ``LocaliserConfig`` is marked in the table. Writes OUT/results.json (schema
mavp.bench_gating/1) with the raw per-query figures, so other grids can be tried from it.

A wrong scene that shares the map's room (another task recorded in it) is a hard case: its
correct localisations are accepted correctly; what matters there is the error of what is
accepted. A scene from another room must be rejected outright.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("GLOG_minloglevel", "2")

import numpy as np  # noqa: E402

from mavp.data import Dataset  # noqa: E402
from mavp.localisation import Localiser, LocaliserConfig  # noqa: E402
from mavp.localisation.evaluate import (  # noqa: E402
    _stereo,
    fit_world_from_map,
    held_out_episodes,
    query_frames,
    sample_queries,
    world_cameras,
)
from mavp.mapping import load_map  # noqa: E402
from mavp.robot.kinematics import RobotModel  # noqa: E402

OPEN = {"min_inliers": 6, "min_inlier_ratio": 0.0, "max_reprojection_error_px": 1e9, "max_position_sigma_cm": None,
        "consistency_cm": 1e9, "consistency_deg": 360.0}
GRID = {"min_inliers": (30, 50), "min_inlier_ratio": (0.4, 0.5, 0.6, 0.7), "max_position_sigma_cm": (0.25, 0.5, None)}


def _view(v) -> dict | None:
    if v is None or v.map_from_cam is None:
        return None
    cov = v.position_covariance_m2
    return {"inliers": v.inliers, "inlier_ratio": v.inlier_ratio, "reprojection_px": v.reprojection_error_px,
            "sigma_cm": None if cov is None else float(np.sqrt(np.trace(cov) / 3.0)) * 100}


def collect(loc: Localiser, ds: Dataset, picks, fit, robot) -> list[dict]:
    """One row per stereo query: both views' gate figures, the disagreement and the error."""
    left_cam = _stereo(ds)[0]
    rows = []
    for q in query_frames(ds, picks, loc):
        res, state, gt = q.localise(loc), q.state, q.gt_base_pose
        row = {"episode": q.episode, "frame": q.frame, "left": _view(res.left), "right": _view(res.right),
               "consistency_cm": None if res.consistency_m is None else res.consistency_m * 100,
               "consistency_deg": res.consistency_deg, "position_error_cm": None}
        if fit is not None and gt is not None and res.map_from_cam is not None and row["consistency_cm"] is not None:
            true_cam, est, _ = world_cameras(fit, robot, left_cam, state, gt, res.map_from_cam)
            row["position_error_cm"] = float(np.linalg.norm(est[:3, 3] - true_cam[:3, 3]) * 100)
        rows.append(row)
    return rows


def _view_passes(v: dict | None, g: dict, reproj_px: float) -> bool:
    if v is None or v["inliers"] < g["min_inliers"] or v["inlier_ratio"] < g["min_inlier_ratio"]:
        return False
    if v["reprojection_px"] is None or v["reprojection_px"] > reproj_px:
        return False
    s = g["max_position_sigma_cm"]
    return s is None or (v["sigma_cm"] is not None and v["sigma_cm"] <= s)


def accepted(row: dict, g: dict, base: LocaliserConfig) -> bool:
    """Whether the stereo query passes gate setting ``g`` (the rest as in ``base``)."""
    reproj = base.max_reprojection_error_px
    if not (_view_passes(row["left"], g, reproj) and _view_passes(row["right"], g, reproj)):
        return False
    return row["consistency_cm"] <= base.consistency_cm and row["consistency_deg"] <= base.consistency_deg


def summarise(rows: list[dict], g: dict, base: LocaliserConfig) -> dict:
    acc = [r for r in rows if accepted(r, g, base)]
    err = [r["position_error_cm"] for r in acc if r["position_error_cm"] is not None]
    return {"accepted": len(acc), "queries": len(rows),
            "median_error_cm": float(np.median(err)) if err else None, "max_error_cm": max(err) if err else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("map")
    ap.add_argument("data")
    ap.add_argument("--wrong-scene", action="append", default=[], metavar="NAME=DATA",
                    help="a dataset of another scene (repeatable); NAME labels it in the table")
    ap.add_argument("--queries", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--moving-masks", default="off", help="LocaliserConfig.moving_masks (off | stereo-flow)")
    ap.add_argument("--out", type=Path, default=Path("out/bench_gating"))
    args = ap.parse_args()
    m = load_map(args.map)
    base = LocaliserConfig(moving_masks=args.moving_masks)
    open_cfg = replace(base, **OPEN)
    fit = fit_world_from_map(m)
    sets = {"held-out": Dataset(args.data)}
    for spec in args.wrong_scene:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            ap.error(f"--wrong-scene takes NAME=DATA, got {spec!r}")
        sets[name] = Dataset(path)
    raw = {}
    for k, (name, ds) in enumerate(sets.items()):
        robot = RobotModel.from_dataset(ds)
        loc = Localiser(m, open_cfg, robot=robot)
        eps = held_out_episodes(m, ds) if name == "held-out" else ds.episode_indices
        picks = sample_queries(ds, eps, args.queries, args.seed + k)
        gt_ok = all(ds.has_ground_truth(e) for e, _ in picks)
        raw[name] = collect(loc, ds, picks, fit if gt_ok else None, robot)
        print(f"{name}: {len(raw[name])} queries localised with every gate open ({ds.root})", flush=True)
    default = {k: getattr(base, k) for k in GRID}
    table = []
    for values in itertools.product(*GRID.values()):
        g = dict(zip(GRID, values, strict=True))
        table.append({"gates": g, "default": g == default, **{n: summarise(r, g, base) for n, r in raw.items()}})
    result = {"schema": "mavp.bench_gating/1", "map": str(m.path), "map_complete": m.complete,
              "moving_masks": base.moving_masks,
              "fixed": {"max_reprojection_error_px": base.max_reprojection_error_px,
                        "consistency_cm": base.consistency_cm, "consistency_deg": base.consistency_deg},
              "grid": {k: list(v) for k, v in GRID.items()}, "table": table, "queries": raw}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=1))

    def cell(s: dict) -> str:
        e = "" if s["median_error_cm"] is None else f" ({s['median_error_cm']:.2f} / {s['max_error_cm']:.1f} cm)"
        return f"{s['accepted']}/{s['queries']}{e}"

    print(f"\n{m.path} (complete: {m.complete}); accepted (median / max position error when known)")
    print("| min inliers | min fraction | max sigma cm | " + " | ".join(raw) + " |")
    print("|---|---|---|" + "---|" * len(raw))
    for t in table:
        g = t["gates"]
        mark = " (default)" if t["default"] else ""
        print(f"| {g['min_inliers']} | {g['min_inlier_ratio']} | {g['max_position_sigma_cm']}{mark} | "
              + " | ".join(cell(t[n]) for n in raw) + " |")
    print(f"wrote {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
