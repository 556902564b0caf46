"""A robot-side process for ``mavp serve``, here driving the MuJoCo simulator.

This is the template to copy for a real robot: replace ``SimEnv`` by your robot's drivers
(a ROS 2 node's latest messages, a vendor SDK) behind the same two calls, ``observe()`` ->
``mavp.robot.interface.Observation`` and ``apply(Command)``, and keep the loop as it is:

    client = PolicyClient(uri, token=token, reply_deadline_s=...)   # metadata: cameras, rate
    client.reset(seed)                      # at each episode start
    every control period:
        obs = robot.observe()               # capture time in seconds on a real-time clock
        reply = client.act(obs)             # base stopped if no reply within the deadline
        robot.apply(reply.command)          # body-frame base velocity, torso, arms, grippers

The robot side is responsible for what the client cannot do: the base driver must stop the base
by itself when commands stop (a ``cmd_vel`` timeout of a few control periods), the arms must
stay within their joint and velocity limits, and a person must hold the emergency stop.

    # terminal 1: a server on this machine (simulation: the base pose comes from the simulator)
    mavp serve RUN --pose-source ground-truth
    # terminal 2
    python examples/robot_client.py --task disassemble_and_deliver --seed 1000 --out out/robot_client.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def drive(env, client, seed: int, max_steps: int, realtime: bool = True, policy_seed: int | None = None) -> dict:
    """One episode of ``env`` (anything with ``reset(seed)``, ``observe()``, ``apply(cmd)``,
    ``control_hz``) commanded by ``client``; stops when the task's steps are done (simulation).
    ``policy_seed``: reseed the server's policy sampler for this episode (repeatable DP / FM)."""
    from mavp.data import features as F

    obs = env.reset(seed)
    client.reset(seed=policy_seed)
    period = 1.0 / env.control_hz
    record = {"seed": int(seed), "commands": [], "watchdog": [], "errors": [], "round_trip_ms": [],
              "trajectory": [np.asarray(obs.privileged[F.GT_BASE_POSE]).tolist()], "would_command": []}
    next_tick = time.monotonic()
    for _ in range(max_steps):
        reply = client.act(obs)
        env.apply(reply.command)
        record["commands"].append(np.concatenate([reply.command.base_velocity, reply.command.torso,
                                                  reply.command.arm, reply.command.gripper]).tolist())
        record["watchdog"].append(reply.watchdog)
        record["errors"].append(reply.error)
        record["round_trip_ms"].append(reply.round_trip_ms)
        would = reply.fields.get("would_command")
        record["would_command"].append(None if would is None else np.asarray(would["base_velocity"]).tolist())
        obs = env.observe()
        record["trajectory"].append(np.asarray(obs.privileged[F.GT_BASE_POSE]).tolist())
        if bool(obs.privileged[F.GT_STEPS_DONE].all()):
            break
        if realtime:  # a robot's clock runs at real time; the server checks that it does
            next_tick += period
            time.sleep(max(0.0, next_tick - time.monotonic()))
    record.update(success=bool(env.success), steps=len(record["commands"]),
                  late_or_refused=sum(e is not None for e in record["errors"]),
                  watchdog_stops=sum(w is not None for w in record["watchdog"]))
    return record


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--server", default="ws://127.0.0.1:8765")
    p.add_argument("--token", default=os.environ.get("MAVP_SERVE_TOKEN"), help="default: $MAVP_SERVE_TOKEN")
    p.add_argument("--task", default="disassemble_and_deliver")
    p.add_argument("--seed", type=int, default=1000, help="episode k uses SEED + k")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--max-steps", type=int, default=None, help="default: the task's time limit")
    p.add_argument("--sim-params", default=None, help="simulator parameter file (default: packaged)")
    p.add_argument("--reply-deadline", type=float, default=0.5, help="s; the base stops if no reply by then")
    p.add_argument("--out", default=None, help="write the episodes' records as JSON")
    args = p.parse_args(argv)

    os.environ.setdefault("MUJOCO_GL", "egl")
    from mavp.serve.client import PolicyClient, ServeError
    from mavp.sim.env import SimEnv
    from mavp.sim.params import load_sim_params

    try:
        client = PolicyClient(args.server, token=args.token, reply_deadline_s=args.reply_deadline)
    except ServeError as exc:
        raise SystemExit(f"robot_client: {exc}") from None
    with client:
        meta = client.metadata
        print(f"connected: {meta['policy']} {meta['variant']}, pose source {meta['pose_source']}, "
              f"{meta['control_hz']:g} Hz{', DRY RUN' if meta['dry_run'] else ''}")
        env = SimEnv(args.task, params=load_sim_params(args.sim_params), cameras=tuple(meta["observation"]["cameras"]))
        if abs(env.control_hz - meta["control_hz"]) > 1e-6:
            raise SystemExit(f"the simulator runs at {env.control_hz} Hz, the server at {meta['control_hz']} Hz")
        max_steps = args.max_steps or int(env.task.max_duration_s * env.control_hz)
        records = []
        for k in range(args.episodes):
            rec = drive(env, client, args.seed + k, max_steps)
            records.append(rec)
            print(f"seed {rec['seed']}: success={rec['success']} after {rec['steps']} steps, "
                  f"{rec['late_or_refused']} steps without a usable reply, "
                  f"{rec['watchdog_stops']} with the base stopped by a watchdog, "
                  f"round trip p50 {np.median(rec['round_trip_ms']):.1f} ms")
            gaps = sum("resumed after" in (w or "") for w in rec["watchdog"])
            if gaps:
                print(f"  {gaps} observation gaps longer than the server's {meta['observation_timeout_s']} s timeout: "
                      "this machine steps the simulator slower than the control rate (a loaded CPU?); "
                      "mavp serve --observation-timeout raises the limit")
        env.close()
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"schema": "mavp.robot_client/1", "episodes": records}))


if __name__ == "__main__":
    main()
