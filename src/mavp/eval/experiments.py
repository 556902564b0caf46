"""The paper's experiments Q1-Q8 as unit graphs, and their tables (``mavp bench q1 ... all``).

Each experiment lists the evaluation (or map-evaluation) units it needs — the cache in
``mavp.eval.units`` shares demos, maps and trained policies between experiments — and, once
they are complete, writes ``DIR/<q>/results.json`` (schema ``mavp.bench/<q>/1``: every cell
has ``n``, ``successes``, ``success_rate``, ``success_ci95`` and ``paper_value``),
``DIR/<q>/table.md`` and its figures, in the paper's layout, our numbers beside the paper's.
``DIR/manifest.json`` records commit, date, machine, profile, the simulator parameters' hash
and the wall time of every unit.

Map frame: with ``map_frame="map"`` (the quick and paper profiles) every policy experiment is
the paper's method: each task's demos are relabelled by localising them in a map of its first
demos, map-pose-aug's pose noise Sigma is the relabel's estimate of the localisation noise, and at
run time the head stereo pair localises in that map with the head stereo VO (``odometry="vo"``;
``"wheel"``: the base odometry) under Eq. 2-3. q1 also runs map-pose-aug on the simulator's true
pose as a labelled control (``control_ground_truth``). With ``map_frame="ground-truth"`` (the
tiny profile) the policies train and run on the simulator's true base pose. Every results.json
and table says which. q6 (mapping) needs no policy and uses the real map pipeline.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from mavp.eval.rollout import HELD_OUT_SEED
from mavp.eval.units import Cache, RunLog, Unit, closure, run_local, run_ray
from mavp.provenance import dependency_versions, machine_info

EXPERIMENTS = ("q1", "q4", "q5", "q6", "q7", "q8")  # q1 covers Q1-Q3 (one table)
ALIASES = {"q2": "q1", "q3": "q1"}
TWO_TASKS = ("disassemble_and_deliver", "lidded_box_packing")
ALL_TASKS = ("drawer_packing", "disassemble_and_deliver", "conveyor_picking", "lidded_box_packing", "bag_packing",
             "dual_drawer_return")
VARIANT_ROWS = (  # Table II's rows, in its order
    ("velocity", "Unanchored velocity"), ("odometry-pose", "Odometry pose"),
    ("map-pose-no-input", "Map-frame pose (w/o pose)"), ("velocity-with-pose", "Velocity (w/ pose)"),
    ("map-pose", "Map-frame pose (w/ pose)"), ("map-pose-aug", "Map-frame pose (w/ pose + aug.)"),
)
NOISE_LEVELS = ("none", "low", "medium", "high")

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


# map-pose-aug's pose-input noise Sigma (m, m, rad: 1 cm, 0.5 deg) where no localisation
# estimates it: on the simulator's true pose, and in the demo
FIXED_POSE_NOISE_SIGMA = (0.01, 0.01, 0.0087)


@dataclass(frozen=True)
class BenchProfile:
    """Sizes of every experiment. ``quick`` fits this 2-core machine (each experiment within
    about 90 minutes, by fewer rollouts and training steps than the paper); ``paper`` is the
    paper's (50 demos, 50 rollouts per cell, paper presets) for bigger machines; ``tiny`` checks
    the plumbing in tests."""

    name: str
    episodes: int
    steps: int | None
    rollouts: int
    preset: str = "cpu"
    tasks: tuple[str, ...] = TWO_TASKS  # the policy tasks: their records continue their maps' (record_unit)
    q1_tasks: tuple[str, ...] | None = None  # None: ``tasks``
    q4_tasks: tuple[str, ...] | None = None
    q6_tasks: tuple[str, ...] = ALL_TASKS
    q7_tasks: tuple[str, ...] = TWO_TASKS
    q8_tasks: tuple[str, ...] | None = None
    map_episodes: int = 8  # maps of the policy tasks (``tasks``): relabel, q8 and their q6 rows
    q6_episodes: int = 8  # maps of the tasks q6 alone records (the other four)
    queries: int = 100
    max_duration_s: float | None = None
    eval_workers: int = 0
    temporal_ensemble: bool = True
    map_frame: str = "map"  # "map": the paper's method (module docstring); "ground-truth": the true pose
    odometry: str = "vo"  # Eq. 2-3's local odometry at run time on the map: head stereo VO or "wheel"
    # map-pose-aug's Sigma where there is no localisation to estimate it from (ground-truth frame)
    pose_noise_sigma: tuple[float, float, float] = FIXED_POSE_NOISE_SIGMA
    families: tuple[str, ...] = ("act", "dp", "fm")
    q8_session_trials: int = 5  # the paper's sessions: trials without resetting odometry or alignment
    q8_rollouts: int | None = None  # trials per mode and task (None: rollouts)
    progress: bool = True
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.map_frame not in ("map", "ground-truth"):
            raise ValueError(f"map_frame must be 'map' or 'ground-truth', got {self.map_frame!r}")
        from mavp.localisation.online import check_odometry

        check_odometry(self.odometry)


QUICK_TASKS = ("disassemble_and_deliver",)
Q5_TASK = "conveyor_picking"  # Q5 (Fig. 9) is the feedback ablation on the conveyor

PROFILES = {
    # Sized so that each experiment fits its 90 minutes on a 2-core host that trains in fp32:
    # q1, q4 and q7 take disassemble_and_deliver only (both tasks do not fit, and at 1500 steps
    # no lidded_box_packing cell picks the can; ``--tasks`` adds it back); q6's other four tasks
    # take 4 demos per map. The wall times behind this: docs/results/results.md, "Quick-profile
    # experiments".
    "quick": BenchProfile("quick", episodes=20, steps=1500, rollouts=10, q6_episodes=4, q1_tasks=QUICK_TASKS,
                          q4_tasks=QUICK_TASKS, q7_tasks=QUICK_TASKS),
    "paper": BenchProfile("paper", episodes=50, steps=None, rollouts=50, preset="paper", q7_tasks=ALL_TASKS,
                          map_episodes=20, q6_episodes=20, queries=152),
    "tiny": BenchProfile("tiny", episodes=2, steps=4, rollouts=1, tasks=("disassemble_and_deliver",),
                         q8_session_trials=2, q8_rollouts=2,
                         q6_tasks=("disassemble_and_deliver",), q7_tasks=("disassemble_and_deliver",),
                         map_episodes=2, q6_episodes=2, queries=4, max_duration_s=1.0, eval_workers=1,
                         families=("act",), map_frame="ground-truth",
                         progress=False),
}


def experiment_tasks(p: BenchProfile, q: str) -> tuple[str, ...]:
    """The tasks of experiment ``q``: q5's conveyor, the maps of q6, the policy tasks of the others."""
    q = ALIASES.get(q, q)
    chosen = {"q1": p.q1_tasks, "q4": p.q4_tasks, "q5": (Q5_TASK,), "q6": p.q6_tasks, "q7": p.q7_tasks,
              "q8": p.q8_tasks}.get(q)
    return tuple(chosen or p.tasks)


