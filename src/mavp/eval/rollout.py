"""Closed-loop policy evaluation in the simulator (``mavp eval``).

Rollouts start from held-out seeds (default ``HELD_OUT_SEED``, 1000, 1001, ...; demonstrations
are recorded from seed 0 up), run in worker processes on both cores, and report the ``mavp.eval/1``
JSON (docs/contract.md): success with a Wilson 95% interval, per-step success, time-weighted tracking RMSE between
the pose estimate and the active base target, localisation counts and timing.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mavp.deploy.assemble import RuntimeOptions
from mavp.eval.stats import wilson_interval
from mavp.parallel import default_workers

SCHEMA = "mavp.eval/1"
HELD_OUT_SEED = 1000  # the first rollout's seed: demonstrations are recorded from seed 0 up, never this far


@dataclass(frozen=True)
class EvalConfig:
    """A simulated evaluation: the run, the task and its rollouts, and how the run is run, in
    the options and spellings of ``mavp.deploy.assemble.RuntimeOptions`` (the same as ``mavp
    serve``). ``pose_source`` is where a map-frame variant's pose comes from: "ground-truth"
    (the simulator's, simulation only) or "map"; a variant without a map-frame pose reads its
    own (the odometry)."""

    run: str
    task: str = "disassemble_and_deliver"
    rollouts: int = 20
    seed: int = HELD_OUT_SEED
    controller: str = RuntimeOptions.controller
    pose_noise: str = RuntimeOptions.pose_noise
    pose_noise_model: str = RuntimeOptions.pose_noise_model  # "held": one pose-input offset per rollout
    # > 0: pose-input noise of this many times the localisation Sigma the run's demos were
    # relabelled with (their localisation_noise), in place of pose_noise's level
    pose_noise_scale: float = 0.0
    localisation: str = RuntimeOptions.localisation
    odometry: str = RuntimeOptions.odometry
    pose_source: str = "ground-truth"  # map-frame pose: "ground-truth" (simulation only) or "map"
    map: str | None = None  # map folder for pose_source="map" (default: the run's config map.path)
    localise_every: int = RuntimeOptions.localise_every  # control steps between map queries (pose_source="map")
    replan_every: int | None = None  # None: ACT 10, DP / FM their action_steps (24 in the paper)
    temporal_ensemble: bool = False
    ensemble_newest: tuple[str, ...] = ()  # action parts taken from the newest chunk (RuntimeOptions)
    park_hold_m: float = RuntimeOptions.park_hold_m  # > 0: a parked base holds against targets that creep
    workers: int = 0  # 0: mavp.parallel.default_workers()
    max_duration_s: float | None = None
    sim_params: dict | None = None  # None: the simulator parameters of the run's dataset
    video: int = 0  # write an mp4 of the first N rollouts (third person, head, wrists) into OUT/videos
    rerun: int = 0  # write a rerun recording (.rrd) of the first N rollouts into OUT/rerun
    session_trials: int = 1  # >1: sessions of this many trials without resetting the robot (Q8; eval.session)

    def __post_init__(self):
        if self.rollouts < 1:
            raise ValueError(f"rollouts must be >= 1, got {self.rollouts}")
        if self.workers < 0:
            raise ValueError(f"workers must be >= 0 (0: mavp.parallel.default_workers()), got {self.workers}")
        if self.pose_source not in ("ground-truth", "map"):
            raise ValueError(f"pose_source must be 'ground-truth' or 'map', got {self.pose_source!r}")
        if self.session_trials < 1:
            raise ValueError(f"session_trials must be >= 1, got {self.session_trials}")
        if not (math.isfinite(self.pose_noise_scale) and self.pose_noise_scale >= 0):
            raise ValueError(f"pose_noise_scale must be finite and >= 0 (0: off), got {self.pose_noise_scale}")
        if self.pose_noise_scale and self.pose_noise != "none":
            raise ValueError(f"give either a pose_noise level or pose_noise_scale, not both "
                             f"(got {self.pose_noise!r} and {self.pose_noise_scale})")
        # the options the runtime shares with mavp serve: checked there (a list or "base,arm" -> a tuple)
        object.__setattr__(self, "ensemble_newest", self.runtime_options(None).ensemble_newest)

    def runtime_options(self, frame: str | None, pose_noise_sigma=None) -> RuntimeOptions:
        """The runtime's options for a variant whose pose is in ``frame`` (``VariantSpec.pose_frame``);
        ``pose_noise_sigma``: the pose-input noise ``pose_noise_scale`` resolves to (``check_sources``)."""
        return RuntimeOptions(pose_source=self.pose_source if frame == "map" else "auto", odometry=self.odometry,
                              map=self.map, localisation=self.localisation, localise_every=self.localise_every,
                              controller=self.controller, replan_every=self.replan_every,
                              temporal_ensemble=self.temporal_ensemble, ensemble_newest=self.ensemble_newest,
                              pose_noise=self.pose_noise,
                              pose_noise_model=self.pose_noise_model, pose_noise_sigma=pose_noise_sigma,
                              park_hold_m=self.park_hold_m)


def resolve_map(cfg: EvalConfig, run_config: dict) -> str:
    """The map folder a map-localised evaluation uses: ``cfg.map``, else the run's config;
    a missing folder or a checksum that differs from the run's record is a clear error."""
    from mavp.localisation.online import resolve_run_map

    return resolve_run_map(run_config, cfg.map, cfg.run)


def _dataset_sim_params(run_config: dict) -> dict | None:
    from mavp.localisation.online import run_dataset_path

    path = run_dataset_path(run_config)
    if not path:
        return None
    sim = Path(path) / "meta" / "mavp" / "sim.json"
    if not sim.is_file():
        return None
    return json.loads(sim.read_text()).get("params")


# A worker process's policy, pose source and simulator, kept for the next batch of the same
# evaluation (loading them costs seconds per batch with a map localiser). One evaluation at a time.
_SETUP: dict = {}


def _release_setup() -> None:
    if _SETUP:
        _SETUP.pop("value")[3].close()
        _SETUP.clear()


def _setup(cfg: EvalConfig, options: RuntimeOptions) -> tuple:
    key = repr((cfg, options))
    if _SETUP.get("key") != key:
        _release_setup()
        _SETUP["value"] = _make_setup(cfg, options)
        _SETUP["key"] = key
    return _SETUP["value"]


def _make_setup(cfg: EvalConfig, options: RuntimeOptions) -> tuple:
    from mavp.data import features as F
    from mavp.deploy.assemble import assemble
    from mavp.eval.session import StartArea, map_from_world_planar
    from mavp.localisation.online import run_dataset_path
    from mavp.sim.env import SimEnv
    from mavp.sim.params import load_sim_params

    rt = assemble(cfg.run, options)
    policy, source = rt.policy, rt.source
    params = cfg.sim_params or _dataset_sim_params(policy.config) or load_sim_params()
    cameras = list(policy.cameras)
    if cfg.video:
        cameras += [c for c in (F.HEAD_LEFT, F.WRIST_LEFT, F.WRIST_RIGHT) if c not in cameras]
    cameras += [c for c in source.cameras if c not in cameras]
    env = SimEnv(cfg.task, params=params, render=True, cameras=cameras)
    rcfg = rt.config(env.dt)
    max_steps = int((cfg.max_duration_s or env.task.max_duration_s) * env.control_hz)
    sessions = cfg.session_trials > 1
    if sessions:
        area = StartArea.from_dataset(run_dataset_path(policy.config))
    truth_frame = map_from_world_planar(source) if cfg.pose_source == "map" else None
    return policy, source, rcfg, env, max_steps, sessions, area if sessions else None, truth_frame


@dataclass(frozen=True)
class RolloutOutputs:
    """Where a worker writes what ``EvalConfig.video`` and ``EvalConfig.rerun`` ask for (None: nothing)."""

    video_dir: str | None = None
    rerun_dir: str | None = None


def _worker(args) -> list[dict]:
    cfg, options, outputs, seeds = args
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)
    from mavp.control.runtime import PolicyRunner, run_episode
    from mavp.data import features as F
    from mavp.eval.session import drive_back, true_pose_in_map
    from mavp.sim.render import compose_tile, write_mp4

    policy, source, rcfg, env, max_steps, sessions, area, truth_frame = _setup(cfg, options)
    out = []
    for trial, seed in enumerate(seeds):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))
        runner = PolicyRunner(policy, source, rcfg, rng)
        back, pos = None, seed - cfg.seed
        continues = sessions and pos % cfg.session_trials and trial
        if continues and source.session_ended is not None:
            # the session ended in an earlier trial (a local-tracking reset on the initial alignment):
            # its remaining trials fail without running, as in the paper's protocol
            out.append(_not_run(seed, env, pos, cfg.session_trials, source.session_ended))
            continue
        if continues:
            # the next trial of the session: drive back under the session's own estimate, reset the scene
            back = drive_back(env, source, *area.pick(seed))
            back.pop("obs")
            stats = source.take_stats()
            if stats is not None:
                back["localisation"] = stats
            obs = env.reset_scene(seed)
        else:
            obs = env.reset(seed)
        source.keep_session = back is not None  # a new session starts a new alignment
        gt = [obs.privileged[F.GT_BASE_POSE].copy()]
        tiles, third, label = [], None, f"{policy.variant} seed {seed}"
        if outputs.video_dir and seed - cfg.seed < cfg.video:
            import mujoco

            third = mujoco.Renderer(env.model, height=240, width=320)
            tiles.append(compose_tile(env, obs, third, label))
        rec = None
        if outputs.rerun_dir and seed - cfg.seed < cfg.rerun:
            from mavp.eval.recording import RolloutRecording

            rec = RolloutRecording(Path(outputs.rerun_dir) / f"rollout_{seed}.rrd", label, env.dt)
            rec.observe(obs, true_pose_in_map(truth_frame, gt[0]))

        def stop(o, gt=gt, tiles=tiles, third=third, label=label, rec=rec):
            gt.append(o.privileged[F.GT_BASE_POSE].copy())
            if third is not None:
                tiles.append(compose_tile(env, o, third, label))
            if rec is not None:
                rec.observe(o, true_pose_in_map(truth_frame, gt[-1]))
            return bool(o.privileged[F.GT_STEPS_DONE].all()) or source.session_ended is not None

        t_wall = time.perf_counter()
        log = run_episode(env, runner, obs, max_steps, stop=stop)
        t_wall = time.perf_counter() - t_wall
        if third is not None:
            third.close()
            write_mp4(tiles, Path(outputs.video_dir) / f"rollout_{seed}.mp4", env.control_hz)
        if rec is not None:
            rec.finish(log, [true_pose_in_map(truth_frame, g) for g in gt])
        pos_err, yaw_err, est_err = [], [], []
        for k, e in enumerate(log):
            if e.target is not None and e.pose is not None:
                pos_err.append(float(np.hypot(*(e.target[:2] - e.pose[:2]))))
                yaw_err.append(float(abs(math.remainder(e.target[2] - e.pose[2], math.tau))))
            if truth_frame is not None and e.pose is not None:  # SIMULATION ONLY: the estimate against the truth
                est_err.append(float(np.hypot(*(e.pose[:2] - true_pose_in_map(truth_frame, gt[k])[:2]))))
        out.append({
            "seed": int(seed), "success": env.success, "steps_done": env.steps_done.tolist(),
            "steps": len(log), "duration_s": len(log) * env.dt,
            "trajectory": np.asarray(gt).round(4).tolist(),
            "targets": [None if e.target is None else np.round(e.target, 4).tolist() for e in log],
            "pos_sq": float(np.sum(np.square(pos_err))) if pos_err else None,
            "yaw_sq": float(np.sum(np.square(yaw_err))) if yaw_err else None,
            "n_tracked": len(pos_err), "control_hz": env.control_hz,
            "latency_ms": runner.latencies_ms,
            "watchdog_stops": sum(e.watchdog is not None for e in log),
            "wall_s": t_wall,
            "localisation": source.take_stats(),
            "session": pos // cfg.session_trials if sessions else None,
            "trial_in_session": pos % cfg.session_trials if sessions else None,
            "return": back,
            "session_ended": source.session_ended,
            "estimate_error_cm": {"p50": 100 * float(np.median(est_err)), "max": 100 * float(np.max(est_err))}
            if est_err else None,
            "closes": env.closes,  # SIMULATION ONLY: each gripper close against the nearest object (SimEnv)
            "releases": env.releases,  # SIMULATION ONLY: each object let go, against its target
        })
    return out


