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

from mavp.eval.stats import difference_interval

TASK = "disassemble_and_deliver"


@dataclass(frozen=True)
class Profile:
    episodes: int
    steps: int
    rollouts: int
    control_experiment: bool  # also run the comparison with the base error model switched off
    variants: tuple[str, ...] = ("velocity", "map-pose")
    overrides: tuple[tuple[str, object], ...] = ()


GATE_PROFILES = {
    "quick": Profile(episodes=20, steps=2400, rollouts=30, control_experiment=True),
    "tiny": Profile(episodes=2, steps=20, rollouts=2, control_experiment=False),
}
DEMO_PROFILES = {
    "demo": Profile(episodes=20, steps=2400, rollouts=16, control_experiment=False,
                    variants=("velocity", "map-pose-aug"),
                    overrides=(("pose_noise_sigma", (0.01, 0.01, 0.0087)),)),
    "tiny": Profile(episodes=2, steps=20, rollouts=2, control_experiment=False, variants=("velocity", "map-pose-aug"),
                    overrides=(("pose_noise_sigma", (0.01, 0.01, 0.0087)),)),
}


def _log(msg: str) -> None:
    print(f"[mavp {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _dataset(out: Path, name: str, episodes: int, params: dict) -> Path:
    from mavp.data import Dataset, DatasetError
    from mavp.localisation.relabel import relabel_ground_truth
    from mavp.sim.record import record_dataset

    raw, gt = out / name, out / f"{name}_gt"
    try:
        have = len(Dataset(raw).episode_indices) if (raw / "meta" / "info.json").exists() else 0
    except DatasetError:
        have = 0
    if have < episodes:
        _log(f"recording {episodes} demonstrations of {TASK} into {raw}")
        record_dataset(TASK, episodes, raw, seed=0, params=params, resume=raw.exists())
    if not (gt / "meta" / "info.json").exists():
        _log(f"relabelling {raw} with the simulator's true base pose")
        if gt.exists():
            import shutil

            shutil.rmtree(gt)
        relabel_ground_truth(raw, gt)
    return gt


def _train(job) -> float:
    data, run, variant, profile, threads = job
    from mavp.policy.train import train_policy

    t0 = time.time()
    stamp = run / "train_time.json"
    if not stamp.exists():
        _log(f"training ACT ({variant}, {profile.steps} steps, {threads} thread(s)) into {run}")
        overrides = dict(profile.overrides) | {"num_threads": threads, "progress": False}
        train_policy(data, run, policy="act", variant=variant, preset="cpu", steps=profile.steps, overrides=overrides)
        stamp.write_text(json.dumps({"wall_s": time.time() - t0, "threads": threads}))
        _log(f"trained {run.name} in {(time.time() - t0) / 60:.1f} min")
    return float(json.loads(stamp.read_text())["wall_s"])


def _train_all(data: Path, out: Path, name: str, profile: Profile) -> dict[str, float]:
    """Train every variant; two at a time with one torch thread each (2-core machines:
    two single-threaded trainings beat one two-threaded one, and never oversubscribe)."""
    import multiprocessing as mp

    jobs = [(data, out / f"run_{name}_{v}", v, profile, 1) for v in profile.variants]
    if len(jobs) == 1:
        return {profile.variants[0]: _train(jobs[0])}
    with mp.get_context("spawn").Pool(min(2, len(jobs))) as pool:
        walls = pool.map(_train, jobs)
    return dict(zip(profile.variants, walls, strict=True))


def _eval(run: Path, rollouts: int, out: Path) -> dict:
    from mavp.eval.rollout import EvalConfig, evaluate

    done = out / "eval.json"
    if done.exists():
        res = json.loads(done.read_text())
        if res.get("rollouts") == rollouts:
            return res
    _log(f"evaluating {run.name}: {rollouts} rollouts from seeds 1000+")
    return evaluate(EvalConfig(run=str(run), task=TASK, rollouts=rollouts, temporal_ensemble=True), out_dir=out)


def compare(out: Path, name: str, params: dict, profile: Profile) -> dict:
    """Record, relabel, train each variant, evaluate; returns the comparison."""
    data = _dataset(out, name, profile.episodes, params)
    walls = _train_all(data, out, name, profile)
    rows = {}
    for variant in profile.variants:
        res = _eval(out / f"run_{name}_{variant}", profile.rollouts, out / f"eval_{name}_{variant}")
        res["train_wall_s"] = walls[variant]
        rows[variant] = res
    a, b = profile.variants[1], profile.variants[0]
    ra, rb = rows[a], rows[b]
    diff = ra["success_rate"] - rb["success_rate"]
    lo, hi = difference_interval(ra["successes"], ra["rollouts"], rb["successes"], rb["rollouts"])
    return {"setting": name, "rows": rows, "difference": {"of": f"{a} - {b}", "value": diff, "ci95": [lo, hi],
                                                           "method": "newcombe", "excludes_zero": lo > 0 or hi < 0}}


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
    lines += ["", f"![base trajectories]({plot.name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _run(out: Path, schema: str, profile: str, settings: list[tuple[str, dict]], prof: Profile, title: str,
         note: str) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    comparisons = [compare(out, name, params, prof) for name, params in settings]
    plot = _plot(out, comparisons)
    report = _report(out, title, comparisons, plot, note)
    result = {"schema": schema, "profile": profile, "comparisons": comparisons, "report": str(report),
              "wall_s": time.time() - t0}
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
            "from held-out seeds 1000+.")
    return _run(Path(out), "mavp.bench/gate/1", profile, settings, prof,
                "mavp early gate: velocity vs map-pose on ground-truth poses", note)


def run_demo(out: str | Path, profile: str = "demo") -> dict:
    """The README's main job: velocity vs map-pose-aug on one task."""
    from mavp.sim.params import load_sim_params

    prof = DEMO_PROFILES[profile]
    note = (f"`mavp demo` on {TASK}: {prof.episodes} scripted demonstrations, ACT (cpu preset, {prof.steps} steps), "
            f"{prof.rollouts} rollouts per variant. The map-frame pose is the simulator's true base pose until map "
            "localisation lands; map-pose-aug adds Gaussian pose-input noise (1 cm, 0.5 deg) in training.")
    return _run(Path(out), "mavp.demo/1", profile, [("demo", load_sim_params())], prof,
                "mavp demo: unanchored velocity vs map-frame pose targets", note)
