"""The tables of the experiments Q1-Q8 and the bench report, in the paper's layout, our numbers
beside the paper's (``PAPER``).

``TABLES[q](cache, profile, folder)`` reads the complete units of experiment ``q``
(``mavp.eval.experiments.units_for``) from the cache and returns its cells (every cell has
``n``, ``successes``, ``success_rate``, ``success_ci95`` and ``paper_value``), its Markdown lines
and any extra fields of its results.json, writing its figures into ``folder``
(``mavp.eval.plots``). ``write_report`` gathers every experiment's table of a bench folder.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from mavp.eval.experiments import (
    EXPERIMENTS,
    NOISE_LEVELS,
    Q1_COMPARISONS,
    Q5_TASK,
    VARIANT_ROWS,
    BenchProfile,
    control_unit,
    eval_unit,
    experiment_tasks,
    map_demos,
    map_eval_unit,
    map_unit,
    q8_eval_unit,
    relabel_unit,
    sigma_multiples,
    sigma_noise_unit,
    train_unit,
    wrong_scene_task,
)
from mavp.eval.plots import plot_feedback_ablation, plot_policy_families, plot_session_drift
from mavp.eval.rollout import HELD_OUT_SEED
from mavp.eval.units import Cache, Unit

# The paper's reported numbers (success %, Tables II-VI), for the "paper" column only.
PAPER = {
    "q1": {"disassemble_and_deliver": {"velocity": 38, "odometry-pose": 16, "map-pose-no-input": 74,
                                       "velocity-with-pose": 60, "map-pose": 84, "map-pose-aug": 90},
           "lidded_box_packing": {"velocity": 44, "odometry-pose": 16, "map-pose-no-input": 58,
                                  "velocity-with-pose": 64, "map-pose": 76, "map-pose-aug": 88}},
    "q4": {"disassemble_and_deliver": {"map-pose": [84, 76, 68, 64], "map-pose-aug": [90, 88, 78, 68]},
           "lidded_box_packing": {"map-pose": [76, 72, 68, 62], "map-pose-aug": [88, 90, 86, 76]}},
    "q6": {"full": ("6/6", "911/912", "911/912", 1.00), "no-arm-mask": ("3/6", "908/912", "600/912", 1.58),
           "temporal-only": ("0/6", "892/912", "0/912", 0.31), "no-temporal": ("5/6", "891/912", "780/912", 0.94),
           "nn-matching": ("4/6", "878/912", "708/912", 0.55)},
    "q7": {"disassemble_and_deliver": {"act": (38, 90), "dp": (42, 86), "fm": (32, 88)},
           "drawer_packing": {"act": (20, 64), "dp": (44, 62), "fm": (38, 66)},
           "conveyor_picking": {"act": (42, 66), "dp": (38, 74), "fm": (36, 76)},
           "lidded_box_packing": {"act": (44, 88), "dp": (52, 56), "fm": (50, 60)},
           "bag_packing": {"act": (18, 66), "dp": (28, 68), "fm": (32, 70)},
           "dual_drawer_return": {"act": (22, 68), "dp": (30, 70), "fm": (36, 74)}},
    "q8": {"disassemble_and_deliver": (64, 90), "lidded_box_packing": (52, 88)},
}


# ------------------------------------------------------------------------------ tables
def _cell(res: dict, paper_value) -> dict:
    return {"n": res["rollouts"], "successes": res["successes"], "success_rate": res["success_rate"],
            "success_ci95": res["success_ci95"], "paper_value": paper_value,
            "position_rmse_cm": res.get("position_rmse_cm"), "yaw_rmse_deg": res.get("yaw_rmse_deg")}


def _fmt(c: dict) -> str:
    lo, hi = c["success_ci95"]
    return f"{100 * c['success_rate']:.0f}% [{100 * lo:.0f}-{100 * hi:.0f}] ({c['successes']}/{c['n']})"


def _paper(v) -> str:
    return "-" if v is None else f"{v}%"


def _eval_result(cache: Cache, u: Unit) -> dict:
    return json.loads((cache.path(u) / "eval.json").read_text())


_ODOMETRY = {"vo": "the head stereo VO", "wheel": "the base (wheel) odometry"}


def _pose_source(p: BenchProfile, tasks: tuple[str, ...]) -> str:
    """How the map-frame pose of ``tasks``' cells was obtained, with the demos each map holds."""
    if p.map_frame == "ground-truth":
        return "the simulator TRUE base pose (labels and run time)"
    counts = {t: map_demos(p, t) for t in tasks}
    first = (str(next(iter(counts.values()))) if len(set(counts.values())) <= 1
             else ", ".join(f"{n} ({t})" for t, n in counts.items()))
    return (f"map localisation (labels: the demos localised in a map of the first {first}; "
            f"run time: the head stereo pair localised in that map, {_ODOMETRY[p.odometry]} between fixes)")