def _not_run(seed: int, env, pos: int, trials: int, why: str) -> dict:
    """The record of a session's trial that did not run because the session had ended: a failure."""
    return {"seed": int(seed), "success": False, "steps_done": [False] * len(env.steps_done), "steps": 0,
            "duration_s": 0.0, "trajectory": [], "targets": [], "pos_sq": None, "yaw_sq": None, "n_tracked": 0,
            "control_hz": env.control_hz, "latency_ms": [], "watchdog_stops": 0, "wall_s": 0.0,
            "localisation": None, "session": pos // trials, "trial_in_session": pos % trials, "return": None,
            "session_ended": why, "not_run": True, "estimate_error_cm": None}


def check_sources(cfg: EvalConfig, policy) -> RuntimeOptions:
    """The runtime options the rollouts of ``policy`` run with; clear errors, before any worker
    starts, for settings the variant cannot use."""
    from mavp.deploy.assemble import choose_pose_source

    frame = policy.spec.pose_frame
    sigma = None
    if cfg.pose_noise_scale:
        sigma = tuple(cfg.pose_noise_scale * localisation_sigma(policy.config))
    options = cfg.runtime_options(frame, sigma)
    choose_pose_source(policy.spec, options)
    if cfg.session_trials > 1 and frame != "map":
        raise ValueError(f"sessions of trials need a map-frame variant (the base drives back to the demos' "
                         f"map-frame start poses); {policy.variant} has no map-frame pose")
    return options


