"""What one core per worker costs and saves: BLAS threads in worker processes, and the
renderer's multisampling.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_workers.py [--out out/bench_workers.json]

1. A descriptor-sized matrix product ((1000, 128) x (128, 3000) float32, as in a localiser's
   mutual-nearest-neighbour match) in each of N worker processes at once: a plain ``spawn`` pool
   (OpenBLAS starts a thread per core in every worker) against ``mavp.parallel.worker_pool``
   (one BLAS thread per worker).
2. One 320 x 240 head-camera frame of ``disassemble_and_deliver`` with MuJoCo's default 4x
   multisampling against none (``cameras.msaa_samples``).

Prints a table and writes JSON. Timings are wall-clock on whatever else the machine is doing:
compare ratios measured in one run, not numbers across runs.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import time
from pathlib import Path

from mavp.parallel import default_workers  # no numpy: the workers' BLAS starts after the pool sets it
from mavp.provenance import dependency_versions


def _matmul_ms(repeats: int) -> float:
    import numpy as np

    rng = np.random.default_rng(0)
    a = rng.standard_normal((1000, 128)).astype(np.float32)
    b = rng.standard_normal((3000, 128)).astype(np.float32)
    a @ b.T
    t = time.perf_counter()
    for _ in range(repeats):
        a @ b.T
    return (time.perf_counter() - t) / repeats * 1e3


def _in_pool(make_pool, workers: int, repeats: int) -> list[float]:
    with make_pool(workers) as pool:
        return pool.map(_matmul_ms, [repeats] * workers)


def _render_ms(samples: int, frames: int) -> float:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from mavp.sim.env import SimEnv

    env = SimEnv("disassemble_and_deliver", render=False)
    env.reset(seed=0)
    env.model.vis.quality.offsamples = samples
    r = mujoco.Renderer(env.model, height=240, width=320)
    cam = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_CAMERA, "head_left")
    r.update_scene(env.data, camera=cam)
    r.render()
    t = time.perf_counter()
    for _ in range(frames):
        r.update_scene(env.data, camera=cam)
        r.render()
    ms = (time.perf_counter() - t) / frames * 1e3
    r.close()
    env.close()
    return ms


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--out", default="out/bench_workers.json")
    args = ap.parse_args()

    from mavp.parallel import worker_pool

    res: dict = {"schema": "mavp.bench/workers/1", "machine": platform.node(),
                 "versions": dependency_versions(), "cpus": os.cpu_count(),
                 "date": time.strftime("%Y-%m-%d %H:%M"), "workers": args.workers}
    plain = _in_pool(lambda n: mp.get_context("spawn").Pool(n), args.workers, args.repeats)
    one = _in_pool(worker_pool, args.workers, args.repeats)
    solo = _matmul_ms(args.repeats)
    res["matmul_ms"] = {"this_process": solo, "plain_pool": plain, "worker_pool": one}
    res["render_ms"] = {"msaa_4": _render_ms(4, args.frames), "msaa_0": _render_ms(0, args.frames)}

    print(f"matmul (1000x128 @ 128x3000 f32), {args.workers} workers at once:")
    print(f"  plain spawn pool      {', '.join(f'{x:.1f}' for x in plain)} ms")
    print(f"  mavp worker_pool      {', '.join(f'{x:.1f}' for x in one)} ms")
    print(f"  this process alone    {solo:.1f} ms")
    r = res["render_ms"]
    print(f"head frame 320x240: msaa 4 {r['msaa_4']:.1f} ms, msaa 0 {r['msaa_0']:.1f} ms "
          f"({r['msaa_4'] / r['msaa_0']:.2f}x)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