def _steps_text(p: BenchProfile) -> str:
    """', 1500 training steps (DP 3000, FM 3000)': the profile's training steps, '' for the preset's."""
    if p.steps is None and not p.family_steps:
        return ""
    own = ", ".join(f"{f.upper()} {n}" for f, n in p.family_steps.items() if n != p.steps)
    base = "the preset's" if p.steps is None else str(p.steps)
    return f", {base} training steps" + (f" ({own})" if own else "")


def _ensemble_text(p: BenchProfile) -> str:
    """'ACT and FM temporally ensembled, DP on its open-loop chunks': how the rollouts query each family."""
    on = [f.upper() for f in p.families if f in p.temporal_ensemble]
    off = [f.upper() for f in p.families if f not in p.temporal_ensemble]
    text = " and ".join(on) + " temporally ensembled" if on else ""
    if off:
        its = "its" if len(off) == 1 else "their"
        text += (", " if text else "") + " and ".join(off) + f" on {its} open-loop chunks"
    return text


def _header(q: str, p: BenchProfile, what: str) -> list[str]:
    return [f"# {q}: {what}", "",
            f"Profile `{p.name}`: {p.episodes} demos per task, ACT/DP/FM `{p.preset}` preset"
            f"{_steps_text(p)}, {p.rollouts} rollouts per cell from "
            f"held-out seeds {HELD_OUT_SEED}+ ({_ensemble_text(p)}). "
            f"Cells: success rate [95% Wilson interval] (successes/rollouts). "
            f"Map-frame pose: {_pose_source(p, experiment_tasks(p, q.split('-')[0]))}.",
            ""]


def result_odometry(p: BenchProfile) -> str:
    """results.json's ``odometry``: Eq. 2-3's local odometry on the map, the base odometry (that
    the odometry-pose variant reads) on the true pose."""
    return p.odometry if p.map_frame == "map" else "wheel"


def pose_noise_record(cache: Cache, p: BenchProfile, tasks) -> dict:
    """results.json's ``pose_noise``: where map-pose-aug's Sigma came from, and its value
    (x m, y m, yaw rad) per task as the trained runs recorded it."""
    per_task = {}
    for t in tasks:
        run = cache.path(train_unit(p, t, "map-pose-aug")) / "run" / "config.json"
        noise = json.loads(run.read_text()).get("pose_noise") if run.is_file() else None
        per_task[t] = None if noise is None else [noise["sigma_x_m"], noise["sigma_y_m"], noise["sigma_yaw_rad"]]
    first = next((s for s in per_task.values() if s is not None), None)
    return {"source": "localisation" if p.map_frame == "map" else "fixed", "sigma": first, "per_task": per_task}


def _multiple_name(k: float) -> str:
    """'2 Sigma': a column of Q4's multiples of the localisation Sigma."""
    return f"{k:g} Sigma"


def _sigma_text(sigma) -> str:
    """'0.63 / 0.73 / 0.021': a Sigma (x m, y m, yaw rad) in cm, cm and deg ('-' unknown)."""
    if sigma is None:
        return "-"
    return f"{100 * sigma[0]:.2f} / {100 * sigma[1]:.2f} / {math.degrees(sigma[2]):.3f}"


