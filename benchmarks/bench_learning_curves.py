"""Learning curves of the policy (issue 28, item 1): success and validation loss against the
training budget, for chosen variants and tasks, with and without the simulator's base error
model, with the step at which each failed rollout stopped.

    .venv/bin/python benchmarks/bench_learning_curves.py --out out/curves \
        [--tasks disassemble_and_deliver,lidded_box_packing] [--variants velocity,map-pose-aug] \
        [--steps 1500,3000,6000,12000] [--base-error on,off] [--profile quick] [--rollouts N] \
        [--executor local|ray] [--dry-run]
    .venv/bin/python benchmarks/bench_learning_curves.py --out out/curves \
        --points lidded_box_packing:map-pose-aug:12000:on,disassemble_and_deliver:velocity:12000:off
    .venv/bin/python benchmarks/bench_learning_curves.py --out out/curves \
        --points lidded_box_packing:map-pose-aug:1500:on --overrides lr=3e-4
    .venv/bin/python benchmarks/bench_learning_curves.py --out out/curves \
        --points disassemble_and_deliver:map-pose-aug:1500:on:dp,disassemble_and_deliver:map-pose-aug:1500:on:fm

Every point is its own training (its own cosine schedule to that many steps), so a point answers
"what does this budget buy", not "where was a longer run at that step". The points are units of
``mavp bench`` (record -> relabel on the simulator's true pose -> train -> eval) in
``OUT/cache``: point OUT at a bench's output folder and the units it holds (the quick profile's
1500-step cells, the records) are reused; an interrupted run resumes. Writes
``OUT/learning_curves.json`` (schema ``mavp.bench_learning_curves/1``) and
``OUT/learning_curves.png``, and prints a table. The pose source of every point is the
simulator's true base pose (``map_frame: ground-truth``), as in the quick bench's q1.

Each point also says where its rollouts first park against where the demos first park
(``first_park``: forward / left cm and yaw deg in the frame of the demos' median first stop, by
the simulator's true base pose), which is what a base that cannot park precisely shows first,
beside how far the demos' own commands, executed exactly, would have parked from where the demos
truly parked (``demo_command_drift_*``: the per-demo spread of it is the base error that the
demonstrator corrected on the true pose, and that a velocity policy has to correct by sight),
and how much of its start heading error each point keeps at that park (``start_yaw_kept``: 1
= none of it corrected), and where the hand was at each failed rollout's first gripper close
that held nothing (``missed_close``: forward / left / up cm from the nearest object's grasp
point, in the base frame), and where each failed rollout last let an object go against the
point the task names for it (``missed_release``, e.g. bag_packing's hook).

``--overrides KEY=VALUE,...`` trains every point with those training overrides (``train_policy``'s
keys, e.g. ``lr=3e-4``, ``batch_size=64``, ``act.d_model=192``): a recipe, which gets its own
units beside the default recipe's and is named in the JSON (``overrides``) and the plot.

Reading the curves: a floor that rises with steps is training budget; one that stays flat while
the validation loss falls is capacity or the task (failures stopping at the same step say which
step); the same curve with and without the base error says whether the error model is what
costs success.

``--encoder KEY=VALUE,...`` (a profile with a frozen encoder, ``quick-frozen``) pretrains the
bench's encoder with those ``PretrainConfig`` fields changed, e.g. ``image_size=[256,192]``: its own
encoder unit, and so its own trainings; named in the JSON (``encoder``) and the plot. With
``--overrides feature_pool=null`` the policies read every feature-map cell instead of the
profile's pooled tokens: together, the visual-capacity question (resolution, tokens).

``--ensemble-newest PARTS`` rolls every point out with those action parts taken from the newest
chunk instead of the temporal ensemble's average (``mavp eval --ensemble-newest``; e.g. ``base``
for a velocity policy): new eval units on the same trainings.

A point's optional fifth field is the policy family (``act``, the default, ``dp`` or ``fm``),
trained with its preset as ``mavp bench q7`` trains it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from mavp.eval.experiments import PROFILES, eval_unit, train_unit
from mavp.eval.units import Cache, Unit, closure, run_local, run_ray
from mavp.policy.ensemble import check_ensemble_newest
from mavp.provenance import dependency_versions, machine_info

SCHEMA = "mavp.bench_learning_curves/1"


def _sim_params(base_error: str) -> dict | None:
    """None (the default parameters, so the bench's own units are reused) or without base error."""
    if base_error == "on":
        return None
    from mavp.sim.params import load_sim_params, without_base_error

    return without_base_error(load_sim_params())


POLICIES = ("act", "dp", "fm")


def grid(tasks, variants, steps, base_errors, policy: str = "act") -> list[tuple[str, str, int, str, str]]:
    """Every (task, variant, steps, base_error, policy) of the cross product, in that order."""
    return [(t, v, n, be, policy) for t in tasks for v in variants for n in steps for be in base_errors]


def parse_points(text: str) -> list[tuple[str, str, int, str, str]]:
    """``task:variant:steps:on|off[:act|dp|fm]`` comma-separated -> [(task, variant, steps,
    base_error, policy)]."""
    out = []
    for item in (x.strip() for x in text.split(",") if x.strip()):
        parts = item.split(":")
        if (len(parts) not in (4, 5) or parts[3] not in ("on", "off") or not parts[2].isdigit()
                or (len(parts) == 5 and parts[4] not in POLICIES)):
            raise ValueError(f"a point is task:variant:steps:on|off[:{'|'.join(POLICIES)}], got {item!r}")
        out.append((parts[0], parts[1], int(parts[2]), parts[3], parts[4] if len(parts) == 5 else "act"))
    return out


def parse_overrides(text: str | None) -> dict:
    """``key=value,...`` -> {key: value} with values parsed as JSON where they are (numbers,
    true/false, null, lists such as ``cameras=["head_left","head_right"]``, whose commas do not
    split), other values kept as strings."""
    items, depth, cur = [], 0, ""
    for ch in text or "":
        depth += (ch in "[{") - (ch in "]}")
        if ch == "," and depth == 0:
            items.append(cur)
            cur = ""
        else:
            cur += ch
    items.append(cur)
    out: dict = {}
    for item in (x.strip() for x in items if x.strip()):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"an override is key=value, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value.strip()
    return out


def points(profile: str, wanted, rollouts: int | None, overrides: dict | None = None,
           park_hold_m: float = 0.0, encoder: dict | None = None, ensemble_newest=()):
    """[(task, variant, steps, base_error, policy, eval unit)] of every (task, variant, steps,
    base_error[, policy]) in ``wanted`` (policy: "act" when left out), on the simulator's true
    pose (``map_frame="ground-truth"``), each trained with ``overrides`` on top of what the
    profile gives it, and rolled out with the runtime's park hold where ``park_hold_m`` > 0.
    ``encoder``: ``PretrainConfig`` fields that change the profile's frozen encoder;
    ``ensemble_newest``: action parts the rollouts take from the newest chunk (ensembled families)."""
    newest = check_ensemble_newest(ensemble_newest, True)
    p = replace(PROFILES[profile], map_frame="ground-truth")
    if encoder:
        if p.encoder is None:
            frozen = sorted(k for k, v in PROFILES.items() if v.encoder is not None)
            raise ValueError(f"--encoder changes a frozen encoder, which profile {profile!r} does not "
                             f"pretrain; use one that does: {frozen}")
        from mavp.policy.pretrain import PretrainConfig

        fields = sorted(f.name for f in dataclasses.fields(PretrainConfig))
        unknown = sorted(set(encoder) - set(fields))
        if unknown:
            raise ValueError(f"--encoder: unknown PretrainConfig fields {unknown}; choose from {fields}")
        PretrainConfig(**(p.encoder | encoder))  # a bad value is one line here, not in a worker
        p = replace(p, encoder=p.encoder | encoder)
    if rollouts:
        p = replace(p, rollouts=rollouts)
    p = replace(p, tasks=tuple(dict.fromkeys(p.tasks + tuple(t for t, *_ in wanted))))
    out = []
    for task, variant, n, be, *rest in wanted:
        policy = rest[0] if rest else "act"
        pn, sim = replace(p, steps=n, family_steps={}), _sim_params(be)
        train = train_unit(pn, task, variant, policy, sim_params=sim)
        if overrides:  # without any, the bench's own units (and their cache keys) stay as they are
            tag = ", ".join(f"{k}={v}" for k, v in overrides.items())
            train = Unit("train", train.config | {"overrides": train.config["overrides"] | overrides},
                         train.deps, label=f"{train.label} ({tag})")
        hold = {"park_hold_m": park_hold_m} if park_hold_m else {}  # off: the bench's own eval keys
        if newest:
            if policy not in p.temporal_ensemble:
                raise ValueError(f"--ensemble-newest needs temporally ensembled rollouts; profile {profile!r} "
                                 f"ensembles {list(p.temporal_ensemble)}, not {policy!r}")
            hold["ensemble_newest"] = list(newest)
        out.append((task, variant, n, be, policy,
                    eval_unit(pn, task, variant, policy, sim_params=sim, train=train, **hold)))
    return out


def _failed_at(rollouts: list[dict], step_names: list[str]) -> dict[str, int]:
    """step name -> how many failed rollouts stopped before finishing it (their first undone step)."""
    counts = {name: 0 for name in step_names}
    for r in rollouts:
        if r["success"]:
            continue
        done = list(r["steps_done"])
        first = next((k for k, d in enumerate(done) if not d), len(done) - 1)
        counts[step_names[first]] += 1
    return counts


def _val_curve(metrics: Path) -> list[dict]:
    rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    return [{"step": r["step"], "val_l1": r["val_l1"]} for r in rows if "val_l1" in r]


def first_stop(poses: np.ndarray, hz: float, within_m: float = 0.015, hold_s: float = 1.0,
               moving_mps: float = 0.05) -> int | None:
    """Index of the first frame from which the base, once it has moved (faster than
    ``moving_mps``), stays within ``within_m`` of where it is for ``hold_s``: where it first
    parks (a pose controller's corrections of 1-3 cm/s while parked do not count as driving)."""
    v = np.r_[np.hypot(*np.diff(poses[:, :2], axis=0).T) * hz, 0.0]
    moved = np.cumsum(v > moving_mps) > 0
    n = max(1, int(round(hold_s * hz)))
    for k in range(len(poses) - n):
        if moved[k] and np.hypot(*(poses[k:k + n + 1, :2] - poses[k, :2]).T).max() < within_m:
            return k
    return None


def start_yaw_kept(start_deg: np.ndarray, park_deg: np.ndarray) -> float | None:
    """Least-squares slope of the first park's yaw offset on the start's (both in degrees against
    the demos' park heading): 1 when a policy parks with the heading error it started with, 0
    when it corrects it as the demos do. None under 3 parked rollouts or without start spread."""
    if len(start_deg) < 3 or np.ptp(start_deg) < 1.0:
        return None
    a = np.c_[start_deg, np.ones(len(start_deg))]
    return round(float(np.linalg.lstsq(a, park_deg, rcond=None)[0][0]), 3)


def command_drift(poses: np.ndarray, velocity: np.ndarray, hz: float, k: int) -> list[float]:
    """Where a base that executed its commands exactly would be at frame ``k``, against where it
    is (``poses``, (T, 3) true x, y, yaw): forward / left cm in the frame of ``poses[k]`` and yaw
    deg. ``velocity``: (T, 3) commanded body-frame (vx, vy, wz), integrated from ``poses[0]``.
    For a demo, the part of it that differs between demos is the correction its demonstrator
    closed on the true pose, which a velocity policy must close by what it sees."""
    from mavp.geometry import se2_compose, se2_relative

    world_from_base = np.asarray(poses[0], float)
    for step in np.asarray(velocity, float)[:k] / hz:  # each command's motion in the body frame
        world_from_base = se2_compose(world_from_base, step)
    d = se2_relative(np.asarray(poses[k], float), world_from_base)
    return [100 * float(d[0]), 100 * float(d[1]), float(np.degrees(d[2]))]


def first_park(cache: Cache, labels: Unit, rollouts: list[dict]) -> dict:
    """Where each rollout first parks against where the demos first park (the median of their
    first stops, by the simulator's true base pose): forward and left offsets (cm) in the frame
    of that pose, and the yaw offset (deg). A velocity policy that cannot park precisely shows
    here before anything else."""
    from mavp.data import Dataset
    from mavp.data import features as F
    from mavp.geometry import se2_relative

    ds = Dataset(cache.path(labels))
    stops, drift = [], []
    for i in ds.episode_indices:
        frames = ds.episode(i).frames
        p = np.asarray(frames[F.BASE_POSE_MAP], float)
        k = first_stop(p, float(ds.fps))
        if k is not None:
            stops.append(p[k])
            drift.append(command_drift(p, F.action_part(frames, F.BASE_VELOCITY), float(ds.fps), k))
    if not stops:
        return {}
    drift = np.array(drift)
    s = np.array(stops)
    ref = np.array([np.median(s[:, 0]), np.median(s[:, 1]), np.arctan2(np.sin(s[:, 2]).mean(), np.cos(s[:, 2]).mean())])

    def ref_from(pose) -> list[float]:  # forward, left (cm) and yaw (deg) of pose in the reference's frame
        d = se2_relative(ref, np.asarray(pose, float))
        return [100 * float(d[0]), 100 * float(d[1]), float(np.degrees(d[2]))]

    offsets, start_yaw = [], []
    for r in rollouts:
        tr = np.asarray(r["trajectory"], float)
        k = first_stop(tr, float(r.get("control_hz") or 10.0)) if len(tr) else None
        if k is None:
            offsets.append(None)
            continue
        offsets.append([round(v, 2) for v in ref_from(tr[k])])
        start_yaw.append(ref_from(tr[0])[2])
    got = np.array([o for o in offsets if o is not None]).reshape(-1, 3)
    demo = np.array([ref_from(p) for p in s])
    return {"reference": ref.round(4).tolist(), "demos": len(s),
            "demo_spread_median_abs": np.median(np.abs(demo), 0).round(2).tolist(),
            # the demos' commands alone, against their true first park: the median (what latency and
            # acceleration limits do to every demo alike) and the median abs deviation from it (the
            # per-demo correction of the base error that the demonstrator closed)
            "demo_command_drift_median": np.median(drift, 0).round(2).tolist(),
            "demo_command_drift_spread_median_abs": np.median(np.abs(drift - np.median(drift, 0)), 0).round(2).tolist(),
            "rollouts": offsets, "parked": int(len(got)),
            "start_yaw_kept": start_yaw_kept(np.array(start_yaw), got[:, 2]),
            "median_abs_forward_left_cm_yaw_deg": np.median(np.abs(got), 0).round(2).tolist() if len(got) else None,
            "within_2cm_2deg": int(((np.hypot(got[:, 0], got[:, 1]) <= 2) & (np.abs(got[:, 2]) <= 2)).sum())}


def missed_closes(rollouts: list[dict]) -> dict:
    """Where the hand was at each failed rollout's first gripper close that held nothing (the
    rollouts' ``closes``, SimEnv's close events): its offset from the nearest object's grasp
    point (forward / left / up cm in the base frame) and the median over those rollouts. {} for
    rollouts recorded before close events were."""
    if not rollouts or "closes" not in rollouts[0]:
        return {}
    firsts = [None if r["success"] else next((c for c in r["closes"] if c["held"] is None and c["offset_cm"]), None)
              for r in rollouts]
    got = [c for c in firsts if c is not None]
    return {"rollouts": firsts, "missed": len(got),
            "median_offset_cm": np.median([c["offset_cm"] for c in got], 0).round(2).tolist() if got else None,
            "median_distance_cm": round(float(np.median([c["distance_cm"] for c in got])), 2) if got else None}


def missed_releases(rollouts: list[dict]) -> dict:
    """Where each failed rollout last let go of an object that has a release point (the
    rollouts' ``releases``, SimEnv's release events): the object's offset from that point
    (forward / left / up cm in the base frame) and the median over those rollouts. {} for
    rollouts recorded before release events were."""
    if not rollouts or "releases" not in rollouts[0]:
        return {}
    lasts = [None if r["success"] else next((e for e in reversed(r["releases"]) if e["target"]), None)
             for r in rollouts]
    got = [e for e in lasts if e is not None]
    return {"rollouts": lasts, "missed": len(got),
            "median_offset_cm": np.median([e["offset_cm"] for e in got], 0).round(2).tolist() if got else None,
            "median_distance_cm": round(float(np.median([e["target_cm"] for e in got])), 2) if got else None}


def summarise(cache: Cache, pts) -> list[dict]:
    rows = []
    for task, variant, n, be, policy, u in pts:
        res = json.loads((cache.path(u) / "eval.json").read_text())
        train = u.deps[0]
        rollouts = json.loads((cache.path(u) / "rollouts.json").read_text())["rollouts"]
        names = list(res["per_step_success"])
        curve = _val_curve(cache.path(train) / "run" / "metrics.jsonl")
        wall = json.loads((cache.path(train) / "train_time.json").read_text())["wall_s"]
        rows.append({"task": task, "variant": variant, "policy": policy, "steps": n, "base_error": be,
                     "n": res["rollouts"], "successes": res["successes"], "success_rate": res["success_rate"],
                     "success_ci95": res["success_ci95"], "per_step_success": res["per_step_success"],
                     "failed_at": _failed_at(rollouts, names), "position_rmse_cm": res.get("position_rmse_cm"),
                     "val_l1_final": curve[-1]["val_l1"] if curve else None, "val_curve": curve,
                     "first_park": first_park(cache, train.deps[0], rollouts),
                     "missed_close": missed_closes(rollouts), "missed_release": missed_releases(rollouts),
                     "train_wall_s": wall, "eval_unit": u.key})
    return rows


def plot(rows: list[dict], path: Path, overrides: dict | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_s, ax_p, ax_v) = plt.subplots(1, 3, figsize=(15, 4))
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["task"], r["policy"], r["variant"], r["base_error"]), []).append(r)
    for (task, policy, variant, be), rs in sorted(groups.items()):
        variant = variant if policy == "act" else f"{policy} {variant}"
        rs = sorted(rs, key=lambda r: r["steps"])
        x = [r["steps"] for r in rs]
        y = [100 * r["success_rate"] for r in rs]
        lo = [100 * r["success_ci95"][0] for r in rs]
        hi = [100 * r["success_ci95"][1] for r in rs]
        style = "-" if be == "on" else "--"
        label = f"{task} {variant} (base error {be})"
        line, = ax_s.plot(x, y, style, marker="o", label=label)
        ax_s.fill_between(x, lo, hi, color=line.get_color(), alpha=0.12)
        parks = [(r["steps"], r["first_park"]["median_abs_forward_left_cm_yaw_deg"]) for r in rs
                 if r.get("first_park", {}).get("median_abs_forward_left_cm_yaw_deg")]
        if parks:
            ax_p.plot([n for n, _ in parks], [np.hypot(m[0], m[1]) for _, m in parks], style, marker="o",
                      color=line.get_color(), label=f"{task} {variant}: position")
            ax_p.plot([n for n, _ in parks], [m[2] for _, m in parks], style, marker="x", color=line.get_color(),
                      alpha=0.6, label=f"{task} {variant}: yaw (deg)")
        longest = rs[-1]["val_curve"]
        if longest:
            ax_v.plot([c["step"] for c in longest], [c["val_l1"] for c in longest], style, color=line.get_color(),
                      label=f"{label}, {rs[-1]['steps']}-step run")
    ax_s.set(xscale="log", xlabel="training steps (one training per point)", ylabel="success % [95% Wilson]",
             ylim=(-2, 102), title="success vs training budget")
    ax_p.set(xscale="log", xlabel="training steps", ylabel="cm (o) / deg (x), median over rollouts",
             title="first park against the demos' (forward, left; yaw)")
    ax_v.set(xlabel="step", ylabel="validation L1 (normalised)", yscale="log", title="validation loss")
    ax_p.legend(fontsize=6)
    for ax in (ax_s, ax_p, ax_v):
        ax.grid(alpha=0.3)
    ax_s.legend(fontsize=7)
    recipe = "cpu preset" + (" with " + ", ".join(f"{k}={v}" for k, v in overrides.items()) if overrides else "")
    fig.suptitle(f"pose source: simulator true base pose; {recipe}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/learning_curves"))
    ap.add_argument("--tasks", default="disassemble_and_deliver,lidded_box_packing")
    ap.add_argument("--variants", default="velocity,map-pose-aug")
    ap.add_argument("--steps", default="1500,3000,6000,12000")
    ap.add_argument("--base-error", default="on,off", help="on, off or both (on,off)")
    ap.add_argument("--points", default=None,
                    help="task:variant:steps:on|off[:act|dp|fm],... instead of the grid of "
                         "--tasks/--variants/--steps/--base-error/--policy")
    ap.add_argument("--policy", default="act", choices=POLICIES, help="the grid's policy family")
    ap.add_argument("--park-hold", type=float, default=0.0, metavar="M",
                    help="roll out with the runtime's park hold (RuntimeConfig.park_hold_m, m; 0: off)")
    ap.add_argument("--overrides", default=None,
                    help="key=value,... training overrides for every point (a recipe), e.g. lr=3e-4")
    ap.add_argument("--encoder", default=None,
                    help="key=value,... PretrainConfig fields of the frozen encoder (a frozen profile), "
                         "e.g. image_size=[256,192]")
    ap.add_argument("--ensemble-newest", default=None, metavar="PARTS",
                    help="roll out with these action parts (e.g. base) from the newest chunk, not the "
                         "ensemble's average")
    ap.add_argument("--profile", default="quick", choices=sorted(PROFILES))
    ap.add_argument("--rollouts", type=int, default=None, help="rollouts per point (default: the profile's)")
    ap.add_argument("--executor", default="local", choices=("local", "ray"))
    ap.add_argument("--dry-run", action="store_true", help="list the units and which the cache holds; run nothing")
    args = ap.parse_args()
    split = lambda s: [x.strip() for x in s.split(",") if x.strip()]  # noqa: E731
    base_errors = split(args.base_error)
    bad = [b for b in base_errors if b not in ("on", "off")]
    if bad:
        ap.error(f"--base-error takes on and/or off, got {bad}")
    try:
        steps = [int(s) for s in split(args.steps)]
    except ValueError:
        ap.error(f"--steps takes comma-separated integers, got {args.steps!r}")
    wanted = grid(split(args.tasks), split(args.variants), steps, base_errors, args.policy)
    if args.points:
        try:
            wanted = parse_points(args.points)
        except ValueError as exc:
            ap.error(str(exc))
    try:
        overrides, encoder = parse_overrides(args.overrides), parse_overrides(args.encoder)
        newest = check_ensemble_newest(args.ensemble_newest, True)
        pts = points(args.profile, wanted, args.rollouts, overrides, args.park_hold, encoder, newest)
    except ValueError as exc:
        ap.error(str(exc))
    cache = Cache(args.out / "cache")
    units = closure([u for *_, u in pts])
    todo = [u for u in units if not cache.done(u)]
    print(f"{len(pts)} points, {len(units)} units, {len(todo)} to compute "
          f"({sum(u.stage == 'train' for u in todo)} trainings)", flush=True)
    if args.dry_run:
        for u in units:
            print(f"  {'cached ' if cache.done(u) else 'compute'} {u.stage:8s} {u.label or u.key}")
        return
    t0 = time.time()
    log = (run_ray if args.executor == "ray" else run_local)([u for *_, u in pts], cache)
    rows = summarise(cache, pts)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"schema": SCHEMA, "profile": args.profile, "map_frame": "ground-truth", "odometry": "wheel",
              "policies": sorted({r["policy"] for r in rows}), "overrides": overrides, "encoder": encoder,
              "park_hold_m": args.park_hold, "ensemble_newest": list(newest),
              "points": rows,
              "wall_s": time.time() - t0, "units": log.entries,
              "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": machine_info(),
              "versions": dependency_versions()}
    (args.out / "learning_curves.json").write_text(json.dumps(result, indent=1))
    plot(rows, args.out / "learning_curves.png", overrides | {f"encoder.{k}": v for k, v in encoder.items()}
         | ({"rollouts' ensemble_newest": ",".join(newest)} if newest else {}))
    print("| task | policy | variant | base error | steps | success | val L1 | failed at (step: rollouts) | "
          "first park: median abs forward / left cm, yaw deg (within 2 cm, 2 deg) | first missed close: median "
          "forward / left / up cm from the object (rollouts) | last release off its point: median forward / left / "
          "up cm (rollouts) | train min |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["task"], r["policy"], r["variant"], r["base_error"], r["steps"])):
        lo, hi = r["success_ci95"]
        fails = ", ".join(f"{k}: {v}" for k, v in r["failed_at"].items() if v) or "-"
        val = "-" if r["val_l1_final"] is None else f"{r['val_l1_final']:.4f}"
        fp = r["first_park"]
        med = fp.get("median_abs_forward_left_cm_yaw_deg")
        kept = fp.get("start_yaw_kept")
        park = "-" if not med else (f"{med[0]:.1f} / {med[1]:.1f}, {med[2]:.1f} ({fp['within_2cm_2deg']}/"
                                    f"{len(fp['rollouts'])}; parked {fp['parked']})"
                                    + ("" if kept is None else f"; start yaw kept {kept:.2f}"))
        mc = r["missed_close"]
        miss = "-" if not mc.get("missed") else \
            "{:.1f} / {:.1f} / {:.1f} ({})".format(*mc["median_offset_cm"], mc["missed"])
        mr = r.get("missed_release", {})
        rel = "-" if not mr.get("missed") else \
            "{:.1f} / {:.1f} / {:.1f} ({})".format(*mr["median_offset_cm"], mr["missed"])
        print(f"| {r['task']} | {r['policy']} | {r['variant']} | {r['base_error']} | {r['steps']} | "
              f"{r['successes']}/{r['n']} [{100 * lo:.0f}-{100 * hi:.0f}%] | {val} | {fails} | {park} | {miss} | "
              f"{rel} | {r['train_wall_s'] / 60:.1f} |")
    print(f"wrote {args.out / 'learning_curves.json'} and {args.out / 'learning_curves.png'} "
          f"in {(time.time() - t0) / 60:.1f} min", flush=True)


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