def localisation_sigma(run_config: dict) -> np.ndarray:
    """(3,) the localisation noise (x m, y m, yaw rad) the run's demos were relabelled with (their
    ``localisation_noise``); a clear error for demos that were not localised in a map."""
    from mavp.data import Dataset
    from mavp.localisation.online import run_dataset_path
    from mavp.policy.augment import PoseNoise

    path = run_dataset_path(run_config)
    if not path or not Path(path).is_dir():
        raise ValueError(f"pose_noise_scale needs the run's dataset (its localisation_noise); {path!r} is not a folder")
    meta = Dataset(path).mavp_meta("localisation_noise")
    if meta is None:
        raise ValueError(f"pose_noise_scale is a multiple of the localisation Sigma, which {path} does not have: its "
                         f"demos were not relabelled by map localisation; use a pose_noise level instead")
    return PoseNoise.from_meta(meta).sigma


EVAL_MARKERS = ("eval.json", "rollouts.json", "eval_config.json")


def is_eval_folder(out: str | Path) -> bool:
    """Whether ``out`` holds an evaluation's output (its markers: ``EVAL_MARKERS``)."""
    from mavp.io_safety import has_any

    return has_any(Path(out), EVAL_MARKERS)


def claim_eval_dir(out_dir: str | Path) -> Path:
    """Before any rollout: ``out_dir`` is writable and new, empty or an evaluation's folder."""
    from mavp.io_safety import claim_output_dir

    return claim_output_dir(out_dir, is_eval_folder, f"evaluation ({', '.join(EVAL_MARKERS)})")