def with_tasks(p: BenchProfile, tasks: tuple[str, ...] | list[str] | str) -> BenchProfile:
    """``p`` with the policy experiments (q1, q4, q7, q8) on ``tasks`` (a list, or comma-separated)."""
    if isinstance(tasks, str):
        tasks = [t.strip() for t in tasks.split(",") if t.strip()]
    tasks = tuple(dict.fromkeys(tasks))
    if not tasks:
        raise ValueError(f"no tasks given; choose from {list(ALL_TASKS)}")
    unknown = [t for t in tasks if t not in ALL_TASKS]
    if unknown:
        raise ValueError(f"unknown task(s) {unknown}; choose from {list(ALL_TASKS)}")
    return replace(p, tasks=tuple(dict.fromkeys(p.tasks + tasks)), q1_tasks=tasks, q4_tasks=tasks, q7_tasks=tasks,
                   q8_tasks=tasks)


# ------------------------------------------------------------------------------ unit builders
def _sim_params(no_base_error: bool = False) -> dict:
    from mavp.sim.params import load_sim_params, without_base_error

    p = load_sim_params()
    return without_base_error(p) if no_base_error else p


def record_unit(p: BenchProfile, task: str, episodes: int | None = None, seed: int = 0,
                sim_params: dict | None = None, what: str = "") -> Unit:
    """``episodes`` demos of ``task`` (episode k has seed ``seed + k``). A policy task's full record
    continues from a copy of its map's record (its first ``map_episodes``), so an experiment that
    needs only the map (q6) records only those, and the two never record an episode twice."""
    n = episodes or p.episodes
    deps: tuple[Unit, ...] = ()
    if task in p.tasks and seed == 0 and sim_params is None and 0 < p.map_episodes < n:
        deps = (record_unit(p, task, p.map_episodes),)
        what += f", continuing the x{p.map_episodes} record"
    return Unit("record", {"task": task, "episodes": n, "seed": seed, "sim_params": sim_params or _sim_params(),
                           "progress": p.progress}, deps, label=f"{task} x{n} demos (seed {seed}){what}")


