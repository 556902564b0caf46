"""The early gate (``mavp bench gate``) and ``mavp demo``: the paper's central effect, end to end on one task.

record demos -> relabel (the simulator's true pose, or localisation in a map of the first demos)
-> train two variants -> closed-loop rollouts -> Markdown report with the success rates, their
Wilson intervals, the Newcombe interval of the difference and a base-trajectory plot. The work
is a graph of the bench's units (``mavp.eval.experiments.gate_units`` / ``demo_units``, with
``GATE_PROFILES`` / ``DEMO_PROFILES``) run by the bench's runner (``mavp.eval.units.run_local``)
into ``OUT/cache``, so a rerun skips finished units and an interrupted run keeps them. This
module writes what is the gate's and the demo's own: the comparisons (``OUT/results.json``), the
report and the plot, and links named by setting into the cache (``OUT/demo``, ``OUT/demo_map``,
``OUT/demo_maplabels``, ``OUT/run_demo_<variant>``, ``OUT/eval_demo_<variant>``, ...).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from mavp.eval.experiments import (
    DEMO_PROFILES,
    DEMO_VARIANTS,
    GATE_PROFILES,
    GATE_TASK,
    GATE_VARIANTS,
    BenchProfile,
    demo_units,
    gate_units,
)
from mavp.eval.rollout import HELD_OUT_SEED
from mavp.eval.stats import difference_interval
from mavp.eval.units import Cache, Unit, closure, run_local
from mavp.provenance import dependency_versions, machine_info


def _log(msg: str) -> None:
    print(f"[mavp {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _link(out: Path, name: str, target: Path) -> Path:
    """``OUT/name``, a relative link to ``target`` (a unit's output in ``OUT/cache``), made or
    moved to it; returns the link. A real file or folder of that name (an earlier mavp's output,
    from before the unit cache) is left alone, and ``target`` returned."""
    link = out / name
    if link.exists() and not link.is_symlink():
        _log(f"{link} is an earlier mavp version's (not a link into {out / 'cache'}): left alone; this run's is "
             f"{target}")
        return target
    tmp = out / f".{name}.link"
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    tmp.symlink_to(os.path.relpath(target, out))
    tmp.replace(link)
    return link


def compare(out: Path, cache: Cache, name: str, evals: dict[str, Unit]) -> dict:
    """One setting's comparison from its finished eval units ({variant: unit}, the first the
    baseline): every variant's ``eval.json`` with its training wall time, the difference of
    the last minus the first with its Newcombe interval, and the map's summary where the labels
    come from one; links the setting's units under their names in ``out``."""
    variants = list(evals)
    labels = evals[variants[0]].deps[0].deps[0]  # every variant trains on this relabel
    record = labels.deps[0]
    on_map = labels.config["source"] == "map"
    _link(out, name, cache.path(record))
    labelled = _link(out, f"{name}_maplabels" if on_map else f"{name}_gt", cache.path(labels))
    rows = {}
    for variant, ev in evals.items():
        train = ev.deps[0]
        _link(out, f"run_{name}_{variant}", cache.path(train) / "run")
        _link(out, f"eval_{name}_{variant}", cache.path(ev))
        res = json.loads((cache.path(ev) / "eval.json").read_text())
        res["train_wall_s"] = float(json.loads((cache.path(train) / "train_time.json").read_text())["wall_s"])
        rows[variant] = res
    a, b = variants[-1], variants[0]
    ra, rb = rows[a], rows[b]
    diff = ra["success_rate"] - rb["success_rate"]
    lo, hi = difference_interval(ra["successes"], ra["rollouts"], rb["successes"], rb["rollouts"])
    result = {"setting": name, "rows": rows, "difference": {"of": f"{a} - {b}", "value": diff, "ci95": [lo, hi],
                                                            "method": "newcombe", "excludes_zero": lo > 0 or hi < 0}}
    if on_map:
        map_dir = _link(out, f"{name}_map", cache.path(labels.deps[1]) / "map")
        result["map"] = _map_summary(map_dir, Path(labelled))
    return result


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


