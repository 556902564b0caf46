"""The early gate and ``mavp demo``: the paper's central effect, end to end on one task.

record demos -> relabel (map pose = simulator ground truth until map localisation lands) ->
train ``velocity`` and a map-pose variant -> closed-loop rollouts -> Markdown report with the
success rates, their Wilson intervals, the Newcombe interval of the difference and a
base-trajectory plot. Every stage writes to disk and is skipped when its output is already
complete, so an interrupted run resumes.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from mavp.eval.experiments import FIXED_POSE_NOISE_SIGMA
from mavp.eval.rollout import HELD_OUT_SEED
from mavp.eval.stats import difference_interval
from mavp.parallel import default_workers
from mavp.provenance import dependency_versions, machine_info

TASK = "disassemble_and_deliver"


@dataclass(frozen=True)
class Profile:
    episodes: int
    steps: int
    rollouts: int
    control_experiment: bool  # also run the comparison with the base error model switched off
    variants: tuple[str, ...] = ("velocity", "map-pose")
    overrides: tuple[tuple[str, object], ...] = ()
    # "ground-truth": the simulator's base pose is the map-frame pose; "map": a map built from the
    # first ``map_episodes`` demos, the demos relabelled by localising in it (one frame in
    # ``relabel_every``), and map-frame variants localising in it at run time
    map_frame: str = "ground-truth"
    map_episodes: int = 8
    relabel_every: int = 5
    max_duration_s: float | None = None  # cap on each rollout (None: the task's own limit)


GATE_PROFILES = {
    "quick": Profile(episodes=20, steps=2400, rollouts=30, control_experiment=True),
    "tiny": Profile(episodes=2, steps=20, rollouts=2, control_experiment=False),
}
# Sized for 2-core machines without bf16 in hardware (fp32 training): 1500 steps (map-pose-aug
# has nearly converged by then), 12 rollouts per variant, and rollouts end at 35 s where the
# task allows 45 (the demo's successes end well before; a failed rollout would otherwise run
# the full 45). The figures: docs/results/results.md, "Early gate, `mavp demo` and the components".
_DEMO = dict(episodes=20, steps=1500, rollouts=12, control_experiment=False, variants=("velocity", "map-pose-aug"),
             overrides=(("pose_noise_sigma", FIXED_POSE_NOISE_SIGMA),), max_duration_s=35.0)
DEMO_PROFILES = {
    "demo": Profile(**_DEMO, map_frame="map"),
    "tiny": Profile(episodes=2, steps=20, rollouts=2, control_experiment=False, variants=("velocity", "map-pose-aug"),
                    overrides=(("pose_noise_sigma", FIXED_POSE_NOISE_SIGMA),), map_frame="map", map_episodes=2,
                    max_duration_s=3.0),
    # the demo as it was before the map: the simulator's true pose as the map-frame pose
    "demo-true-pose": Profile(**_DEMO),
}


def _log(msg: str) -> None:
    print(f"[mavp {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _record(out: Path, name: str, episodes: int, params: dict) -> Path:
    """The scripted demos (resumes a partial recording)."""
    from mavp.data import Dataset, DatasetError
    from mavp.sim.record import record_dataset

    raw = out / name
    try:
        have = len(Dataset(raw).episode_indices) if (raw / "meta" / "info.json").exists() else 0
    except DatasetError:
        have = 0
    if have < episodes:
        _log(f"recording {episodes} demonstrations of {TASK} into {raw}")
        record_dataset(TASK, episodes, raw, seed=0, params=params, resume=raw.exists())
    return raw


def _labelled(out: Path, name: str, raw: Path, profile: Profile) -> Path:
    """The demos with their map-frame base pose: from the shared map (``map_frame="map"``) or
    the simulator's truth."""
    from mavp.localisation.relabel import relabel_ground_truth

    if profile.map_frame == "map":
        return _map_dataset(out, name, raw, profile)
    gt = out / f"{name}_gt"
    if not (gt / "meta" / "info.json").exists():
        _log(f"relabelling {raw} with the simulator's true base pose")
        if gt.exists():
            import shutil

            shutil.rmtree(gt)
        relabel_ground_truth(raw, gt)
    return gt


