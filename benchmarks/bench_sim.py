"""Simulator figures: step rates, demonstration length and success, recording throughput and
storage, and the three properties that make the paper's comparison meaningful.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_sim.py [--task T] [--seeds 20] [--out out/bench_sim.json]

Prints a table and writes JSON. Timings are wall-clock on whatever else the machine is doing:
compare ratios measured in one run, not numbers across runs.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from mavp.provenance import dependency_versions


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="disassemble_and_deliver")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--record-episodes", type=int, default=4)
    ap.add_argument("--out", default="out/bench_sim.json")
    args = ap.parse_args()

    from mavp.data import Dataset
    from mavp.robot.interface import Command
    from mavp.sim.checks import open_loop_replay_gap, start_spread
    from mavp.sim.demonstrator import run_demonstration
    from mavp.sim.env import SimEnv
    from mavp.sim.record import record_dataset

    res: dict = {"schema": "mavp.bench/sim/1", "task": args.task, "machine": platform.node(),
                 "versions": dependency_versions(), "date": time.strftime("%Y-%m-%d %H:%M")}
    env = SimEnv(args.task, render=False)
    env.reset(0)
    home = env.task.home_posture()
    idle = Command(np.zeros(3), home["torso"], home["arm"], np.zeros(2))
    t0 = time.perf_counter()
    for _ in range(100):
        env.apply(idle)
    res["control_steps_per_s_physics_only"] = 100 / (time.perf_counter() - t0)

    lengths, ok, wall = [], 0, []
    for seed in range(args.seeds):
        t0 = time.perf_counter()
        success, n = run_demonstration(env, seed)
        wall.append(time.perf_counter() - t0)
        ok += success
        lengths.append(n)
    res["demo_success"] = f"{ok}/{args.seeds}"
    res["demo_length_s_mean"] = float(np.mean(lengths)) / env.control_hz
    res["demo_wall_s_mean_no_render"] = float(np.mean(wall))

    # open-loop replay of the demos' velocity commands from the same start, new base errors
    gaps = [open_loop_replay_gap(env, seed, 10_000 + seed) for seed in range(min(args.seeds, 12))]
    res["open_loop_replay_end_gap_cm"] = {"median": 100 * float(np.median(gaps)), "max": 100 * float(np.max(gaps))}
    spread = start_spread(env, range(40))
    res["start_spread"] = {"x_cm": 100 * spread[0], "y_cm": 100 * spread[1], "yaw_deg": math.degrees(spread[2])}
    env.close()

    renv = SimEnv(args.task, render=True)
    renv.reset(0)
    t0 = time.perf_counter()
    for _ in range(50):
        renv.apply(idle)
        renv.observe()
    res["control_steps_per_s_with_4_cameras"] = 50 / (time.perf_counter() - t0)
    renv.close()

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        record_dataset(args.task, args.record_episodes, Path(tmp) / "d", progress=False)
        dt = time.perf_counter() - t0
        ds = Dataset(Path(tmp) / "d")
        frames = sum(ds.length(i) for i in ds.episode_indices)
        size = sum(p.stat().st_size for p in (Path(tmp) / "d").rglob("*") if p.is_file())
    res["record"] = {"episodes": args.record_episodes, "wall_s": dt, "s_per_episode": dt / args.record_episodes,
                     "frames": frames, "bytes_per_episode": size / args.record_episodes,
                     "projected_50_episodes_min": 50 * dt / args.record_episodes / 60,
                     "projected_50_episodes_gb": 50 * size / args.record_episodes / 1e9}
    print(json.dumps(res, indent=2))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