def _plot(out: Path, cache: Cache, graph: dict[str, dict[str, Unit]]) -> Path:
    from mavp.eval.rollout import plot_trajectories

    groups = {}
    for name, evals in graph.items():
        for variant, ev in evals.items():
            rec = json.loads((cache.path(ev) / "rollouts.json").read_text())["rollouts"]
            groups[f"{variant} ({name})"] = rec
    path = out / "base_trajectories.png"
    plot_trajectories(groups, path, GATE_TASK)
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
    """Whether ``out`` holds a gate's or demo's output: its results, its unit cache or a
    setting's links (a bench's folder, which has a unit cache too, is not one)."""
    from mavp.io_safety import json_field

    if json_field(out / "manifest.json", "schema") == "mavp.bench/manifest/1":
        return False
    prefixes = tuple(names) + ("run_", "eval_")
    return ((out / "results.json").is_file() or (out / "cache").is_dir()
            or any(p.name.startswith(prefixes) for p in out.iterdir()))


def _run(out: Path, schema: str, profile: str, graph: dict[str, dict[str, Unit]], title: str, note: str) -> dict:
    from mavp.io_safety import claim_output_dir

    names = list(graph)
    claim_output_dir(out, lambda p: _owns(p, names), f"{schema} output (results.json, cache/, or {', '.join(names)}, "
                                                     "run_*, eval_*)")
    out.mkdir(parents=True, exist_ok=True)
    cache = Cache(out / "cache")
    t0 = time.time()
    wanted = [u for evals in graph.values() for u in evals.values()]
    todo = closure(wanted)
    have = sum(cache.done(u) for u in todo)
    _log(note)
    _log(f"{len(todo) - have} of {len(todo)} units to make into {cache.root}"
         + (f" ({have} finished there already)" if have else ""))
    log = run_local(wanted, cache)
    comparisons = [compare(out, cache, name, evals) for name, evals in graph.items()]
    for c in comparisons:
        if "map" in c and not c["map"]["complete"]:
            _log(f"WARNING: the map {c['map']['path']} is INCOMPLETE; relabelling, training and the rollouts went on "
                 "with it, and the report says so")
    plot = _plot(out, cache, graph)
    report = _report(out, title, comparisons, plot, note)
    result = {"schema": schema, "profile": profile, "comparisons": comparisons, "report": str(report),
              "wall_s": time.time() - t0, "machine": machine_info(), "versions": dependency_versions(),
              "units": log.entries}
    (out / "results.json").write_text(json.dumps(result, indent=2))
    _log(f"report: {report}")
    return result


def _profile(profiles: dict[str, BenchProfile], name: str, what: str) -> BenchProfile:
    if name not in profiles:
        raise ValueError(f"unknown {what} profile {name!r}; one of {list(profiles)}")
    return profiles[name]


def run_gate(out: str | Path, profile: str = "quick") -> dict:
    """velocity vs map-pose on ground-truth poses; with the quick profile also with the base
    error model switched off (the control experiment)."""
    p = _profile(GATE_PROFILES, profile, "gate")
    note = ("Early gate (issue 3). Map-frame pose = the simulator's TRUE base pose (no map localisation yet). "
            f"{p.episodes} demos, ACT cpu preset, {p.steps} steps, {p.rollouts} rollouts per variant "
            f"from held-out seeds {HELD_OUT_SEED}+.")
    return _run(Path(out), "mavp.bench/gate/1", profile, gate_units(p),
                f"mavp early gate: {GATE_VARIANTS[0]} vs {GATE_VARIANTS[1]} on ground-truth poses", note)


def run_demo(out: str | Path, profile: str = "demo") -> dict:
    """The README's main job: velocity vs map-pose-aug on one task."""
    p = _profile(DEMO_PROFILES, profile, "demo")
    graph = demo_units(p)
    if p.map_frame == "map":
        every = graph["demo"][DEMO_VARIANTS[0]].deps[0].deps[0].config["every_n_frames"]
        pose = (f"The map-frame pose comes from a shared map of the first {p.map_episodes} demos: the demos are "
                f"relabelled by localising one frame in {every} in it (aligned odometry between), and "
                "map-pose-aug localises the head stereo pair in it at run time, fused with the head stereo VO.")
    else:
        pose = "The map-frame pose is the simulator's true base pose (no map)."
    cap = f" (each ends at {p.max_duration_s:g} s unless it succeeds first)" if p.max_duration_s else ""
    note = (f"`mavp demo` on {GATE_TASK}: {p.episodes} scripted demonstrations, ACT (cpu preset, {p.steps} steps), "
            f"{p.rollouts} rollouts per variant{cap}. {pose} map-pose-aug adds Gaussian pose-input noise "
            "(1 cm, 0.5 deg) in training.")
    return _run(Path(out), "mavp.demo/1", profile, graph, "mavp demo: unanchored velocity vs map-frame pose targets",
                note)