def table_q1(cache: Cache, p: BenchProfile, out: Path) -> dict:
    cells: dict = {}
    tasks = experiment_tasks(p, "q1")
    lines = _header("q1-q3", p, "control variants (paper Table II)")
    lines += ["| variant | " + " | ".join(f"{t} (ours) | {t} (paper)" for t in tasks) + " |",
              "|---|" + "---|---|" * len(tasks)]
    for v, title in VARIANT_ROWS:
        row = [title]
        for t in tasks:
            c = _cell(_eval_result(cache, eval_unit(p, t, v)), PAPER["q1"].get(t, {}).get(v))
            cells.setdefault(t, {})[v] = c
            row += [_fmt(c), _paper(c["paper_value"])]
        lines.append("| " + " | ".join(row) + " |")
    control = {}
    if p.map_frame == "map":  # the same cell trained and run on the simulator's true pose
        row = ["map pose + aug., on the simulator's TRUE pose (control)"]
        for t in tasks:
            c = _cell(_eval_result(cache, control_unit(p, t)), None)
            control[t] = {"map-pose-aug": c}
            row += [_fmt(c), "-"]
        lines.append("| " + " | ".join(row) + " |")
    groups = {f"{v} ({t})": json.loads((cache.path(eval_unit(p, t, v)) / "rollouts.json").read_text())["rollouts"]
              for t in tasks[:1] for v in ("velocity", "map-pose-aug")}
    from mavp.eval.rollout import plot_trajectories

    plot_trajectories(groups, out / "base_trajectories.png", tasks[0])
    lines += ["", "![base trajectories (Fig. 6)](base_trajectories.png)", ""]
    comparisons = {t: _q1_comparisons(cells[t]) for t in tasks}
    lines += ["Differences in success, percentage points [95% Newcombe interval]:", "",
              "| question | comparison | " + " | ".join(tasks) + " |", "|---|---|" + "---|" * len(tasks)]
    for k, (q, a, b) in enumerate(Q1_COMPARISONS):
        row = [q, f"`{a}` - `{b}`"]
        for t in tasks:
            c = comparisons[t][k]
            row.append(f"{c['difference']:+.0f} [{c['ci95'][0]:+.0f}, {c['ci95'][1]:+.0f}]"
                       + (" (excludes 0)" if c["excludes_zero"] else ""))
        lines.append("| " + " | ".join(row) + " |")
    labels = {t: _label_variation(cache, p, t, out) for t in tasks}
    lv0 = labels[tasks[0]]
    lines += ["", "Training-label variation (Fig. 5): pairs of frames from different demos whose base stood within "
              f"{100 * lv0['radius_m']:g} cm / {lv0['yaw_deg']:g} deg of each other (by {lv0['reference']}), one "
              f"frame in {lv0['every_n_frames']}; median position gap of "
              "each pair in the demos' raw odometry, in odometry aligned to the map at each demo's first frame, "
              "and in the map coordinates from localising in a map of the first "
              f"{min(p.map_episodes, p.episodes)} demos; fraction of the pairs whose velocity labels differ by "
              f"more than {lv0['velocity_gap_m_s']:g} m/s, or whose stop/move labels (below "
              f"{lv0['stop_speed_m_s']:g} m/s: stopped) differ.", "",
              "| task | pairs | true gap cm | raw odometry cm | aligned odometry cm | map cm | velocity differs "
              "| stop/move differs |", "|---|---|---|---|---|---|---|---|"]
    for t, lv in labels.items():
        lines.append(f"| {t} | {lv['pairs']} | {_num(lv['median_gap_reference_cm'], 2)} | "
                     f"{_num(lv['median_gap_raw_odometry_cm'], 2)} | {_num(lv['median_gap_aligned_odometry_cm'], 2)} | "
                     f"{_num(lv['median_gap_map_cm'], 2)} | {_num(lv['velocity_label_differs_fraction'], 2)} | "
                     f"{_num(lv['stop_move_label_differs_fraction'], 2)} |")
    lines += [""] + [f"![label variation, {t} (Fig. 5)](label_variation/{t}/label_variation.png)" for t in tasks]
    lines.append("")
    extra = {"comparisons": comparisons, "label_variation": labels, "pose_noise": pose_noise_record(cache, p, tasks)}
    if control:
        extra["control_ground_truth"] = control
    return {"cells": cells, "lines": lines, "extra": extra}