def _map_dataset(out: Path, name: str, raw: Path, profile: Profile) -> Path:
    """Build the shared map of the first demos and relabel every demo by localising in it."""
    import shutil

    from mavp.localisation.relabel import RelabelConfig, relabel_with_map
    from mavp.mapping import build_map, load_map
    from mavp.mapping.config import MapConfig

    map_dir, labelled = out / f"{name}_map", out / f"{name}_maplabels"
    if not (map_dir / "meta.json").exists():
        _log(f"building the shared map of demos 0-{profile.map_episodes - 1} into {map_dir}")
        t0 = time.time()
        if map_dir.exists():
            shutil.rmtree(map_dir)
        build_map(raw, map_dir, config=MapConfig(episodes=tuple(range(profile.map_episodes))))
        _log(f"map built in {(time.time() - t0) / 60:.1f} min")
    q = load_map(map_dir).quality
    _log(f"map: {q['registered_images']}/{q['selected_images']} images registered, {q['points']} points, "
         f"{'complete' if q['complete'] else 'INCOMPLETE'}")
    if not q["complete"]:
        _log("WARNING: the map is INCOMPLETE; relabelling, training and the rollouts go on with it, and the "
             "report says so")
    if not (labelled / "meta" / "info.json").exists():
        _log(f"relabelling {raw} by localising one frame in {profile.relabel_every} in the map")
        t0 = time.time()
        if labelled.exists():
            shutil.rmtree(labelled)
        relabel_with_map(raw, map_dir, labelled, config=RelabelConfig(every_n_frames=profile.relabel_every),
                         workers=default_workers())
        _log(f"relabelled in {(time.time() - t0) / 60:.1f} min")
    return labelled


def _train(job) -> float:
    data, run, variant, profile, threads = job
    from mavp.policy.train import train_policy

    t0 = time.time()
    stamp = run / "train_time.json"
    cfg = run / "config.json"
    if cfg.exists():  # an earlier run in this folder: it must have trained on these labels, this long
        earlier = json.loads(cfg.read_text())
        was = earlier.get("dataset")
        if was and Path(was).resolve() != Path(data).resolve():
            raise ValueError(f"{run} was trained on {was}, not {data} (an earlier run with another profile?); "
                             "choose another --out or remove that folder")
        steps = ((earlier.get("hyper") or {}).get("train") or {}).get("steps")
        if stamp.exists() and steps is not None and steps != profile.steps:
            raise ValueError(f"{run} was trained for {steps} steps, this profile trains {profile.steps} (a run of "
                             "an earlier mavp version?); choose another --out or remove that folder")
    if not stamp.exists():
        _log(f"training ACT ({variant}, {profile.steps} steps, {threads} thread(s)) into {run}")
        overrides = dict(profile.overrides) | {"num_threads": threads, "progress": False}
        train_policy(data, run, policy="act", variant=variant, preset="cpu", steps=profile.steps, overrides=overrides)
        stamp.write_text(json.dumps({"wall_s": time.time() - t0, "threads": threads}))
        _log(f"trained {run.name} in {(time.time() - t0) / 60:.1f} min")
    return float(json.loads(stamp.read_text())["wall_s"])


def _eval(run: Path, rollouts: int, out: Path, pose_source: str = "ground-truth",
          max_duration_s: float | None = None) -> dict:
    """On the map the head stereo pair localises in it, with the head stereo VO between fixes."""
    from mavp.eval.rollout import EvalConfig, evaluate

    odometry = "vo" if pose_source == "map" else "wheel"
    done = out / "eval.json"
    if done.exists():
        res = json.loads(done.read_text())
        done_odometry = res.get("odometry", "wheel")
        if done_odometry == "sim":  # an eval.json from before "wheel" was the base odometry's one spelling
            done_odometry = "wheel"
        if res.get("rollouts") == rollouts and done_odometry == odometry:
            return res
    where = " localising in the map (head stereo VO between fixes)" if pose_source == "map" else ""
    _log(f"evaluating {run.name}: {rollouts} rollouts from seeds {HELD_OUT_SEED}+{where}")
    return evaluate(EvalConfig(run=str(run), task=TASK, rollouts=rollouts, temporal_ensemble=True,
                               pose_source=pose_source, odometry=odometry, max_duration_s=max_duration_s),
                    out_dir=out)