def relabel_unit(p: BenchProfile, task: str, frame: str | None = None, sim_params: dict | None = None) -> Unit:
    """The demos with their map-frame base pose: the simulator's truth (``ground-truth``) or
    map localisation in a map built from the first ``map_episodes`` of them (``map``).
    ``sim_params``: demos recorded with other simulator parameters (None: the default ones)."""
    rec = record_unit(p, task, sim_params=sim_params)
    if (frame or p.map_frame) == "ground-truth":
        return Unit("relabel", {"source": "ground-truth"}, (rec,), label=f"{task} relabelled (true pose)")
    if sim_params is not None:
        raise ValueError("map relabelling takes the default simulator parameters (its map is the default record's)")
    m = map_unit(p, task, "full")
    # localise one frame in 5 (2 Hz at 10 Hz control); aligned odometry labels the frames between
    return Unit("relabel", {"source": "map", "every_n_frames": 5}, (rec, m), label=f"{task} relabelled (map)")


def map_unit(p: BenchProfile, task: str, variant: str, rec: Unit | None = None, episodes: int | None = None) -> Unit:
    """A map of ``task``'s first demos: ``map_episodes`` of them for a task the profile records
    policy demos of (``tasks``; the policy record continues this one, see ``record_unit``), so
    q6's ``full`` map is the very map relabelling and q8 localise in; ``q6_episodes`` for the
    others."""
    if rec is None:
        rec = record_unit(p, task, min(p.map_episodes, p.episodes) if task in p.tasks else p.q6_episodes)
    episodes = episodes or rec.config["episodes"]
    cfg = {"variant": variant, "progress": p.progress, "episodes": list(range(episodes))}
    if variant == "full":
        return Unit("map", cfg, (rec,), label=f"{task} map ({variant})")
    # an ablation starts from a copy of the full map and redoes only the stages its change
    # invalidates (as benchmarks/bench_mapping.py); the rest is the same computation
    full = map_unit(p, task, "full", rec, episodes)
    return Unit("map", cfg, (rec, full), label=f"{task} map ({variant})")


