"""Units of experiment work and the cache that stores them (``mavp bench``, its gate, ``mavp demo``).

An experiment is a graph of units: record demonstrations -> (build a map) -> relabel -> train
-> evaluate. A unit is identified by its stage, the version of the code that makes that stage,
its configuration and the keys of the units it depends on; the sha256 of those is its key, and
its output lives in ``CACHE/<stage>/<key>/``. Work several experiments share (the same demos,
map or policy) is therefore computed once. A unit is complete when its ``unit.json`` exists;
that file is written last, so an interrupted unit is resumed (recording and training continue
where they stopped) or redone (the other stages) on the next run.

Executors: ``local`` runs the units in dependency order on this machine (trainings two at a
time with one torch thread each, the 2-core rule of docs/platform_notes.md); ``ray`` runs each unit as a
Ray task (a local Ray instance, or a cluster by address) once its dependencies are done, as many
at once as there are CPUs, longest remaining chain first. Both produce the same files.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass, field
from pathlib import Path

# Bump a stage's version whenever its code changes what it produces (cached units of the old
# version are then recomputed rather than reused).
STAGE_VERSIONS = {
    "record": 3,   # 2: disassemble_and_deliver hovers lower and settles before each grasp closes
    #                3: dataset format 2 (one action feature with names, float32 timestamps, LeRobot stats)
    "relabel": 3,  # 2: query-time moving masks take the camera's motion from the stereo VO (maps with them on)
    #                3: a query view keeps its 640 strongest keypoints (LocaliserConfig.max_keypoints)
    "map": 7,      # 2: dynamic masks: odometry overrules an ego-motion it rules out; moving landmarks deleted
    #                3: bundle adjustment again after the moving landmarks go
    #                4: dynamic masks take the camera's motion from the stereo VO where it tracked
    #                5: frames the wheel odometry contradicts are re-seated or dropped; verification seeded
    #                6: no re-seat tried after 3 that failed (a broken model's outliers are dropped)
    #                7: frames left out after the checks: the mapper continued from the checked model
    "train": 6,    # 2: dropout masks from FastDropout (the same law, another random stream)
    #                3: the cpu preset trains ACT at lr 3e-4 (was 1e-4)
    #                4: ... and DP and FM (were 1e-4)
    #                5: cpu DP and FM autocast to bf16 where the CPU has it (were fp32)
    #                6: DP and FM train their attention through the explicit softmax on a CPU
    "encoder": 1,  # a frozen image encoder pretrained on the demos (policy/pretrain.py)
    "eval": 4,     # 2: integral base feedback, watchdogs; 3: feedforward under temporal ensembling
    #                4: on the map, the run-time localiser as relabel's 3
    "map_eval": 3,  # 2, 3: as relabel's
}


# Settings that change how a unit runs but not what it produces: progress output, worker
# processes, and ``threads`` (a stage's threads where its builder fixes them, in place of the
# executor's choice).
NOT_KEYED = ("progress", "workers", "threads")


class UnitError(RuntimeError):
    """A unit failed; the message names it and where its partial output is."""


@dataclass(frozen=True)
class Unit:
    """One piece of work. ``config`` must be JSON-serialisable; ``deps`` are its inputs."""

    stage: str
    config: dict
    deps: tuple[Unit, ...] = ()
    label: str = ""  # human-readable, not part of the key

    def __post_init__(self):
        if self.stage not in STAGES:
            raise ValueError(f"unknown stage {self.stage!r}; one of {sorted(STAGES)}")
        json.dumps(self.config, sort_keys=True)  # fail early on a config that cannot be keyed

    @property
    def key(self) -> str:
        config = {k: v for k, v in self.config.items() if k not in NOT_KEYED}
        doc = {"stage": self.stage, "version": STAGE_VERSIONS[self.stage], "config": config,
               "deps": [d.key for d in self.deps]}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]

    def __hash__(self) -> int:
        return hash(self.key)

    def __eq__(self, other) -> bool:
        return isinstance(other, Unit) and other.key == self.key


@dataclass
class Cache:
    root: Path

    def __post_init__(self):
        self.root = Path(self.root)

    def path(self, unit: Unit) -> Path:
        return self.root / unit.stage / unit.key

    def done(self, unit: Unit) -> bool:
        return (self.path(unit) / "unit.json").is_file()

    def record(self, unit: Unit) -> dict:
        return json.loads((self.path(unit) / "unit.json").read_text())


@dataclass
class RunLog:
    """What ran and what came from the cache (for the manifest)."""

    entries: list[dict] = field(default_factory=list)

    def add(self, unit: Unit, cached: bool, wall_s: float) -> None:
        self.entries.append({"stage": unit.stage, "key": unit.key, "label": unit.label, "cached": cached,
                             "wall_s": round(wall_s, 2)})


# ------------------------------------------------------------------------------ stages
def _record(cfg: dict, deps: list[Path], out: Path, threads: int) -> None:
    from mavp.sim.record import record_dataset

    if deps and not out.exists():
        # a record of the same demos' first episodes (episode k has seed seed + k in both): start
        # from a copy of it, made under another name first so that an interrupted copy is redone
        part = out.with_name(out.name + ".copying")
        if part.exists():
            shutil.rmtree(part)
        shutil.copytree(deps[0], part, ignore=shutil.ignore_patterns("unit.json"))
        part.rename(out)
    record_dataset(cfg["task"], cfg["episodes"], out, seed=cfg.get("seed", 0), params=cfg.get("sim_params"),
                   resume=out.exists(), progress=cfg.get("progress", True))


def _relabel(cfg: dict, deps: list[Path], out: Path, threads: int) -> None:
    if out.exists():
        shutil.rmtree(out)
    if cfg["source"] == "ground-truth":
        from mavp.localisation.relabel import relabel_ground_truth

        relabel_ground_truth(deps[0], out)
    elif cfg["source"] == "map":
        from mavp.localisation.relabel import RelabelConfig, relabel_with_map
        from mavp.parallel import default_workers

        # worker processes that localise (0: default_workers(); 1 where the builder says nothing)
        workers = int(cfg.get("workers", 1)) or default_workers()
        relabel_with_map(deps[0], deps[1] / "map", out,
                         config=RelabelConfig(every_n_frames=int(cfg.get("every_n_frames", 1))), workers=workers)
    else:
        raise ValueError(f"unknown relabel source {cfg['source']!r}")


def _map(cfg: dict, deps: list[Path], out: Path, threads: int) -> None:
    from mavp.mapping import build_map

    if out.exists():
        shutil.rmtree(out)
    from mavp.mapping.config import MapConfig

    # COLMAP on the unit's own CPU: with -1 (all cores) beside another unit, the mapper spends
    # more CPU seconds on the reconstruction, not fewer (docs/results/mapping_history.md, "Map stage version 4").
    # A builder that runs the map alone (the demo) sets ``threads`` (-1: all cores).
    config = MapConfig(episodes=tuple(cfg["episodes"]) if cfg.get("episodes") else None,
                       num_threads=int(cfg.get("threads", threads)))
    if len(deps) > 1:  # an ablation variant: start from the full map's folder (its stages are reused)
        shutil.copytree(deps[1] / "map", out / "map")
    build_map(deps[0], out / "map", variant=cfg.get("variant", "full"), config=config,
              progress=cfg.get("progress", True))
    from mavp.mapping import load_map

    q = load_map(out / "map").quality
    _log(f"map: {q['registered_images']}/{q['selected_images']} images registered, {q['points']} points, "
         f"{'complete' if q['complete'] else 'INCOMPLETE'}")
    if not q["complete"]:
        _log(f"WARNING: the {cfg.get('variant', 'full')} map in {out} is INCOMPLETE ({q['registered_images']}/"
             f"{q['selected_images']} images registered); what uses it goes on, and its table or report says so")


def _encoder(cfg: dict, deps: list[Path], out: Path, threads: int) -> None:
    """Pretrain a frozen image encoder on the frames of every dependency (demo datasets);
    config: ``PretrainConfig`` fields. Writes ``encoder.safetensors`` (+ .json)."""
    from mavp.policy.pretrain import PretrainConfig, pretrain_encoder

    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items() if k not in NOT_KEYED}
    pretrain_encoder(list(deps), out / "encoder.safetensors",
                     PretrainConfig(**fields, num_threads=threads, progress=bool(cfg.get("progress", True))))


def _train(cfg: dict, deps: list[Path], out: Path, threads: int) -> None:
    from mavp.policy.train import train_policy

    overrides = dict(cfg.get("overrides") or {}) | {"num_threads": threads, "progress": False}
    if cfg.get("encoder"):  # the last dependency is an encoder unit: train on its cached features
        overrides |= {"encoder.frozen": str(deps[-1] / "encoder.safetensors"),
                      "feature_cache": str(deps[-1] / "features")}
    t0 = time.time()
    train_policy(deps[0], out / "run", policy=cfg["policy"], variant=cfg["variant"], preset=cfg.get("preset", "cpu"),
                 steps=cfg.get("steps"), seed=cfg.get("seed", 0), overrides=overrides)
    (out / "train_time.json").write_text(json.dumps({"wall_s": time.time() - t0, "threads": threads}))


def _eval(cfg: dict, deps: list[Path], out: Path, threads: int) -> None:
    from mavp.eval.rollout import EvalConfig, evaluate

    fields = {k: v for k, v in cfg.items() if k not in ("progress",)}
    evaluate(EvalConfig(run=str(deps[0] / "run"), **fields), out_dir=out, progress=cfg.get("progress", True))


def _map_eval(cfg: dict, deps: list[Path], out: Path, threads: int) -> None:
    from mavp.localisation.evaluate import evaluate_localisation

    # deps: map, queries, then (with the flags) wrong-scene queries and the map's own demos
    wrong = deps[2] if cfg.get("wrong_scene") else None
    res = evaluate_localisation(deps[0] / "map", deps[1], queries=cfg["queries"], seed=cfg.get("seed", 0),
                                wrong_scene=wrong)
    if cfg.get("reference_poses") or cfg.get("masks"):
        from mavp.data import Dataset
        from mavp.eval.segmentation import evaluate_masks
        from mavp.mapping import evaluate_reference_poses, load_map

        demos = Dataset(deps[-1])
        m = load_map(deps[0] / "map")
        if cfg.get("reference_poses"):  # SIMULATION ONLY
            res["reference_poses"] = evaluate_reference_poses(m, demos)
        if cfg.get("masks"):  # SIMULATION ONLY
            t0 = time.time()
            res["masks"] = evaluate_masks(m, demos) | {"seconds": round(time.time() - t0, 1)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "map_eval.json").write_text(json.dumps(res, indent=2))


STAGES: dict[str, Callable[[dict, list[Path], Path, int], None]] = {
    "record": _record, "relabel": _relabel, "map": _map, "train": _train, "eval": _eval, "map_eval": _map_eval,
    "encoder": _encoder,
}


def run_unit(unit: Unit, cache: Cache, threads: int = 1) -> tuple[bool, float]:
    """Make ``unit`` (its dependencies must be complete). Returns (was cached, wall s)."""
    if cache.done(unit):
        return True, float(cache.record(unit).get("wall_s", 0.0))
    for d in unit.deps:
        if not cache.done(d):
            raise UnitError(f"{unit.stage} {unit.label or unit.key}: dependency {d.stage} {d.key} is not complete")
    out = cache.path(unit)
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    try:
        STAGES[unit.stage](unit.config, [cache.path(d) for d in unit.deps], out, threads)
    except Exception as exc:
        raise UnitError(f"{unit.stage} {unit.label or unit.key} failed ({type(exc).__name__}: {exc}); "
                        f"its partial output is kept in {out} and resumed or redone on the next run") from exc
    wall = time.time() - t0
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "unit.json.tmp"
    tmp.write_text(json.dumps({"stage": unit.stage, "key": unit.key, "version": STAGE_VERSIONS[unit.stage],
                               "config": unit.config, "deps": [d.key for d in unit.deps], "label": unit.label,
                               "wall_s": wall, "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}, indent=2))
    tmp.replace(out / "unit.json")
    return False, wall


def closure(units: Iterable[Unit]) -> list[Unit]:
    """Every unit needed for ``units``, dependencies first, each once."""
    order: list[Unit] = []
    seen: set[str] = set()

    def visit(u: Unit) -> None:
        if u.key in seen:
            return
        for d in u.deps:
            visit(d)
        seen.add(u.key)
        order.append(u)

    for u in units:
        visit(u)
    return order


def estimated_seconds(unit: Unit) -> float:
    """Rough seconds that ``unit`` takes on one core here (measured orders of magnitude, quick
    profile). Used only to order work: the longest chains start first."""
    c = unit.config
    if unit.stage == "record":
        done = int(unit.deps[0].config["episodes"]) if unit.deps else 0
        return 30.0 * max(int(c["episodes"]) - done, 1)
    if unit.stage == "map":  # per demo; an ablation reuses the full map's masks
        per_demo = {"full": 60.0, "no-arm-mask": 120.0, "nn-matching": 45.0, "no-temporal": 25.0,
                    "temporal-only": 10.0}
        return per_demo.get(c.get("variant", "full"), 60.0) * max(len(c.get("episodes") or ()), 1)
    if unit.stage == "map_eval":
        return 0.3 * int(c.get("queries", 100)) * (2 if c.get("wrong_scene") else 1)
    if unit.stage == "train":
        return 0.3 * int(c.get("steps") or 20000)
    if unit.stage == "encoder":
        return 0.8 * int(c.get("steps") or 1500)
    if unit.stage == "eval":
        return 20.0 * int(c.get("rollouts", 10))
    return 60.0


def critical_path_s(todo: list[Unit], done: Collection[str] = ()) -> dict[str, float]:
    """For each unit of ``todo`` (dependencies first, as ``closure`` gives them), the estimated
    seconds from its start to the end of the longest chain of units that wait on it; units in
    ``done`` cost nothing."""
    children: dict[str, list[Unit]] = {u.key: [] for u in todo}
    for u in todo:
        for d in u.deps:
            children.setdefault(d.key, []).append(u)
    level: dict[str, float] = {}
    for u in reversed(todo):
        own = 0.0 if u.key in done else estimated_seconds(u)
        level[u.key] = own + max((level[c.key] for c in children[u.key]), default=0.0)
    return level


def _log(msg: str) -> None:
    print(f"[mavp {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _train_job(args) -> tuple[bool, float]:
    unit, root = args
    return run_unit(unit, Cache(root), threads=1)


def run_local(units: Iterable[Unit], cache: Cache, log: RunLog | None = None, parallel_trainings: int = 2) -> RunLog:
    """Make every unit in dependency order; ready trainings run ``parallel_trainings`` at a time.
    While fewer trainings than that are ready, the other ready units go first (a record or a
    relabel that another training waits on), so that trainings start together."""
    from mavp.parallel import worker_pool

    log = log or RunLog()
    todo = closure(units)
    done: set[str] = {u.key for u in todo if cache.done(u)}
    for u in todo:
        if u.key in done:
            log.add(u, True, float(cache.record(u).get("wall_s", 0.0)))
    pending = [u for u in todo if u.key not in done]
    while pending:
        ready = [u for u in pending if all(d.key in done for d in u.deps)]
        trainings = [u for u in ready if u.stage == "train"][:parallel_trainings]
        others = [u for u in ready if u.stage != "train"]
        if len(trainings) < parallel_trainings and others:
            trainings = []
            ready = others
        if len(trainings) > 1:
            _log(f"training {', '.join(u.label or u.key for u in trainings)} in parallel (1 thread each)")
            with worker_pool(len(trainings)) as pool:
                results = pool.map(_train_job, [(u, str(cache.root)) for u in trainings])
            batch = list(zip(trainings, results, strict=True))
        else:
            u = ready[0]
            _log(f"{u.stage}: {u.label or u.key}")
            batch = [(u, run_unit(u, cache, threads=2 if u.stage == "train" else 1))]
        for u, (cached, wall) in batch:
            log.add(u, cached, wall)
            done.add(u.key)
            pending.remove(u)
            _log(f"{len(done)}/{len(todo)} done: {u.stage} {u.label or u.key} ({wall / 60:.1f} min)")
    return log


def run_ray(units: Iterable[Unit], cache: Cache, log: RunLog | None = None, address: str | None = None,
            num_cpus: int | None = None) -> RunLog:
    """Make every unit as a Ray task (one CPU each) on a local Ray instance or the cluster at
    ``address``. Units start when their dependencies are done, as many at a time as the cluster
    has CPUs, the unit heading the longest remaining chain of work first (``critical_path_s``): a
    long chain that started last would otherwise leave the other CPUs idle at the end. An
    evaluation unit's rollouts run in the evaluation's own worker processes inside its task."""
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - ray is a dev dependency
        raise RuntimeError("--executor ray needs the 'ray' package: pip install 'ray[default]'") from exc

    log = log or RunLog()
    todo = closure(units)
    results: dict[str, tuple[bool, float]] = {}
    for u in todo:
        if cache.done(u):
            results[u.key] = (True, float(cache.record(u).get("wall_s", 0.0)))
    done = set(results)
    priority = critical_path_s(todo, done)
    pending = [u for u in todo if u.key not in done]
    started_here = not ray.is_initialized()
    if started_here and pending:
        ray.init(address=address, num_cpus=None if address else num_cpus, include_dashboard=False,
                 log_to_driver=False, ignore_reinit_error=True)
    try:
        if pending:
            @ray.remote(num_cpus=1)
            def _task(unit: Unit, root: str):
                import os

                os.environ.setdefault("MUJOCO_GL", "egl")
                return run_unit(unit, Cache(root), threads=1)

            slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
            running: dict[object, Unit] = {}
            while pending or running:
                ready = sorted((u for u in pending if all(d.key in done for d in u.deps)),
                               key=lambda u: -priority[u.key])
                for u in ready[:max(slots - len(running), 0)]:
                    pending.remove(u)
                    running[_task.remote(u, str(cache.root))] = u
                    _log(f"start: {u.stage} {u.label or u.key}")
                finished, _ = ray.wait(list(running), num_returns=1)
                for ref in finished:
                    u = running.pop(ref)
                    results[u.key] = cached, wall = ray.get(ref)
                    done.add(u.key)
                    _log(f"{len(done)}/{len(todo)} done: {u.stage} {u.label or u.key} ({wall / 60:.1f} min)")
        for u in todo:
            log.add(u, *results[u.key])
    finally:
        if started_here and ray.is_initialized():
            ray.shutdown()
    return log