def evaluate(cfg: EvalConfig, out_dir: str | Path | None = None, progress: bool = True) -> dict:
    """Run ``cfg.rollouts`` rollouts; returns the ``mavp.eval/1`` dict (and writes
    ``eval.json``, ``rollouts.json`` and ``trajectories.png`` into ``out_dir``: new, empty or
    an earlier evaluation's folder, checked before any rollout)."""
    from tqdm import tqdm

    from mavp.policy.runtime import load_policy

    if out_dir is not None:
        claim_eval_dir(out_dir)
    policy = load_policy(cfg.run)  # fail early, in this process, on a bad run folder
    outputs = RolloutOutputs()
    if cfg.video:
        if out_dir is None:
            raise ValueError("video needs an output folder")
        outputs = RolloutOutputs(video_dir=str(Path(out_dir) / "videos"))
    if cfg.rerun:
        from mavp.eval.recording import check_available

        if out_dir is None:
            raise ValueError("a rerun recording needs an output folder")
        check_available()
        outputs = RolloutOutputs(video_dir=outputs.video_dir, rerun_dir=str(Path(out_dir) / "rerun"))
    options = check_sources(cfg, policy)
    if cfg.pose_source == "map":
        resolve_map(cfg, policy.config)
    steps = _task_steps(cfg.task)
    seeds = [cfg.seed + i for i in range(cfg.rollouts)]
    workers = cfg.workers or default_workers()
    # a few seeds per task: progress shows, and each worker process loads the policy once per batch
    per = max(1, math.ceil(len(seeds) / (4 * workers)))
    if cfg.session_trials > 1:  # a batch holds whole sessions: one worker runs a session's trials in order
        per = cfg.session_trials * max(1, math.ceil(per / cfg.session_trials))
    batches = [(cfg, options, outputs, seeds[i:i + per]) for i in range(0, len(seeds), per)]
    records: list[dict] = []
    bar = tqdm(total=len(seeds), desc=f"eval {Path(cfg.run).name} on {cfg.task}", unit="rollout", disable=not progress)
    if workers <= 1:
        try:
            for b in batches:
                records += _worker(b)
                bar.update(len(b[3]))
                bar.set_postfix(success=f"{sum(r['success'] for r in records)}/{len(records)}")
        finally:
            _release_setup()
    else:
        from mavp.parallel import worker_pool

        with worker_pool(workers) as pool:
            for res in pool.imap_unordered(_worker, batches):
                records += res
                bar.update(len(res))
                bar.set_postfix(success=f"{sum(r['success'] for r in records)}/{len(records)}")
    bar.close()
    records.sort(key=lambda r: r["seed"])
    result = summarise(cfg, records, steps, policy, options)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "eval.json").write_text(json.dumps(result, indent=2))
        doc = {"schema": "mavp.rollouts/1", "config": asdict(cfg) | asdict(outputs) | {"sim_params": None},
               "rollouts": records}
        (out / "rollouts.json").write_text(json.dumps(doc))
        plot_trajectories({result["variant"]: records}, out / "trajectories.png", cfg.task)
    return result