def train_unit(p: BenchProfile, task: str, variant: str, policy: str = "act", frame: str | None = None,
               sim_params: dict | None = None) -> Unit:
    """On map labels map-pose-aug takes Sigma from the relabel's estimate of the localisation
    noise (``localisation_noise``); on the true pose, the profile's fixed ``pose_noise_sigma``.
    A variant that reads no map-frame pose (velocity, odometry-pose) sees the same inputs and
    labels in either relabel, so it trains once, on the true-pose relabel's unit."""
    from mavp.policy.variants import get_variant

    if get_variant(variant).pose_frame != "map":
        frame = "ground-truth"
    fixed_sigma = variant == "map-pose-aug" and (frame or p.map_frame) != "map"
    overrides = {"pose_noise_sigma": list(p.pose_noise_sigma)} if fixed_sigma else {}
    what = ((" (map labels)" if (frame or p.map_frame) == "map" else " (true-pose labels)")
            + (" (other sim params)" if sim_params is not None else ""))
    return Unit("train", {"policy": policy, "variant": variant, "preset": p.preset, "steps": p.steps, "seed": 0,
                          "overrides": overrides}, (relabel_unit(p, task, frame, sim_params),),
                label=f"{policy} {variant} on {task}, {p.steps or 'preset'} steps{what}")


def eval_unit(p: BenchProfile, task: str, variant: str, policy: str = "act", frame: str | None = None,
              sim_params: dict | None = None, **settings) -> Unit:
    from mavp.eval.rollout import EvalConfig

    # what the cache key holds of EvalConfig's defaults (changing one of them changes the keys)
    cfg = {"task": task, "rollouts": p.rollouts, "seed": EvalConfig.seed, "controller": EvalConfig.controller,
           "pose_noise": EvalConfig.pose_noise, "localisation": EvalConfig.localisation,
           "temporal_ensemble": p.temporal_ensemble and policy == "act",
           "max_duration_s": p.max_duration_s, "workers": p.eval_workers, "progress": p.progress} | settings
    cfg = cfg | run_time_pose(p, variant, frame) | settings
    tag = ", ".join(f"{k}={v}" for k, v in settings.items())
    # the rollouts run with the simulator parameters the demos were recorded with (EvalConfig.sim_params)
    train = train_unit(p, task, variant, policy, frame, sim_params)
    return Unit("eval", cfg, (train,), label=train.label + (f" ({tag})" if tag else ""))


def run_time_pose(p: BenchProfile, variant: str, frame: str | None = None) -> dict:
    """The evaluation settings that give a policy trained on map labels its map-frame pose at run
    time: localisation of the head stereo pair in the map, over the profile's odometry (Eq. 2-3).
    Nothing for the true-pose frame, nor for a variant that needs no map-frame pose."""
    from mavp.policy.variants import get_variant

    if (frame or p.map_frame) != "map" or get_variant(variant).pose_frame != "map":
        return {}
    return {"pose_source": "map", "odometry": p.odometry}


def control_unit(p: BenchProfile, task: str, variant: str = "map-pose-aug") -> Unit:
    """The same cell on the simulator's true pose (trained and run on it): q1's control."""
    return eval_unit(replace(p, map_frame="ground-truth"), task, variant)


def q8_eval_unit(p: BenchProfile, task: str, mode: str) -> Unit:
    """Q8: the map-pose-aug ACT policy trained on map-localised labels, localising in its map at
    run time, in sessions of ``q8_session_trials`` trials; ``mode`` ongoing | initial."""
    return eval_unit(p, task, "map-pose-aug", frame="map", pose_source="map", localisation=mode,
                     session_trials=p.q8_session_trials, rollouts=p.q8_rollouts or p.rollouts)


def query_unit(p: BenchProfile, task: str) -> Unit:
    """Held-out stereo queries: 2 demos recorded apart (seed 500), never in a map."""
    return record_unit(p, task, episodes=2, seed=500)


def wrong_scene_task(task: str) -> str:
    """The task whose furniture ``task``'s wrong scene has (the next one in ALL_TASKS)."""
    return ALL_TASKS[(ALL_TASKS.index(task) + 1) % len(ALL_TASKS)]


def wrong_scene_unit(p: BenchProfile, task: str) -> Unit:
    """Queries from another room: the next task's furniture, and walls and floor with other
    textures. (All six tasks share one room, so another task's queries alone can localise
    correctly on its walls: they are not a wrong scene.)"""
    params = _sim_params()
    params = params | {"textures": dict(params["textures"], seed=int(params["textures"]["seed"]) + 1)}
    return record_unit(p, wrong_scene_task(task), episodes=2, seed=500, sim_params=params,
                       what=", another room's textures")


