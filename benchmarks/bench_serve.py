"""The served robot's round trip through ``mavp serve``, alone and under a connection storm.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_serve.py [--run RUN] [--steps 400] [--hz 20]
        [--storm 49] [--out out/bench_serve.json] [--server-arg=--handshake-rate=0 ...]

A real server (``python -m mavp serve RUN --pose-source ground-truth --port 0``, in its own
process) serves a tiny trained run (``tests/helpers/serve.tiny_run``: the serving tests'
run, three 32x24 cameras) unless ``--run`` names one. One ``PolicyClient`` holds the session and
sends ``--steps`` observations paced at ``--hz``, alone; then ``--storm`` clients in another
process reconnect in a loop as fast as the server lets them (each a ``PolicyClient`` that is
refused, as a second robot or a misbehaving script would be), and the served client sends
``--steps`` more. Reported: the served client's round trip (``Reply.round_trip_ms``) p50 / p99 /
max and the replies missed within its 0.2 s deadline, alone and under the storm, and how many
connection attempts the storm made per second.

Everything runs on 127.0.0.1; the storm stops by itself after its time (and after at most
``--storm-attempts`` attempts per client). Timings are wall-clock on whatever else the machine
is doing (the load average is recorded): compare the two phases of one run, not runs on
different days.

Measured 2026-12-21 back to back on one 2-core host shared with other work (load average 7-13),
niced: before the gate (8343b9b) p50/p99 4.6/18.4 ms alone, 32.5/186.2 ms under the storm
(116 connections/s); now 4.9/22.7 ms alone, 6.9/35.5 ms under it (20 connections/s, the
default ``--handshake-rate``); now with ``--server-arg=--handshake-rate=0`` 21.6/155.9 ms
(197 connections/s).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------ the storm
def _refusal(text: str) -> str:
    if "busy" in text or "another robot session" in text:
        return "busy"
    m = re.search(r"HTTP (\d+)", text)
    return f"http_{m.group(1)}" if m else "refused_other"


def _storm(uri: str, clients: int, seconds: float, max_attempts: int, result) -> None:
    """``clients`` threads, each reconnecting until ``seconds`` have passed (or ``max_attempts``)."""
    from mavp.serve.client import PolicyClient, ServeError

    stop = time.monotonic() + seconds
    counts: dict[str, int] = {}
    lock = threading.Lock()

    def one() -> None:
        for _ in range(max_attempts):
            if time.monotonic() >= stop:
                return
            try:
                PolicyClient(uri, connect_timeout_s=5.0).close()
                kind = "got_a_session"
            except ServeError as exc:
                kind = _refusal(str(exc))
            except Exception as exc:  # noqa: BLE001 - counted, never fatal: the storm must go on
                kind = type(exc).__name__
            with lock:
                counts[kind] = counts.get(kind, 0) + 1

    t0 = time.monotonic()
    threads = [threading.Thread(target=one, daemon=True) for _ in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=seconds + 30)
    result.put({"attempts": sum(counts.values()), "seconds": time.monotonic() - t0, "outcomes": counts})


# ------------------------------------------------------------------------------ the server
def _start_server(run: Path, log: Path, extra: list[str]) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, "-m", "mavp", "serve", str(run), "--pose-source", "ground-truth", "--port", "0", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log.open("w"), env=env)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        m = re.search(r"listening on (ws://\S+?)[;\s(]", log.read_text() + " ")
        if m:
            return proc, m.group(1)
        if proc.poll() is not None:
            raise SystemExit(f"the server exited ({proc.returncode}):\n{log.read_text()}")
        time.sleep(0.2)
    proc.kill()
    raise SystemExit(f"the server did not start within 180 s:\n{log.read_text()}")


def _stop_server(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)


# ------------------------------------------------------------------------------ the served robot
def _observations(metadata: dict, seed: int = 0):
    from mavp.robot.interface import Observation

    rng = np.random.default_rng(seed)
    cams = {c: (s["height"], s["width"]) if s else (24, 32) for c, s in metadata["observation"]["cameras"].items()}
    t0 = time.monotonic()
    while True:
        images = {c: rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for c, (h, w) in cams.items()}
        yield Observation(time=time.monotonic() - t0, images=images, state=rng.normal(0, 0.2, 18),
                          odom_pose=np.zeros(3), privileged={"base_pose_world": np.zeros(3)})


def _drive(client, observations, steps: int, hz: float) -> dict:
    rtt, missed, errors = [], 0, {}
    next_tick = time.monotonic()
    for _ in range(steps):
        reply = client.act(next(observations))
        rtt.append(reply.round_trip_ms)
        if not reply.ok:
            missed += 1
            key = (reply.error or "?").split(":")[0]
            errors[key] = errors.get(key, 0) + 1
        next_tick += 1.0 / hz
        time.sleep(max(0.0, next_tick - time.monotonic()))
    a = np.asarray(rtt)
    return {"steps": steps, "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "mean_ms": float(a.mean()), "missed_deadline_or_error": missed,
            "errors": errors}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, default=None, help="a trained run (default: a tiny one, trained here)")
    ap.add_argument("--steps", type=int, default=400, help="observations per phase")
    ap.add_argument("--hz", type=float, default=20.0, help="the served client's rate")
    ap.add_argument("--deadline", type=float, default=0.2, help="the served client's reply deadline, s")
    ap.add_argument("--storm", type=int, default=49, help="reconnecting clients")
    ap.add_argument("--storm-attempts", type=int, default=100_000, help="attempts per storm client, at most")
    ap.add_argument("--warmup", type=float, default=2.0, help="s of storm before the measured steps")
    ap.add_argument("--server-arg", action="append", default=[], help="extra `mavp serve` argument (repeat)")
    ap.add_argument("--out", type=Path, default=Path("out/bench_serve.json"))
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from mavp.serve.client import PolicyClient

    tmp = Path(tempfile.mkdtemp(prefix="bench_serve_"))
    run = args.run
    if run is None:
        sys.path.insert(0, str(ROOT))  # the serving tests' tiny run: tests.helpers.serve
        import torch
        from tests.helpers.serve import tiny_run

        torch.set_num_threads(1)
        run = tiny_run(tmp / "run", variant="map-pose")
    result = {"schema": "mavp.bench_serve/1", "host": platform.node(), "cpus": os.cpu_count(),
              "python": platform.python_version(), "loadavg_start": os.getloadavg(), "hz": args.hz,
              "deadline_s": args.deadline, "storm_clients": args.storm, "server_args": args.server_arg,
              "server_env": {"OMP_NUM_THREADS": "1"}}
    proc, uri = _start_server(run, tmp / "server.log", args.server_arg)
    storm = None
    try:
        with PolicyClient(uri, reply_deadline_s=args.deadline) as client:
            obs = _observations(client.metadata)
            _drive(client, obs, 20, args.hz)  # warm up (first policy query, allocations)
            result["alone"] = _drive(client, obs, args.steps, args.hz)
            print("alone:", json.dumps(result["alone"]), flush=True)
            seconds = args.warmup + args.steps / args.hz + 5.0
            queue = mp.get_context("spawn").Queue()
            storm = mp.get_context("spawn").Process(target=_storm, args=(uri, args.storm, seconds,
                                                                        args.storm_attempts, queue))
            storm.start()
            _drive(client, obs, int(args.warmup * args.hz), args.hz)  # the storm ramps up
            result["storm"] = _drive(client, obs, args.steps, args.hz)
            print("storm:", json.dumps(result["storm"]), flush=True)
            stop = time.monotonic() + seconds + 60
            while queue.empty() and time.monotonic() < stop:  # keep the session until the storm has ended
                client.ping()
                time.sleep(0.2)
            counts = queue.get(timeout=10)
            storm.join(timeout=30)
            counts["attempts_per_s"] = counts["attempts"] / counts["seconds"]
            result["storm_connections"] = counts
            print("storm connections:", json.dumps(counts), flush=True)
    finally:
        if storm is not None and storm.is_alive():
            storm.terminate()
        _stop_server(proc)
    result["loadavg_end"] = os.getloadavg()
    result["server_log_tail"] = (tmp / "server.log").read_text().splitlines()[-5:]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    a, s = result["alone"], result["storm"]
    print(f"served client round trip p50/p99: alone {a['p50_ms']:.1f}/{a['p99_ms']:.1f} ms, under a "
          f"{args.storm}-client storm ({counts['attempts_per_s']:.0f} connections/s) {s['p50_ms']:.1f}/"
          f"{s['p99_ms']:.1f} ms (max {s['max_ms']:.1f}); missed: {a['missed_deadline_or_error']} / "
          f"{s['missed_deadline_or_error']} of {args.steps}; wrote {args.out}")


if __name__ == "__main__":
    main()