def _train_all(data: Path, out: Path, name: str, profile: Profile) -> dict[str, float]:
    """Train every variant; two at a time with one torch thread each (2-core machines: two
    single-threaded trainings beat one two-threaded one, and never oversubscribe).

    Not done: training ``velocity``, which reads no map pose, on the recorded demos while the
    map is built and the demos relabelled. Both of those stages keep two cores busy, so they
    slow down beside a training, and the map-pose training then runs on its own with one core
    idle: the demo takes longer, not shorter (docs/results/results.md, "Early gate, `mavp demo` and the
    components")."""
    from mavp.parallel import worker_pool

    jobs = [(data, out / f"run_{name}_{v}", v, profile, 1) for v in profile.variants]
    if len(jobs) == 1:
        return {profile.variants[0]: _train(jobs[0])}
    with worker_pool(min(2, len(jobs))) as pool:
        walls = pool.map(_train, jobs)
    return dict(zip(profile.variants, walls, strict=True))


def compare(out: Path, name: str, params: dict, profile: Profile) -> dict:
    """Record, relabel, train each variant, evaluate; returns the comparison."""
    from mavp.policy.variants import get_variant

    data = _labelled(out, name, _record(out, name, profile.episodes, params), profile)
    walls = _train_all(data, out, name, profile)
    rows = {}
    for variant in profile.variants:
        on_map = profile.map_frame == "map" and get_variant(variant).pose_frame == "map"
        res = _eval(out / f"run_{name}_{variant}", profile.rollouts, out / f"eval_{name}_{variant}",
                    "map" if on_map else "ground-truth", profile.max_duration_s)
        res["train_wall_s"] = walls[variant]
        rows[variant] = res
    a, b = profile.variants[1], profile.variants[0]
    ra, rb = rows[a], rows[b]
    diff = ra["success_rate"] - rb["success_rate"]
    lo, hi = difference_interval(ra["successes"], ra["rollouts"], rb["successes"], rb["rollouts"])
    out_ = {"setting": name, "rows": rows, "difference": {"of": f"{a} - {b}", "value": diff, "ci95": [lo, hi],
                                                          "method": "newcombe", "excludes_zero": lo > 0 or hi < 0}}
    if profile.map_frame == "map":
        out_["map"] = _map_summary(out / f"{name}_map", data)
    return out_


def _map_summary(map_dir: Path, labelled: Path) -> dict:
    from mavp.mapping import load_map

    m = load_map(map_dir)
    q = m.quality
    rep = json.loads((labelled / "meta" / "mavp" / "relabel_report.json").read_text())
    tried = sum(e["localisations_tried"] for e in rep["episodes"])
    accepted = sum(e["localisations_accepted"] for e in rep["episodes"])
    return {"path": str(map_dir), "complete": bool(q["complete"]), "registered_images": q["registered_images"],
            "selected_images": q["selected_images"], "points": q["points"],
            "build_s": (m.meta.get("timings_s") or {}).get("total"),
            "relabel": {"episodes": len(rep["episodes"]), "localisations_tried": tried,
                        "localisations_accepted": accepted}}


def _plot(out: Path, comparisons: list[dict]) -> Path:
    from mavp.eval.rollout import plot_trajectories

    groups = {}
    for c in comparisons:
        for variant in c["rows"]:
            rec = json.loads((Path(out) / f"eval_{c['setting']}_{variant}" / "rollouts.json").read_text())["rollouts"]
            groups[f"{variant} ({c['setting']})"] = rec
    path = out / "base_trajectories.png"
    plot_trajectories(groups, path, TASK)
    return path