def map_eval_unit(p: BenchProfile, task: str, variant: str) -> Unit:
    """Localise ``task``'s held-out queries in its ``variant`` map, and as many queries from
    another room in the ``full`` map (``wrong_scene_unit``: accepted ones are false positives). SIMULATION ONLY
    extras: the reference cameras against the truth and, for ``full``, the arm-mask IoU and
    dynamic-mask recall / precision against the simulator's segmentation."""
    m = map_unit(p, task, variant)
    full = variant == "full"  # the ablations' rows count consistent pairs only: no wrong scene for them
    deps = (m, query_unit(p, task)) + ((wrong_scene_unit(p, task),) if full else ()) + (m.deps[0],)
    return Unit("map_eval", {"queries": p.queries, "seed": 0, "wrong_scene": full, "reference_poses": True,
                             "masks": full}, deps,
                label=f"localise {task} queries in the {variant} map")


def units_for(q: str, p: BenchProfile) -> list[Unit]:
    q = ALIASES.get(q, q)
    if q == "q1":  # Table II's cells, and the demos relabelled in their map for Fig. 5
        tasks = experiment_tasks(p, q)
        control = [control_unit(p, t) for t in tasks] if p.map_frame == "map" else []
        return ([eval_unit(p, t, v) for t in tasks for v, _ in VARIANT_ROWS] + control
                + [relabel_unit(p, t, "map") for t in tasks])
    if q == "q4":  # the paper's table (noise drawn at every query), then the same levels held per rollout
        tasks = experiment_tasks(p, q)
        return [eval_unit(p, t, v, pose_noise=n) for t in tasks for v in ("map-pose", "map-pose-aug")
                for n in NOISE_LEVELS] + [eval_unit(p, t, v, pose_noise=n, pose_noise_model="held") for t in tasks
                                          for v in ("map-pose", "map-pose-aug") for n in NOISE_LEVELS[1:]]
    if q == "q5":
        return [eval_unit(p, Q5_TASK, "map-pose-aug", controller=c) for c in ("ff", "ff+fb")]
    if q == "q6":
        from mavp.mapping import VARIANTS

        return [map_eval_unit(p, t, v) for t in experiment_tasks(p, q) for v in VARIANTS]
    if q == "q7":
        from mavp.policy.families import FAMILIES

        missing = [f for f in p.families if f not in FAMILIES]
        if missing:
            raise NotImplementedError(f"q7 needs the policy families {missing}, which this build does not have "
                                      f"(available: {list(FAMILIES)})")
        return [eval_unit(p, t, v, f) for t in experiment_tasks(p, q) for f in p.families
                for v in ("velocity", "map-pose-aug")]
    if q == "q8":
        return [q8_eval_unit(p, t, m) for t in experiment_tasks(p, q) for m in ("initial", "ongoing")]
    raise ValueError(f"unknown experiment {q!r}; one of {list(EXPERIMENTS) + list(ALIASES) + ['all']}")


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


def _pose_source(p: BenchProfile) -> str:
    if p.map_frame == "ground-truth":
        return "the simulator TRUE base pose (labels and run time)"
    return (f"map localisation (labels: the demos localised in a map of the first {min(p.map_episodes, p.episodes)}; "
            f"run time: the head stereo pair localised in that map, {_ODOMETRY[p.odometry]} between fixes)")