def _q1_comparisons(cells: dict) -> list[dict]:
    """Each of ``Q1_COMPARISONS`` on one task's cells: the difference in success (points) with
    its 95% Newcombe interval."""
    from mavp.eval.stats import difference_interval

    out = []
    for q, a, b in Q1_COMPARISONS:
        ca, cb = cells[a], cells[b]
        lo, hi = difference_interval(ca["successes"], ca["n"], cb["successes"], cb["n"])
        out.append({"question": q, "a": a, "b": b, "difference": 100 * (ca["success_rate"] - cb["success_rate"]),
                    "ci95": [100 * lo, 100 * hi], "excludes_zero": bool(lo > 0 or hi < 0)})
    return out


def _label_variation(cache: Cache, p: BenchProfile, task: str, out: Path) -> dict:
    """Fig. 5 of ``task``'s demos relabelled in their map, written to ``out/label_variation/<task>/``."""
    from mavp.localisation.label_variation import label_variation

    lv = label_variation(cache.path(relabel_unit(p, task, "map")), out_dir=out / "label_variation" / task)
    return {k: v for k, v in lv.items() if k != "data"}


def _held_rows(cache: Cache, p: BenchProfile, cells: dict, columns: dict) -> list[str]:
    """A q4 table without paper columns: a row per task and variant, a column per name of
    ``columns`` (name -> unit of (task, variant)); each cell also lands in ``cells[task][variant][name]``."""
    lines = ["| task | variant | " + " | ".join(columns) + " |", "|---|---|" + "---|" * len(columns)]
    for t in experiment_tasks(p, "q4"):
        for v in ("map-pose", "map-pose-aug"):
            row = [t, v]
            for name, unit in columns.items():
                c = _cell(_eval_result(cache, unit(t, v)), None)
                cells[t][v][name] = c
                row.append(_fmt(c))
            lines.append("| " + " | ".join(row) + " |")
    return lines


def table_q4(cache: Cache, p: BenchProfile, out: Path) -> dict:
    cells: dict = {}
    lines = _header("q4", p, "success under pose-input noise (paper Table III)")
    lines += ["Noise levels (policy input only; the controller keeps the clean pose): none 0 cm/0 deg, "
              "low 1 cm/0.5 deg, medium 2 cm/1 deg, high 4 cm/2 deg.", "",
              "| task | variant | " + " | ".join(f"{n} (ours) | {n} (paper)" for n in NOISE_LEVELS) + " |",
              "|---|---|" + "---|---|" * len(NOISE_LEVELS)]
    for t in experiment_tasks(p, "q4"):
        for v in ("map-pose", "map-pose-aug"):
            row = [t, v]
            for k, n in enumerate(NOISE_LEVELS):
                pv = PAPER["q4"].get(t, {}).get(v)
                c = _cell(_eval_result(cache, eval_unit(p, t, v, pose_noise=n)), None if pv is None else pv[k])
                cells.setdefault(t, {}).setdefault(v, {})[n] = c
                row += [_fmt(c), _paper(c["paper_value"])]
            lines.append("| " + " | ".join(row) + " |")
    held = {f"{n} held": (lambda t, v, n=n: eval_unit(p, t, v, pose_noise=n, pose_noise_model="held"))
            for n in NOISE_LEVELS[1:]}
    lines += ["", "The same levels held over each rollout (one offset drawn per rollout, like a localisation bias "
              "that persists over a trial; not in the paper):", ""] + _held_rows(cache, p, cells, held)
    noise = pose_noise_record(cache, p, experiment_tasks(p, "q4"))
    multiples = {f"{_multiple_name(k)} held": (lambda t, v, k=k: sigma_noise_unit(p, t, v, k))
                 for k in sigma_multiples(p)}
    if multiples:
        lines += ["", "Multiples of the localisation Sigma that the relabel estimated on each task's demos (x cm, "
                  "y cm, yaw deg: " + "; ".join(f"{t} {_sigma_text(s)}" for t, s in noise["per_task"].items())
                  + "), held over each rollout (not in the paper):", ""] + _held_rows(cache, p, cells, multiples)
    from mavp.data import Dataset
    from mavp.eval import sensitivity

    sens = {t: sensitivity.pose_sensitivity(
        {v: cache.path(train_unit(p, t, v)) / "run" for v in ("map-pose", "map-pose-aug")},
        Dataset(cache.path(relabel_unit(p, t))), frames=p.extra.get("sensitivity_frames", 32))
        for t in experiment_tasks(p, "q4")}
    sensitivity.write(sens, out)
    lines += ["", "Offline pose sensitivity (Fig. 8): mean change of the predicted base target at "
              f"{next(iter(sens.values()))['horizon_s']:.2f} s when only the pose input is perturbed (recorded images "
              "and proprioception fixed, identical perturbations for both checkpoints).", "",
              "| task | variant | " + " | ".join(f"{lv}: dp cm / dpsi deg" for lv in ("low", "medium", "high")) + " |",
              "|---|---|---|---|---|"]
    for t, res in sens.items():
        for v, rows in res["runs"].items():
            vals = [f"{rows[lv]['dp_cm_mean']:.2f} / {rows[lv]['dpsi_deg_mean']:.2f}" for lv in res["levels"]]
            lines.append(f"| {t} | {v} | " + " | ".join(vals) + " |")
    lines += ["", "![pose sensitivity](pose_sensitivity.png)", ""]
    return {"cells": cells, "lines": lines,
            "extra": {"pose_sensitivity": sens, "pose_noise": noise}}