def _task_steps(task: str) -> list[str]:
    from mavp.sim.tasks import get_task

    return [s.name for s in get_task(task).steps]


def summarise(cfg: EvalConfig, records: list[dict], steps: list[str], policy, options: RuntimeOptions) -> dict:
    n = len(records)
    succ = sum(int(r["success"]) for r in records)
    lat = np.concatenate([r["latency_ms"] for r in records]) if records else np.zeros(0)
    tracked = sum(r["n_tracked"] for r in records)
    pos_rmse = yaw_rmse = None
    if tracked:
        pos_rmse = 100 * math.sqrt(sum(r["pos_sq"] or 0.0 for r in records) / tracked)
        yaw_rmse = math.degrees(math.sqrt(sum(r["yaw_sq"] or 0.0 for r in records) / tracked))
    return {
        "schema": SCHEMA, "run": str(cfg.run), "task": cfg.task, "policy": policy.policy,
        "variant": policy.variant, "controller": cfg.controller if policy.spec.base_is_pose else "none",
        "localisation_mode": cfg.localisation, "pose_noise": cfg.pose_noise,
        "pose_noise_model": cfg.pose_noise_model, "pose_noise_scale": cfg.pose_noise_scale,
        "pose_noise_sigma": options.pose_noise_sigma, "odometry": cfg.odometry,
        "pose_source": cfg.pose_source,
        "rollouts": n, "successes": succ, "success_rate": succ / n if n else 0.0,
        "success_ci95": list(wilson_interval(succ, n)), "ci_method": "wilson",
        "per_step_success": {name: float(np.mean([r["steps_done"][k] for r in records]))
                             for k, name in enumerate(steps)},
        "position_rmse_cm": pos_rmse, "yaw_rmse_deg": yaw_rmse,
        "localisation": _localisation_summary(cfg, records),
        "timing": {"control_hz": float(records[0]["control_hz"]) if records else None,
                   "policy_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
                   "policy_ms_p95": float(np.percentile(lat, 95)) if lat.size else None,
                   # control steps per wall-clock second the loop achieved (simulation + rendering included)
                   "achieved_hz_p50": float(np.median([r["steps"] / r["wall_s"] for r in records if r.get("wall_s")]))
                   if any(r.get("wall_s") for r in records) else None},
        "mean_duration_s": float(np.mean([r["duration_s"] for r in records])) if records else None,
        "watchdog_stops": int(sum(r.get("watchdog_stops", 0) for r in records)),
        "estimate_error_cm_p50": _median([r["estimate_error_cm"]["p50"] for r in records
                                          if r.get("estimate_error_cm")]),
        "sessions": _session_summary(cfg, records),
        "seeds": [r["seed"] for r in records],
    }