def _header(q: str, p: BenchProfile, what: str) -> list[str]:
    return [f"# {q}: {what}", "",
            f"Profile `{p.name}`: {p.episodes} demos per task, ACT/DP/FM `{p.preset}` preset"
            f"{'' if p.steps is None else f', {p.steps} training steps'}, {p.rollouts} rollouts per cell from "
            f"held-out seeds {HELD_OUT_SEED}+. Cells: success rate [95% Wilson interval] (successes/rollouts). "
            f"Map-frame pose: {_pose_source(p)}.",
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


# Q1-Q3's controlled comparisons (paper Sec. IV-B): (question, variant a, variant b), a - b
Q1_COMPARISONS = (("Q1", "map-pose-aug", "velocity"), ("Q1", "map-pose", "odometry-pose"),
                  ("Q2", "map-pose", "velocity-with-pose"), ("Q3", "map-pose", "map-pose-no-input"))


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
    held = NOISE_LEVELS[1:]
    lines += ["", "The same levels held over each rollout (one offset drawn per rollout, like a localisation bias "
              "that persists over a trial; not in the paper):", "",
              "| task | variant | " + " | ".join(f"{n} held" for n in held) + " |", "|---|---|" + "---|" * len(held)]
    for t in experiment_tasks(p, "q4"):
        for v in ("map-pose", "map-pose-aug"):
            row = [t, v]
            for n in held:
                c = _cell(_eval_result(cache, eval_unit(p, t, v, pose_noise=n, pose_noise_model="held")), None)
                cells[t][v][f"{n} held"] = c
                row.append(_fmt(c))
            lines.append("| " + " | ".join(row) + " |")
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
            "extra": {"pose_sensitivity": sens, "pose_noise": pose_noise_record(cache, p, experiment_tasks(p, "q4"))}}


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
    _bar_q5(cells, out / "feedback_ablation.png")
    lines += ["", "The paper reports this as a figure (success and tracking RMSE, 50 rollouts per variant) without "
              "numbers in the text, so there is no paper column.", "",
              "![feedback ablation](feedback_ablation.png)", ""]
    return {"cells": cells, "lines": lines}


def _bar_q5(cells: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(9, 3))
    names = list(cells)
    rates = [100 * cells[n]["success_rate"] for n in names]
    err = [[100 * (cells[n]["success_rate"] - cells[n]["success_ci95"][0]) for n in names],
           [100 * (cells[n]["success_ci95"][1] - cells[n]["success_rate"]) for n in names]]
    axes[0].bar(names, rates, yerr=err, color=["tab:gray", "tab:blue"], capsize=4)
    axes[0].set_ylabel("success (%)")
    panels = ((axes[1], "position_rmse_cm", "position RMSE (cm)"), (axes[2], "yaw_rmse_deg", "yaw RMSE (deg)"))
    for ax, key, unit in panels:
        ax.bar(names, [cells[n][key] or 0.0 for n in names], color=["tab:gray", "tab:blue"])
        ax.set_ylabel(unit)
    fig.suptitle("Q5: feedback ablation, conveyor_picking")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    return {"cells": cells, "lines": lines}


