"""Record scripted demonstrations into an episode dataset (``mavp sim record``).

Episodes are simulated and encoded in worker processes (``stage_episode``) and committed by
this process in seed order, so an interrupted recording leaves every committed episode
readable and a rerun with ``resume=True`` continues where it stopped.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavp.data import features as F
from mavp.data.meta import Packing
from mavp.data.staging import StagedEpisode, stage_episode
from mavp.parallel import default_workers

_WORKER_ENV = {}


@dataclass(frozen=True)
class RecordJob:
    task: str
    seed: int
    staging_dir: str
    params: dict


def calibration_dict(env) -> dict:
    """Camera intrinsics, camera-from-link extrinsics (OpenCV axes), the stereo baseline and
    the robot model: everything the mapping and localisation stages need, as on a real robot."""
    cams = {}
    for name, spec in env.camera_specs.items():
        fx, fy, cx, cy = spec.intrinsics()
        cams[name] = {"width": spec.width, "height": spec.height, "model": "PINHOLE",
                      "fx": fx, "fy": fy, "cx": cx, "cy": cy, "parent_link": spec.link,
                      "link_from_cam": spec.link_from_cam().tolist()}
    from mavp.sim.description import STEREO_BASELINE

    return {"schema": "mavp.calibration/1", "cameras": cams,
            "stereo": {"left": F.HEAD_LEFT, "right": F.HEAD_RIGHT, "baseline_m": STEREO_BASELINE},
            "robot": {"urdf": "robot.urdf", "base_link": "base_link", "head_link": "head_link",
                      "state_joints": {"left_arm": env.robot.arm_joint_names("left"),
                                       "right_arm": env.robot.arm_joint_names("right"),
                                       "torso": ["torso_lift", "torso_yaw"],
                                       "grippers": {"left": ["left_finger_a_joint", "left_finger_b_joint"],
                                                    "right": ["right_finger_a_joint", "right_finger_b_joint"]},
                                       "gripper_travel_m": 0.04}},
            "control_hz": env.control_hz}


def simulate_episode(env, seed: int, render: bool = True) -> dict:
    """Play one demonstration and collect its per-frame arrays."""
    from mavp.sim.demonstrator import run_demonstration

    rows: dict[str, list] = {k: [] for k in F.VECTOR_FEATURES}
    images: dict[str, list] = {c: [] for c in env.camera_names} if render else {}
    gt: dict[str, list] = {F.GT_BASE_POSE: [], F.GT_SIM_QPOS: [], F.GT_STEPS_DONE: []}
    times: list[float] = []

    def record(obs, cmd):
        times.append(obs.time)
        rows[F.STATE].append(obs.state)
        rows[F.ODOM_POSE].append(obs.odom_pose)
        for key, value in cmd.as_features().items():
            rows[key].append(value)
        for cam in images:
            images[cam].append(obs.images[cam])
        for key in gt:
            gt[key].append(obs.privileged[key])

    success, _ = run_demonstration(env, seed, record=record)
    return {
        "timestamps": np.asarray(times, np.float64),
        "frames": {k: np.asarray(v, np.float32) for k, v in rows.items()},
        "images": {c: np.stack(v) for c, v in images.items()},
        "ground_truth": {F.GT_BASE_POSE: np.asarray(gt[F.GT_BASE_POSE], np.float64),
                         F.GT_SIM_QPOS: np.asarray(gt[F.GT_SIM_QPOS], np.float64),
                         F.GT_STEPS_DONE: np.asarray(gt[F.GT_STEPS_DONE], np.uint8)},
        "success": bool(success),
        "steps_done": env.steps_done.tolist(),
        "episode_params": env.episode_params,
    }


def _worker_run(job: RecordJob) -> StagedEpisode:
    from mavp.sim.env import SimEnv

    key = (job.task, json.dumps(job.params, sort_keys=True))
    env = _WORKER_ENV.get(key)
    if env is None:
        _WORKER_ENV.clear()
        env = SimEnv(job.task, params=job.params, render=True)
        _WORKER_ENV[key] = env
    ep = simulate_episode(env, job.seed)
    return stage_episode(job.staging_dir, ep["frames"], ep["timestamps"], ep["images"], job.task,
                         ep["success"], ep["ground_truth"],
                         {"seed": job.seed, "steps_done": ep["steps_done"], "steps": [s.name for s in env.task.steps],
                          "episode_params": ep["episode_params"]})


def _init_worker() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")


def check_record_target(out: str | Path, task: str, seed: int, sim_params_hash: str, resume: bool,
                        task_revision: int = 0) -> None:
    """Before any work: ``out`` is writable and new, empty, or (with ``resume``) a recording of
    the same task, seed and simulator parameters; else an error naming the folder or field."""
    from mavp.data import DatasetError
    from mavp.data.layout import INFO_PATH, MAVP_DIR, is_dataset_folder
    from mavp.io_safety import OutputError, claim_output_dir, is_empty_dir

    out = claim_output_dir(out, is_dataset_folder, "mavp dataset (meta/info.json and meta/mavp/)")
    if is_empty_dir(out):
        return
    if not resume:
        raise OutputError(f"{out}: already holds a dataset; continue it with --resume (resume=True), "
                          "or choose a new folder")
    if not (out / INFO_PATH).is_file():
        return  # killed before its first commit: nothing recorded to compare with
    sim_path = out / MAVP_DIR / "sim.json"
    try:
        recorded = json.loads(sim_path.read_text())
        if not isinstance(recorded, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError):
        raise DatasetError(f"{sim_path}: missing or unreadable; {out} is not a simulated recording "
                           "that --resume can continue") from None
    given = {"task": task, "seed": seed, "params_hash": sim_params_hash, "task_revision": task_revision}
    option = {"task": "--task", "seed": "--seed", "params_hash": "--sim-params / --no-base-error",
              "task_revision": "mavp version (the task's demonstration changed since)"}
    recorded = {"task_revision": 0} | recorded  # recordings from before revisions were written
    for key, value in given.items():
        if recorded.get(key) != value:
            raise DatasetError(f"{out}: cannot resume, the recording has {key} {recorded.get(key)!r} "
                               f"({sim_path}) and this call gives {value!r}; resume with the same "
                               f"{option[key]}, or record into a new folder")


def record_dataset(task: str, episodes: int, out: str | Path, seed: int = 0, params: dict | None = None,
                   workers: int | None = None, resume: bool = False, progress: bool = True,
                   packing: Packing | None = None) -> Path:
    """Record ``episodes`` demonstrations of ``task`` into the dataset folder ``out``. Episode
    k uses seed ``seed + k``. With ``resume``, continues after the episodes already there: only
    a recording of the same task, seed and simulator parameters (``meta/mavp/sim.json``).
    ``packing``: how episodes share files (None: one episode per file, or on resume the
    recording's own)."""
    from tqdm import tqdm

    from mavp.data import DatasetWriter
    from mavp.sim.env import SimEnv
    from mavp.sim.params import load_sim_params, params_hash
    from mavp.sim.tasks import get_task

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    params = params if params is not None else load_sim_params()
    check_record_target(out, task, seed, params_hash(params), resume, get_task(task).revision)
    probe = SimEnv(task, params=params, render=False)
    cameras = {name: (spec.height, spec.width) for name, spec in probe.camera_specs.items()}
    sim_meta = {"schema": "mavp.sim/1", "task": task, "params": params, "params_hash": params_hash(params),
                "steps": [{"name": s.name, "description": s.description, "tolerance_m": s.tolerance_m,
                           "tolerance_deg": s.tolerance_deg} for s in probe.task.steps],
                "seed": seed, "qpos_dim": int(probe.model.nq), "task_revision": probe.task.revision}
    writer = DatasetWriter(out, fps=probe.control_hz, cameras=cameras, vector_features=F.VECTOR_FEATURES,
                           mavp_meta={"calibration": calibration_dict(probe), "sim": sim_meta},
                           mavp_files={"robot.urdf": probe.robot.to_urdf()}, append=resume, packing=packing)
    probe.close()
    try:
        done = writer.num_episodes
        jobs = [RecordJob(task, seed + k, str(writer.staging_dir), params) for k in range(done, episodes)]
        workers = workers or default_workers()
        bar = tqdm(total=episodes, initial=done, desc=f"record {task}", unit="ep", disable=not progress)
        ok = 0
        if workers <= 1 or len(jobs) <= 1:
            _init_worker()
            results = map(_worker_run, jobs)
            for staged in results:
                writer.commit(staged)
                ok += staged.success
                bar.update(1)
                bar.set_postfix(success=f"{ok}/{bar.n - done}")
        else:
            from mavp.parallel import worker_pool

            with worker_pool(workers, _init_worker) as pool:
                for staged in pool.imap(_worker_run, jobs):
                    writer.commit(staged)
                    ok += staged.success
                    bar.update(1)
                    bar.set_postfix(success=f"{ok}/{bar.n - done}")
        bar.close()
    finally:
        writer.close()
    return Path(out)