def _median(values) -> float | None:
    return float(np.median(values)) if len(values) else None


def _session_summary(cfg: EvalConfig, records: list[dict]) -> dict | None:
    """Per position in the session (trial 1, 2, ...): success, and (simulation only, map pose
    source) the median estimate error against the truth; how the drives back went."""
    if cfg.session_trials <= 1:
        return None
    by_pos: dict[int, list[dict]] = {}
    for r in records:
        by_pos.setdefault(int(r["trial_in_session"]), []).append(r)
    backs = [r["return"] for r in records if r.get("return")]
    return {"trials_per_session": cfg.session_trials,
            "sessions": len({r["session"] for r in records}),
            "success_by_trial": [float(np.mean([x["success"] for x in by_pos[k]])) for k in sorted(by_pos)],
            "estimate_error_cm_p50_by_trial": [_median([x["estimate_error_cm"]["p50"] for x in by_pos[k]
                                                        if x.get("estimate_error_cm")]) for k in sorted(by_pos)],
            "returns": len(backs), "returns_reached": int(sum(b["reached"] for b in backs)),
            # sessions a local-tracking reset ended (initial alignment), and the trials that then did not run
            "ended_early": len({r["session"] for r in records if r.get("session_ended")}),
            "trials_not_run": int(sum(bool(r.get("not_run")) for r in records)),
            "return_duration_s_p50": _median([b["duration_s"] for b in backs])}


def _localisation_summary(cfg: EvalConfig, records: list[dict]) -> dict:
    locs = [r["localisation"] for r in records if r.get("localisation")]
    out = {"accepted": int(sum(x["accepted"] for x in locs)), "rejected": int(sum(x["rejected"] for x in locs)),
           "source": cfg.pose_source}
    if locs:
        out["queries"] = int(sum(x["queries"] for x in locs))
        if cfg.odometry == "vo":
            out["vo_frames"] = int(sum(x.get("vo_frames", 0) for x in locs))
            out["vo_lost"] = int(sum(x.get("vo_lost", 0) for x in locs))
        p50 = [x["latency_ms_p50"] for x in locs if x["latency_ms_p50"] is not None]
        out["latency_ms_p50"] = float(np.median(p50)) if p50 else None
    return out


def plot_trajectories(groups: dict[str, list[dict]], path: str | Path, task: str | None = None) -> None:
    """Top-down base trajectories (true poses), one panel per group; green = success."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # shared axes: panels compare at a glance
    fig, axes = plt.subplots(1, len(groups), figsize=(4.6 * len(groups), 4.8), squeeze=False, sharex=True,
                             sharey=True)
    for ax, (name, records) in zip(axes[0], groups.items(), strict=True):
        for r in records:
            tr = np.asarray(r["trajectory"])
            if not len(tr):  # a trial that did not run (its session had ended)
                continue
            colour = "tab:green" if r["success"] else "tab:red"
            ax.plot(tr[:, 0], tr[:, 1], color=colour, lw=0.9, alpha=0.7)
            ax.plot(tr[0, 0], tr[0, 1], "o", color="k", ms=2)
            ax.plot(tr[-1, 0], tr[-1, 1], "x", color=colour, ms=4)
        s = sum(r["success"] for r in records)
        ax.set_title(f"{name}\n{s}/{len(records)} succeeded", fontsize=10)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
    if task:
        fig.suptitle(f"base trajectories, {task}\n(green: success, red: failure)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