def table_q8(cache: Cache, p: BenchProfile, out: Path) -> dict:
    cells: dict = {}
    n = p.q8_rollouts or p.rollouts
    lines = ["# q8: initial alignment only vs ongoing map localisation (paper Table VI)", "",
             f"Profile `{p.name}`: {p.episodes} demos per task relabelled by map localisation (map from the first "
             f"{min(p.map_episodes, p.episodes)}), ACT `map-pose-aug` `{p.preset}` preset"
             f"{'' if p.steps is None else f', {p.steps} training steps'}; {n} trials per cell in sessions of "
             f"{p.q8_session_trials}: between trials the base drives back to a demo start under its own estimate "
             "and the scene is reset, odometry and alignment are not. Both modes run the same sessions (the paper "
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


def plot_session_drift(cells: dict, path: Path) -> bool:
    """Per task: the median estimate error (simulation only) and the success of each trial
    position in the session, initial vs ongoing; False when there is nothing to draw."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in cells if any((cells[t][m].get("sessions") or {}).get("success_by_trial") for m in cells[t])]
    if not tasks:
        return False
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.6 * len(tasks), 5.6), squeeze=False, sharex=True)
    for k, t in enumerate(tasks):
        for mode, colour in (("initial", "tab:red"), ("ongoing", "tab:blue")):
            sess = cells[t][mode].get("sessions") or {}
            err = [np.nan if e is None else e for e in sess.get("estimate_error_cm_p50_by_trial", [])]
            succ = sess.get("success_by_trial", [])
            axes[0, k].plot(range(1, len(err) + 1), err, "o-", color=colour, label=mode)
            axes[1, k].plot(range(1, len(succ) + 1), [100 * x for x in succ], "o-", color=colour, label=mode)
        axes[0, k].set_title(t, fontsize=10)
        axes[0, k].set_ylabel("estimate error, median (cm)")
        axes[1, k].set_ylabel("success (%)")
        axes[1, k].set_xlabel("trial in the session")
        axes[1, k].set_ylim(-5, 105)
        n = max(len((cells[t][m].get("sessions") or {}).get("success_by_trial", [])) for m in cells[t])
        axes[1, k].set_xticks(range(1, n + 1))
        for ax in axes[:, k]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle("initial alignment only vs ongoing map localisation", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# What "map-frame pose" means in each experiment's results.json: the profile's, except where the
# experiment fixes it: q6 evaluates maps and runs no policy; q8 always relabels the demos by
# localising them in a map of the demos and localises in that map at run time.
_RESULT_MAP_FRAME = {"q6": "none", "q8": "map"}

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


# ------------------------------------------------------------------------------ the runner
def _git_commit() -> str | None:
    """The commit of the running code: git's, or ``MAVP_GIT_COMMIT`` for a copy outside a checkout
    (``git archive HEAD | tar -x``); None when neither is known."""
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).resolve().parent, check=True).stdout.strip()
    except Exception:
        return os.environ.get("MAVP_GIT_COMMIT") or None


def _bench_units(experiment: str, profile: str | BenchProfile, tasks, map_frame: str | None = None,
                 odometry: str | None = None) -> tuple[BenchProfile, dict, dict]:
    """The profile (with ``tasks``, ``map_frame`` and ``odometry`` where given), {q: the units it
    asks for}, and {q: why it is skipped} of a bench."""
    if isinstance(profile, str) and profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; one of {list(PROFILES)}")
    p = PROFILES[profile] if isinstance(profile, str) else profile
    if tasks:
        p = with_tasks(p, tasks)
    p = replace(p, map_frame=map_frame or p.map_frame, odometry=odometry or p.odometry)
    qs = list(EXPERIMENTS) if experiment == "all" else [ALIASES.get(experiment, experiment)]
    units: dict[str, list[Unit]] = {}
    skipped: dict[str, str] = {}
    for q in qs:
        try:
            units[q] = units_for(q, p)
        except NotImplementedError as exc:
            if experiment != "all":
                raise
            skipped[q] = str(exc)
    return p, units, skipped


def plan_bench(experiment: str, out: str | Path, profile: str | BenchProfile = "quick",
               cache_dir: str | Path | None = None, tasks: tuple[str, ...] | list[str] | str | None = None,
               map_frame: str | None = None, odometry: str | None = None) -> list[dict]:
    """What ``run_bench`` with the same arguments would do, running nothing: every unit it needs,
    dependencies first, each with its stage, label, cache key and whether the cache holds it."""
    _, units, _ = _bench_units(experiment, profile, tasks, map_frame, odometry)
    cache = Cache(cache_dir or Path(out) / "cache")
    return [{"stage": u.stage, "label": u.label, "key": u.key, "cached": cache.done(u)}
            for u in closure(u for us in units.values() for u in us)]


def is_bench_folder(out: str | Path) -> bool:
    """Whether ``out`` holds a bench's output: its manifest, its unit cache or an experiment's results."""
    from mavp.io_safety import json_field

    out = Path(out)
    return (json_field(out / "manifest.json", "schema") == "mavp.bench/manifest/1" or (out / "cache").is_dir()
            or any((out / q / "results.json").is_file() for q in EXPERIMENTS))


def run_bench(experiment: str, out: str | Path, profile: str | BenchProfile = "quick", executor: str = "local",
              address: str | None = None, cache_dir: str | Path | None = None,
              tasks: tuple[str, ...] | list[str] | str | None = None, map_frame: str | None = None,
              odometry: str | None = None) -> dict:
    """Run ``experiment`` (q1..q8, or ``all``) into ``out``; returns {q: results}. ``tasks``
    (a list, or comma-separated) replaces the profile's tasks of q1, q4, q7 and q8; ``map_frame``
    ("map" | "ground-truth") and ``odometry`` ("vo" | "wheel") the profile's."""
    from mavp.io_safety import claim_output_dir
    from mavp.sim.params import params_hash

    out = claim_output_dir(out, is_bench_folder, "bench output (manifest.json, cache/ or <q>/results.json)")
    p, units, skipped = _bench_units(experiment, profile, tasks, map_frame, odometry)
    cache = Cache(cache_dir or out / "cache")
    t0 = time.time()
    wanted = [u for us in units.values() for u in us]
    if executor == "local":
        log = run_local(wanted, cache)
    elif executor == "ray":
        log = run_ray(wanted, cache, address=address, num_cpus=None if address else 2)
    else:
        raise ValueError(f"executor must be 'local' or 'ray', got {executor!r}")
    results = {}
    for q in units:
        qdir = out / q
        qdir.mkdir(parents=True, exist_ok=True)
        table = TABLES[q](cache, p, qdir)
        maps = policy_maps(cache, p, q)
        if maps:
            table = table | {"lines": table["lines"] + map_lines(maps),
                             "extra": table.get("extra", {}) | {"maps": maps}}
        res = {"schema": f"mavp.bench/{q}/1", "profile": p.name, "map_frame": _RESULT_MAP_FRAME.get(q, p.map_frame),
               "odometry": {"q6": "none", "q8": p.odometry}.get(q, result_odometry(p)),
               "tasks": list(experiment_tasks(p, q)),
               "cells": table["cells"],
               **table.get("extra", {})}
        (qdir / "results.json").write_text(json.dumps(res, indent=2))
        (qdir / "table.md").write_text("\n".join(table["lines"]) + "\n")
        results[q] = res
    manifest = {"schema": "mavp.bench/manifest/1", "experiment": experiment, "commit": _git_commit(),
                "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "machine": machine_info(), "versions": dependency_versions(),
                "profile": p.name, "executor": executor, "sim_params_sha256": params_hash(_sim_params()),
                "wall_s": time.time() - t0, "units": log.entries, "skipped": skipped}
    out.mkdir(parents=True, exist_ok=True)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    for q in units:  # each experiment keeps its own, so a later bench into the same OUT loses nothing
        (out / q / "manifest.json").write_text(json.dumps(manifest | {"experiment": q, "bench": experiment},
                                                          indent=2))
    write_report(out)
    return results


_LINK = re.compile(r"\]\((?![a-z]+:|/|#)([^)]+)\)")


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
        try:
            m = json.loads((out / q / "manifest.json").read_text())
            run = (f"Run: commit {(m.get('commit') or 'unknown')[:10]}, {m.get('date')}, profile `{m.get('profile')}`, "
                   f"executor `{m.get('executor')}`, {m.get('wall_s', 0) / 60:.1f} min wall for "
                   f"`mavp bench {m.get('bench', q)}`; {sum(not e['cached'] for e in m.get('units', []))} units "
                   f"computed, {sum(bool(e['cached']) for e in m.get('units', []))} taken from the cache.")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            run = f"Run: no readable manifest ({exc.__class__.__name__})."
        body = table.read_text().splitlines()
        title, body = ("#" + body[0], body[1:]) if body and body[0].startswith("# ") else (f"## {q}", body)
        while body and not body[0].strip():
            body = body[1:]
        lines += [title, "", run, ""] + [_LINK.sub(lambda mt, q=q: f"]({q}/{mt.group(1)})", line) for line in body]
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path


__all__ = ["EXPERIMENTS", "PROFILES", "BenchProfile", "RunLog", "run_bench", "units_for"]