def _report(out: Path, title: str, comparisons: list[dict], plot: Path, note: str) -> Path:
    lines = [f"# {title}", "", note, "",
             "| setting | variant | success | 95% CI (Wilson) | per step | train time | tracking RMSE |",
             "|---|---|---|---|---|---|---|"]
    for c in comparisons:
        for variant, r in c["rows"].items():
            lo, hi = r["success_ci95"]
            steps = ", ".join(f"{k} {100 * v:.0f}%" for k, v in r["per_step_success"].items())
            rmse = ("-" if r["position_rmse_cm"] is None
                    else f"{r['position_rmse_cm']:.1f} cm / {r['yaw_rmse_deg']:.1f} deg")
            rate = f"{r['successes']}/{r['rollouts']} ({100 * r['success_rate']:.0f}%)"
            lines.append(f"| {c['setting']} | {variant} | {rate} | "
                         f"{100 * lo:.0f}-{100 * hi:.0f}% | {steps} | {r['train_wall_s'] / 60:.1f} min | {rmse} |")
    lines.append("")
    for c in comparisons:
        d = c["difference"]
        lines.append(f"- **{c['setting']}**: difference {d['of']} = {100 * d['value']:+.0f} points, "
                     f"95% CI [{100 * d['ci95'][0]:+.0f}, {100 * d['ci95'][1]:+.0f}] (Newcombe); "
                     f"{'excludes' if d['excludes_zero'] else 'includes'} zero")
    for c in comparisons:
        if "map" in c:
            m, r = c["map"], c["map"]["relabel"]
            lines.append(f"- **map** ({c['setting']}): {m['registered_images']}/{m['selected_images']} reference "
                         f"images registered, {m['points']} points, {'complete' if m['complete'] else 'INCOMPLETE'}; "
                         f"relabelling {r['episodes']} demos: {r['localisations_accepted']}/"
                         f"{r['localisations_tried']} localisations accepted")
    lines += ["", f"![base trajectories]({plot.name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _owns(out: Path, names: list[str]) -> bool:
    """Whether ``out`` holds a gate's or demo's output: its results, or a setting's folders."""
    prefixes = tuple(names) + ("run_", "eval_")
    return (out / "results.json").is_file() or any(p.name.startswith(prefixes) for p in out.iterdir())


def _run(out: Path, schema: str, profile: str, settings: list[tuple[str, dict]], prof: Profile, title: str,
         note: str) -> dict:
    from mavp.io_safety import claim_output_dir

    names = [name for name, _ in settings]
    claim_output_dir(out, lambda p: _owns(p, names), f"{schema} output (results.json, or {', '.join(names)}, run_*, "
                                                     "eval_* folders)")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    comparisons = [compare(out, name, params, prof) for name, params in settings]
    plot = _plot(out, comparisons)
    report = _report(out, title, comparisons, plot, note)
    result = {"schema": schema, "profile": profile, "comparisons": comparisons, "report": str(report),
              "wall_s": time.time() - t0, "machine": machine_info(), "versions": dependency_versions()}
    (out / "results.json").write_text(json.dumps(result, indent=2))
    return result


def run_gate(out: str | Path, profile: str = "quick") -> dict:
    """velocity vs map-pose on ground-truth poses; with the quick profile also with the base
    error model switched off (the control experiment)."""
    from mavp.sim.params import load_sim_params, without_base_error

    prof = GATE_PROFILES[profile]
    params = load_sim_params()
    settings = [("base_error", params)]
    if prof.control_experiment:
        settings.append(("no_base_error", without_base_error(params)))
    note = ("Early gate (issue 3). Map-frame pose = the simulator's TRUE base pose (no map localisation yet). "
            f"{prof.episodes} demos, ACT cpu preset, {prof.steps} steps, {prof.rollouts} rollouts per variant "
            f"from held-out seeds {HELD_OUT_SEED}+.")
    return _run(Path(out), "mavp.bench/gate/1", profile, settings, prof,
                "mavp early gate: velocity vs map-pose on ground-truth poses", note)


def run_demo(out: str | Path, profile: str = "demo") -> dict:
    """The README's main job: velocity vs map-pose-aug on one task."""
    from mavp.sim.params import load_sim_params

    prof = DEMO_PROFILES[profile]
    if prof.map_frame == "map":
        pose = (f"The map-frame pose comes from a shared map of the first {prof.map_episodes} demos: the demos are "
                f"relabelled by localising one frame in {prof.relabel_every} in it (aligned odometry between), and "
                "map-pose-aug localises the head stereo pair in it at run time, fused with the head stereo VO.")
    else:
        pose = "The map-frame pose is the simulator's true base pose (no map)."
    cap = f" (each ends at {prof.max_duration_s:g} s unless it succeeds first)" if prof.max_duration_s else ""
    note = (f"`mavp demo` on {TASK}: {prof.episodes} scripted demonstrations, ACT (cpu preset, {prof.steps} steps), "
            f"{prof.rollouts} rollouts per variant{cap}. {pose} map-pose-aug adds Gaussian pose-input noise "
            "(1 cm, 0.5 deg) in training.")
    return _run(Path(out), "mavp.demo/1", profile, [("demo", load_sim_params())], prof,
                "mavp demo: unanchored velocity vs map-frame pose targets", note)