def table_q5(cache: Cache, p: BenchProfile, out: Path) -> dict:
    cells = {}
    lines = _header("q5", p, "feedforward only vs feedforward + feedback on conveyor_picking (paper Fig. 9)")
    lines += ["| controller | success | position RMSE (cm) | yaw RMSE (deg) |", "|---|---|---|---|"]
    for c in ("ff", "ff+fb"):
        cell = _cell(_eval_result(cache, eval_unit(p, Q5_TASK, "map-pose-aug", controller=c)), None)
        cells[c] = cell
        pr, yr = cell["position_rmse_cm"], cell["yaw_rmse_deg"]
        pr = "-" if pr is None else f"{pr:.2f}"
        yr = "-" if yr is None else f"{yr:.2f}"
        lines.append(f"| {c} | {_fmt(cell)} | {pr} | {yr} |")
    plot_feedback_ablation(cells, out / "feedback_ablation.png")
    lines += ["", "The paper reports this as a figure (success and tracking RMSE, 50 rollouts per variant) without "
              "numbers in the text, so there is no paper column.", "",
              "![feedback ablation](feedback_ablation.png)", ""]
    return {"cells": cells, "lines": lines}


def table_q6(cache: Cache, p: BenchProfile, out: Path) -> dict:
    from mavp.mapping import VARIANTS

    cells: dict = {}
    lines = _header("q6", p, "map-construction ablation (paper Table IV)")
    lines[2] = (f"Profile `{p.name}`: maps from {_q6_demos(p)}, {p.queries} held-out stereo "
                "queries per task and variant (2 demos never used in the map); consistent = both views localise "
                "and agree within "
                "3 cm and 2 deg; deployable = consistent and the map complete; cost = median over tasks of "
                "(matching + reconstruction time) relative to the full pipeline.")
    lines += ["| variant | complete maps | consistent pairs | deployable pairs | cost (rel.) | paper |",
              "|---|---|---|---|---|---|"]
    full_cost: dict[str, float] = {}
    for v in VARIANTS:
        complete = consistent = deployable = total = 0
        costs = []
        for t in p.q6_tasks:
            res = json.loads((cache.path(map_eval_unit(p, t, v)) / "map_eval.json").read_text())
            meta = json.loads((cache.path(map_unit(p, t, v)) / "map" / "meta.json").read_text())
            cost = _map_cost(meta)
            if v == "full":
                full_cost[t] = cost
            costs.append(cost / full_cost[t] if full_cost.get(t) else float("nan"))
            complete += bool(res.get("map_complete"))
            consistent += int(res.get("consistent_pairs", 0))
            deployable += int(res.get("deployable_pairs", 0))
            total += int(res.get("queries", 0))
        n = len(p.q6_tasks)
        cost = float(np.nanmedian(costs)) if costs else float("nan")
        cells[v] = {"complete_maps": complete, "tasks": n, "consistent_pairs": consistent,
                    "deployable_pairs": deployable, "queries": total, "relative_cost": cost,
                    "paper_value": list(PAPER["q6"][v])}
        pv = PAPER["q6"][v]
        lines.append(f"| {v} | {complete}/{n} | {consistent}/{total} | {deployable}/{total} | {cost:.2f} | "
                     f"{pv[0]}, {pv[1]}, {pv[2]}, {pv[3]:.2f} |")
    per_task = {t: _q6_task_row(cache, p, t) for t in p.q6_tasks}
    lines += ["", "Per task, the `full` map (reference cameras, queries and masks against the simulator's truth: "
              "SIMULATION ONLY; camera errors after an SE(3) fit of the reference cameras, scale after Sim(3)); "
              "wrong scene = as many queries from another room (the named task's furniture, other wall and floor "
              "textures) and how many of them were accepted:", "",
              "| task | complete | registered | points | reproj. px | ref. cam. cm / deg | scale err. % | "
              "consistent | query cm / deg | wrong scene | arm IoU | dyn. recall / prec. | build s (CPU s) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for t, r in per_task.items():
        lines.append(
            f"| {t} | {'yes' if r['complete'] else 'no'} | {r['registered_images']}/{r['selected_images']} | "
            f"{r['points']} | {_num(r['reprojection_px'], 2)} | {_num(r['ref_position_cm'], 2)} / "
            f"{_num(r['ref_rotation_deg'], 2)} | {_num(r['scale_error_pct'], 2)} | "
            f"{r['consistent_pairs']}/{r['queries']} | {_num(r['query_position_cm'], 2)} / "
            f"{_num(r['query_yaw_deg'], 3)} | {r['wrong_scene_accepted']}/{r['wrong_scene_queries']} "
            f"({r['wrong_scene_task']}) | {_num(r['arm_mask_iou'], 3)} | {_num(r['dynamic_recall'], 2)} / "
            f"{_num(r['dynamic_precision'], 2)} | {_num(r['build_wall_s'], 0)} ({_num(r['build_cpu_s'], 0)}) |")
    return {"cells": cells, "lines": lines, "extra": {"per_task": per_task}}


def _q6_demos(p: BenchProfile) -> str:
    """How many demos q6's maps take, in words."""
    policy = [t for t in p.q6_tasks if t in p.tasks]
    n_policy = min(p.map_episodes, p.episodes)
    if not policy or len(policy) == len(p.q6_tasks) or n_policy == p.q6_episodes:
        n = n_policy if policy else p.q6_episodes
        return f"{n} demos per task"
    return (f"{n_policy} demos for {', '.join(f'`{t}`' for t in policy)} (the maps q8 localises in) and "
            f"{p.q6_episodes} for the other tasks")


def _map_cost(meta: dict) -> float:
    """Table IV's cost of a map: matching + reconstruction, in CPU seconds where the map has them
    (comparable when other work shares the cores), else wall seconds."""
    times = meta.get("cpu_s") or meta.get("timings_s") or {}
    return sum(float(times.get(k) or 0.0) for k in ("matching", "reconstruction"))


def _num(v, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _q6_task_row(cache: Cache, p: BenchProfile, task: str) -> dict:
    res = json.loads((cache.path(map_eval_unit(p, task, "full")) / "map_eval.json").read_text())
    meta = json.loads((cache.path(map_unit(p, task, "full")) / "map" / "meta.json").read_text())
    q, ref = meta["quality"], res.get("reference_poses") or {}
    masks, ws = res.get("masks") or {}, res.get("wrong_scene") or {}
    return {"complete": bool(q["complete"]), "registered_images": q["registered_images"],
            "selected_images": q["selected_images"], "points": q["points"],
            "reprojection_px": q["mean_reprojection_error_px"],
            "ref_position_cm": ref.get("median_position_error_cm"),
            "ref_rotation_deg": ref.get("median_rotation_error_deg"), "scale_error_pct": ref.get("scale_error_pct"),
            "queries": res["queries"], "consistent_pairs": res["consistent_pairs"],
            "query_position_cm": res.get("median_position_error_cm"),
            "query_yaw_deg": res.get("median_yaw_error_deg"),
            "latency_ms_p50": (res.get("latency_ms_per_stereo_query") or {}).get("p50"),
            "wrong_scene_task": wrong_scene_task(task), "wrong_scene_queries": ws.get("queries", 0),
            "wrong_scene_accepted": ws.get("accepted", 0),
            "arm_mask_iou": masks.get("arm_mask_iou_undilated"), "dynamic_recall": masks.get("dynamic_recall"),
            "dynamic_precision": masks.get("dynamic_precision"),
            "build_wall_s": (meta.get("timings_s") or {}).get("total"),
            "build_cpu_s": sum(float(v or 0.0) for v in (meta.get("cpu_s") or {}).values()) or None,
            "stage_wall_s": meta.get("timings_s"), "stage_cpu_s": meta.get("cpu_s")}


def table_q7(cache: Cache, p: BenchProfile, out: Path) -> dict:
    cells: dict = {}
    lines = _header("q7", p, "policy families (paper Table V): V = velocity, P = map-pose-aug")
    lines += ["| task | " + " | ".join(f"{f.upper()} V | {f.upper()} P | paper V/P" for f in p.families) + " |",
              "|---|" + "---|---|---|" * len(p.families)]
    for t in experiment_tasks(p, "q7"):
        row = [t]
        for f in p.families:
            pv = PAPER["q7"].get(t, {}).get(f, (None, None))
            for k, v in enumerate(("velocity", "map-pose-aug")):
                c = _cell(_eval_result(cache, eval_unit(p, t, v, f)), pv[k])
                cells.setdefault(t, {}).setdefault(f, {})[v] = c
                row.append(_fmt(c))
            row.append(f"{_paper(pv[0])} / {_paper(pv[1])}")
        lines.append("| " + " | ".join(row) + " |")
    pose = "map" if p.map_frame == "map" else "simulator true pose"
    if plot_policy_families(cells, out / "families.png", f"Q7, velocity (V) vs map-pose-aug (P): profile {p.name}, "
                                                         f"pose source {pose}, {p.rollouts} rollouts per bar"):
        lines += ["", "![success per family and task against the paper (red ticks)](families.png)", ""]
    return {"cells": cells, "lines": lines}


def table_q8(cache: Cache, p: BenchProfile, out: Path) -> dict:
    cells: dict = {}
    n = p.q8_rollouts or p.rollouts
    lines = ["# q8: initial alignment only vs ongoing map localisation (paper Table VI)", "",
             f"Profile `{p.name}`: {p.episodes} demos per task relabelled by map localisation (map from the first "
             f"{min(p.map_episodes, p.episodes)}), ACT `map-pose-aug` `{p.preset}` preset"
             f"{'' if p.steps is None else f', {p.steps} training steps'}; {n} trials per cell in sessions of "
             f"{p.q8_session_trials}; at run time the head stereo pair localises in that map, "
             f"{_ODOMETRY[p.odometry]} between fixes (Eq. 2-3). Between trials the base drives back to a demo start "
             "under its own estimate and the scene is reset, odometry and alignment are not. "
             "Both modes run the same sessions (the paper "
             "reuses Table II for its ongoing column). Estimate error: the map-frame pose the policy and controller "
             "used against the truth (simulation only), median over steps, then over trials.", "",
             "| task | initial (ours) | ongoing (ours) | paper initial / ongoing | estimate error initial / "
             "ongoing | success by trial in session, initial / ongoing |",
             "|---|---|---|---|---|---|"]
    for t in experiment_tasks(p, "q8"):
        pv = PAPER["q8"].get(t, (None, None))
        row, errs, by_trial = [t], [], []
        for k, mode in enumerate(("initial", "ongoing")):
            res = _eval_result(cache, q8_eval_unit(p, t, mode))
            c = _cell(res, pv[k]) | {"estimate_error_cm_p50": res.get("estimate_error_cm_p50"),
                                      "sessions": res.get("sessions")}
            cells.setdefault(t, {})[mode] = c
            row.append(_fmt(c))
            e = res.get("estimate_error_cm_p50")
            errs.append("-" if e is None else f"{e:.1f} cm")
            sess = res.get("sessions") or {}
            by_trial.append(" ".join(f"{100 * x:.0f}" for x in sess.get("success_by_trial", [])))
        row += [f"{_paper(pv[0])} / {_paper(pv[1])}", " / ".join(errs), " / ".join(by_trial)]
        lines.append("| " + " | ".join(row) + " |")
    if plot_session_drift(cells, out / "session_drift.png"):
        lines += ["", "![estimate error and success by trial in the session](session_drift.png)", ""]
    return {"cells": cells, "lines": lines}

def policy_maps(cache: Cache, p: BenchProfile, q: str) -> dict:
    """{task: the quality of the map its policies' labels (and run-time localisation) came from}
    for a policy experiment on the map; {} where it uses none."""
    if q == "q6" or (q != "q8" and p.map_frame != "map"):
        return {}
    out = {}
    for t in experiment_tasks(p, q):
        meta = cache.path(map_unit(p, t, "full")) / "map" / "meta.json"
        if meta.is_file():
            qual = json.loads(meta.read_text())["quality"]
            out[t] = {"complete": bool(qual["complete"]), "registered_images": qual["registered_images"],
                      "selected_images": qual["selected_images"], "points": qual["points"]}
    return out


def with_map_lines(lines: list[str], maps: dict) -> list[str]:
    """A table's ``lines`` followed by the note on its maps (``map_lines``), after one blank
    line: a paragraph right under a Markdown table would render as one more row of it."""
    body = list(lines)
    while body and not body[-1].strip():
        body.pop()
    return body + [""] + map_lines(maps)


def map_lines(maps: dict) -> list[str]:
    """The table's note on its maps; an incomplete one is said in capitals, not left to a key."""
    lines = ["Maps the labels and run-time localisation came from: " + "; ".join(
        f"{t} {m['registered_images']}/{m['selected_images']} images registered, {m['points']} points, "
        + ("complete" if m["complete"] else "**INCOMPLETE**") for t, m in maps.items()) + "."]
    bad = [t for t, m in maps.items() if not m["complete"]]
    if bad:
        lines.append(f"**Warning:** the map of {', '.join(bad)} is incomplete; its cells ran on it all the same.")
    return lines + [""]


TABLES = {"q1": table_q1, "q4": table_q4, "q5": table_q5, "q6": table_q6, "q7": table_q7, "q8": table_q8}


_LINK = re.compile(r"\]\((?![a-z]+:|/|#)([^)]+)\)")


def _run_line(what: str, path: Path, q: str) -> str:
    """'Run: commit ..., date, profile, executor, wall time; units computed / cached' of a manifest."""
    try:
        m = json.loads(path.read_text())
        return (f"{what}: commit {(m.get('commit') or 'unknown')[:10]}, {m.get('date')}, profile `{m.get('profile')}`, "
                f"executor `{m.get('executor')}`, {m.get('wall_s', 0) / 60:.1f} min wall for "
                f"`mavp bench {m.get('bench', q)}`; {sum(not e['cached'] for e in m.get('units', []))} units "
                f"computed, {sum(bool(e['cached']) for e in m.get('units', []))} taken from the cache.")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"{what}: no readable manifest ({exc.__class__.__name__})."


def write_report(out: str | Path) -> Path:
    """``OUT/report.md``: the table of every experiment in ``OUT`` (benches run one at a time into
    the same folder add up), in the paper's order, each headed by the commit, date, profile and
    wall time of the run that wrote it; its figures linked from their experiment's folder."""
    out = Path(out)
    lines = ["# mavp bench report", "",
             "Each experiment's table as its last run into this folder wrote it; `<q>/results.json` has "
             "the same cells, `<q>/manifest.json` the wall time of every unit.", ""]
    for q in EXPERIMENTS:
        table = out / q / "table.md"
        if not table.exists():
            continue
        run = _run_line("Run", out / q / "manifest.json", q)
        if (out / q / "manifest_empty_cache.json").exists():  # kept by hand beside a later run's (contract.md)
            run += "\n\n" + _run_line("From an empty cache", out / q / "manifest_empty_cache.json", q)
        body = table.read_text().splitlines()
        title, body = ("#" + body[0], body[1:]) if body and body[0].startswith("# ") else (f"## {q}", body)
        while body and not body[0].strip():
            body = body[1:]
        lines += [title, "", run, ""] + [_LINK.sub(lambda mt, q=q: f"]({q}/{mt.group(1)})", line) for line in body]
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path
