"""When does a conveyor_picking policy close its hand, against when the parcel arrives?

    .venv/bin/python benchmarks/bench_conveyor_closes.py --demos DATA \
        --eval "ACT ff+fb=OUT/eval_act" --eval "DP chunks=OUT/eval_dp" --out closes.json

For the demos (DATA: a recorded or relabelled conveyor_picking dataset; each episode's phase is
in its recorded episode parameters) and for each evaluation folder (``mavp eval``'s eval.json + rollouts.json, rollouts
seeded as the folder's eval_config.json or the bench's) the time of the first right-hand close
is set against the parcel's arrival, its belt phase (drawn at reset from the seed) over the belt
speed. A close that follows the parcel rises with its arrival (slope near 1, r near 1); one set
by anything else (a clock, the arm's own motion) does not. Prints a table and writes the JSON
(schema ``mavp.bench_conveyor_closes/1``) with every rollout's close and offset from the parcel.
Reads the simulator for the phases only (no rendering); SIMULATION ONLY.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

TASK = "conveyor_picking"


def _fit(close_t, arrival_lead_s) -> dict:
    """Slope and correlation of close time on arrival (arrival = -lead: a parcel that leads arrives earlier)."""
    x, t = -np.asarray(arrival_lead_s, float), np.asarray(close_t, float)
    if len(t) < 3:
        return {"slope": None, "r": None, "close_t_range_s": [float(t.min()), float(t.max())] if len(t) else None}
    return {"slope": round(float(np.polyfit(x, t, 1)[0]), 3), "r": round(float(np.corrcoef(x, t)[0, 1]), 3),
            "close_t_range_s": [round(float(t.min()), 2), round(float(t.max()), 2)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--demos", type=Path, default=None, help="a conveyor_picking dataset (LeRobot layout)")
    ap.add_argument("--eval", action="append", default=[], metavar="NAME=DIR",
                    help="an evaluation folder of a conveyor_picking policy, named (repeatable)")
    ap.add_argument("--out", type=Path, required=True, help="JSON file to write")
    args = ap.parse_args()
    evals = []
    for item in args.eval:
        name, sep, folder = item.partition("=")
        if not sep or not (Path(folder) / "rollouts.json").is_file():
            ap.error(f"--eval takes NAME=DIR with DIR/rollouts.json, got {item!r}")
        evals.append((name.strip(), Path(folder)))
    if args.demos is None and not evals:
        ap.error("nothing to measure: give --demos and/or --eval")

    from mavp.data import features as F
    from mavp.sim.env import SimEnv

    env = SimEnv(TASK, render=False)
    speed = float(env.params["conveyor"]["speed_m_s"])

    def lead_s(seed: int) -> float:
        env.reset(int(seed))
        return float(env.episode_params["conveyor_phase_m"]) / speed

    out: dict = {"schema": "mavp.bench_conveyor_closes/1", "belt_speed_m_s": speed,
                 "what": "first right-hand close time against the parcel's arrival; offset_cm: hand minus the "
                         "parcel's grasp point (forward, left, up) in the robot frame at the close"}
    if args.demos is not None:
        from mavp.data.reader import Dataset

        ds = Dataset(args.demos)
        t_close, leads = [], []
        for index in ds.episode_indices:
            ep = ds.episode(index)
            if ep.task != TASK:
                raise SystemExit(f"{args.demos}: episode {index} is a {ep.task!r} demo, not {TASK}")
            grip = F.action_part(ep.frames, F.GRIPPER)[:, 1]
            if not (grip > 0.5).any():
                continue
            phase = ep.extra.get("episode_params", {}).get("conveyor_phase_m")
            t_close.append(float(ep.frames["timestamp"][int(np.argmax(grip > 0.5))]))
            leads.append(float(phase) / speed if phase is not None else lead_s(ep.extra.get("seed", index)))
        out["demos"] = {"dataset": str(args.demos), "n": len(t_close), **_fit(t_close, leads)}
    out["rollouts"] = {}
    for name, folder in evals:
        ev = json.loads((folder / "eval.json").read_text())
        if ev.get("task", TASK) != TASK:
            raise SystemExit(f"{folder}: an evaluation on {ev.get('task')!r}, not {TASK}")
        rolls = json.loads((folder / "rollouts.json").read_text())
        rolls = rolls["rollouts"] if isinstance(rolls, dict) else rolls
        rows = [{"seed": r["seed"], "success": bool(r["success"]), "lead_s": round(lead_s(r["seed"]), 3),
                 "close_t_s": r["closes"][0]["t"], "offset_cm": r["closes"][0]["offset_cm"]}
                for r in rolls if r.get("closes")]
        out["rollouts"][name] = {"folder": str(folder), "successes": sum(bool(r["success"]) for r in rolls),
                                 "n": len(rolls), "closed": len(rows),
                                 **_fit([w["close_t_s"] for w in rows], [w["lead_s"] for w in rows]), "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    print(f"{'':58s} {'success':>8s} {'closes':>10s} {'slope':>6s} {'r':>6s}")
    rows = ([("demos", out["demos"] | {"successes": "-", "n": out["demos"]["n"]})] if "demos" in out else []) + \
        list(out["rollouts"].items())
    for name, v in rows:
        rng = v["close_t_range_s"]
        closes = f"{rng[0]:.1f}-{rng[1]:.1f}s" if rng else "-"
        slope, r = ("-" if v[k] is None else v[k] for k in ("slope", "r"))
        print(f"{name[:58]:58s} {str(v['successes']) + '/' + str(v['n']):>8s} {closes:>10s} {slope:>6} {r:>6}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
