"""The paper's experiments Q1-Q8 as graphs of units (``mavp bench q1 ... all``): the profiles,
the unit builders and what each experiment asks for (``units_for``).

Each experiment lists the evaluation (or map-evaluation) units it needs, and so do the early
gate and the demo (``gate_units``, ``demo_units``, with profiles of their own); the cache in
``mavp.eval.units`` shares demos, maps and trained policies between experiments. Running them
and writing the results is ``mavp.eval.bench``; the tables and the report, ``mavp.eval.tables``;
their figures, ``mavp.eval.plots``.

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

from dataclasses import dataclass, field, replace

from mavp.eval.units import Unit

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
# Q4 on the map also perturbs the pose input by multiples of the localisation Sigma the relabel
# estimated (held over each rollout, like a localisation bias), beside the paper's absolute levels
SIGMA_MULTIPLES = (1.0, 2.0, 4.0)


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
    # training steps of a policy family where they differ from ``steps`` (e.g. {"dp": 3000})
    family_steps: dict[str, int] = field(default_factory=dict)
    preset: str = "cpu"
    tasks: tuple[str, ...] = TWO_TASKS  # the policy tasks: their records continue their maps' (record_unit)
    q1_tasks: tuple[str, ...] | None = None  # None: ``tasks``
    q4_tasks: tuple[str, ...] | None = None
    q6_tasks: tuple[str, ...] = ALL_TASKS
    q7_tasks: tuple[str, ...] = TWO_TASKS
    q8_tasks: tuple[str, ...] | None = None
    map_episodes: int = 8  # maps of the policy tasks (``tasks``): relabel, q8 and their q6 rows (0: no map)
    q6_episodes: int = 8  # maps of the tasks q6 alone records (the other four)
    queries: int = 100
    max_duration_s: float | None = None
    eval_workers: int = 0
    # the families whose rollouts query the policy every step and average the overlapping chunks
    # (ACT's temporal ensembling); the others execute their chunks open loop, as in the paper (DP
    # and FM ensembled as well: docs/results/results.md, "DP and FM on bag_packing; temporal
    # ensembling for DP and FM")
    temporal_ensemble: tuple[str, ...] = ("act",)
    map_frame: str = "map"  # "map": the paper's method (module docstring); "ground-truth": the true pose
    odometry: str = "vo"  # Eq. 2-3's local odometry at run time on the map: head stereo VO or "wheel"
    # map-pose-aug's Sigma where there is no localisation to estimate it from (ground-truth frame)
    pose_noise_sigma: tuple[float, float, float] = FIXED_POSE_NOISE_SIGMA
    families: tuple[str, ...] = ("act", "dp", "fm")
    q8_session_trials: int = 5  # the paper's sessions: trials without resetting odometry or alignment
    q8_rollouts: int | None = None  # trials per mode and task (None: rollouts)
    progress: bool = True
    # How units run where the executor's choice (one CPU per unit) does not fit; not keyed.
    # map_threads: COLMAP's threads of a map unit (None: the executor's; -1: all cores);
    # relabel_workers: processes that localise in a map relabel (0: default_workers())
    map_threads: int | None = None
    relabel_workers: int = 1
    no_base_error_control: bool = False  # the gate: also compare with the base error model switched off
    # The policies' images: None trains the CNN with each policy (the presets'); a dict of
    # PretrainConfig fields pretrains one encoder on the map demos of all six tasks (``encoder_unit``)
    # and trains every policy on its frozen, cached features with ``FROZEN_TRAIN_OVERRIDES``.
    encoder: dict | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.map_frame not in ("map", "ground-truth"):
            raise ValueError(f"map_frame must be 'map' or 'ground-truth', got {self.map_frame!r}")
        from mavp.localisation.online import check_odometry

        check_odometry(self.odometry)
        for name, named in (("family_steps", self.family_steps), ("temporal_ensemble", self.temporal_ensemble)):
            unknown = sorted(set(named) - set(self.families))
            if unknown:
                raise ValueError(f"{name} names families {unknown} the profile does not train "
                                 f"(its families: {list(self.families)})")

    def steps_of(self, policy: str) -> int | None:
        """Training steps of ``policy``'s trainings (None: the preset's)."""
        return self.family_steps.get(policy, self.steps)


QUICK_TASKS = ("disassemble_and_deliver",)
# DP and FM train twice ACT's steps in the quick profiles: at 1500 steps their trainings were
# the long tasks' floor (docs/results/results.md, "DP and FM need twice ACT's steps")
QUICK_FAMILY_STEPS = {"dp": 3000, "fm": 3000}
# Training on frozen features: each camera's feature map pooled to 1x2 tokens and no image shift,
# the recipe that learned fastest per CPU-minute in benchmarks/bench_encoder.py
# (docs/results/policy_recipe.md)
FROZEN_TRAIN_OVERRIDES = {"feature_pool": [1, 2], "image_shift_px": 0}
Q5_TASK = "conveyor_picking"  # Q5 (Fig. 9) is the feedback ablation on the conveyor

PROFILES = {
    # Sized so that each experiment fits its 90 minutes on a 2-core host: q1 takes both of
    # Table II's tasks, q4 and q7 take disassemble_and_deliver only (``--tasks`` adds
    # lidded_box_packing back); q6's other four tasks take 4 demos per map. The wall times
    # behind this: docs/results/results.md, "Quick-profile experiments".
    "quick": BenchProfile("quick", episodes=20, steps=1500, rollouts=10, q6_episodes=4, q4_tasks=QUICK_TASKS,
                          q7_tasks=QUICK_TASKS, family_steps=QUICK_FAMILY_STEPS),
    "paper": BenchProfile("paper", episodes=50, steps=None, rollouts=50, preset="paper", q7_tasks=ALL_TASKS,
                          map_episodes=20, q6_episodes=20, queries=152),
    # quick with the frozen-encoder recipe (docs/results/policy_recipe.md); its own cache keys
    "quick-frozen": BenchProfile("quick-frozen", episodes=20, steps=1500, rollouts=10, q6_episodes=4,
                                 q4_tasks=QUICK_TASKS, q7_tasks=QUICK_TASKS, encoder={},
                                 family_steps=QUICK_FAMILY_STEPS),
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


def map_demos(p: BenchProfile, task: str) -> int:
    """How many of ``task``'s first demos its map is built from: ``map_episodes`` for a policy
    task of the profile (``tasks``), ``q6_episodes`` for the tasks only q6 maps (0: no map)."""
    return min(p.map_episodes, p.episodes) if task in p.tasks else p.q6_episodes


def record_unit(p: BenchProfile, task: str, episodes: int | None = None, seed: int = 0,
                sim_params: dict | None = None, what: str = "") -> Unit:
    """``episodes`` demos of ``task`` (episode k has seed ``seed + k``). Records grow in steps:
    the first ``q6_episodes`` (q6's map of a task the policies do not take), the first
    ``map_episodes`` (a policy task's map, the encoder's demos) and all ``episodes``, each
    continuing from a copy of the one below it. So an experiment that needs only a map records
    only its demos, no episode is recorded twice, and a record's key does not depend on which
    tasks the policy experiments take."""
    n = episodes or p.episodes
    deps: tuple[Unit, ...] = ()
    sizes = (p.q6_episodes, min(p.map_episodes, p.episodes)) if p.map_episodes else ()  # no map: one record
    first = max((k for k in sizes if 0 < k < n), default=0)
    if seed == 0 and sim_params is None and first:
        deps = (record_unit(p, task, first),)
        what += f", continuing the x{first} record"
    cfg = {"task": task, "episodes": n, "seed": seed, "sim_params": sim_params or _sim_params(),
           "progress": p.progress}
    from mavp.sim.tasks import get_task

    revision = get_task(task).revision
    if revision:  # revision 0 adds nothing, so the records of unchanged tasks keep their keys
        cfg["task_revision"] = revision
    return Unit("record", cfg, deps, label=f"{task} x{n} demos (seed {seed}){what}")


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
    cfg = {"source": "map", "every_n_frames": 5} | ({"workers": p.relabel_workers} if p.relabel_workers != 1 else {})
    return Unit("relabel", cfg, (rec, m), label=f"{task} relabelled (map)")


def map_unit(p: BenchProfile, task: str, variant: str, rec: Unit | None = None, episodes: int | None = None) -> Unit:
    """A map of ``task``'s first demos: ``map_episodes`` of them for a task the profile records
    policy demos of (``tasks``; the policy record continues this one, see ``record_unit``), so
    q6's ``full`` map is the very map relabelling and q8 localise in; ``q6_episodes`` for the
    others."""
    if rec is None:
        rec = record_unit(p, task, map_demos(p, task))
    episodes = episodes or rec.config["episodes"]
    cfg = {"variant": variant, "progress": p.progress, "episodes": list(range(episodes))}
    if p.map_threads is not None:
        cfg["threads"] = p.map_threads
    if variant == "full":
        return Unit("map", cfg, (rec,), label=f"{task} map ({variant})")
    # an ablation starts from a copy of the full map and redoes only the stages its change
    # invalidates (as benchmarks/bench_mapping.py); the rest is the same computation
    full = map_unit(p, task, "full", rec, episodes)
    return Unit("map", cfg, (rec, full), label=f"{task} map ({variant})")


def encoder_unit(p: BenchProfile) -> Unit:
    """One frozen image encoder for every policy of ``p``, pretrained (``p.encoder``: PretrainConfig
    fields) on the frames of the first ``map_episodes`` demos of each of the six tasks (a policy
    task's map record; for the other tasks, a continuation of their q6 record). The same demos
    whichever tasks the policy experiments take (``with_tasks``), so that ``--tasks`` changes
    neither the encoder nor the trainings of the tasks it shares."""
    n = min(p.map_episodes, p.episodes)
    recs = tuple(record_unit(p, t, n) for t in ALL_TASKS)
    return Unit("encoder", dict(p.encoder or {}) | {"progress": p.progress}, recs,
                label=f"image encoder pretrained on {len(recs)} tasks' map demos")


def train_unit(p: BenchProfile, task: str, variant: str, policy: str = "act", frame: str | None = None,
               sim_params: dict | None = None, labels: Unit | None = None, overrides: dict | None = None) -> Unit:
    """On map labels map-pose-aug takes Sigma from the relabel's estimate of the localisation
    noise (``localisation_noise``); on the true pose, the profile's fixed ``pose_noise_sigma``.
    A variant that reads no map-frame pose (velocity, odometry-pose) sees the same inputs and
    labels in either relabel, so it trains once, on the true-pose relabel's unit.
    ``labels`` (a relabel unit) and ``overrides`` replace those choices (the demo's graph)."""
    from mavp.policy.variants import get_variant

    if get_variant(variant).pose_frame != "map":
        frame = "ground-truth"
    if labels is not None:
        frame = labels.config["source"]
    fixed_sigma = variant == "map-pose-aug" and (frame or p.map_frame) != "map"
    if overrides is None:
        overrides = {"pose_noise_sigma": list(p.pose_noise_sigma)} if fixed_sigma else {}
    what = ((" (map labels)" if (frame or p.map_frame) == "map" else " (true-pose labels)")
            + (" (other sim params)" if sim_params is not None else ""))
    steps = p.steps_of(policy)
    cfg = {"policy": policy, "variant": variant, "preset": p.preset, "steps": steps, "seed": 0,
           "overrides": overrides}
    deps = (labels or relabel_unit(p, task, frame, sim_params),)
    if p.encoder is not None:  # units._train reads the encoder from the last dependency
        cfg = cfg | {"encoder": True, "overrides": FROZEN_TRAIN_OVERRIDES | overrides}
        deps, what = deps + (encoder_unit(p),), what + " (frozen encoder)"
    return Unit("train", cfg, deps, label=f"{policy} {variant} on {task}, {steps or 'preset'} steps{what}")


def eval_unit(p: BenchProfile, task: str, variant: str, policy: str = "act", frame: str | None = None,
              sim_params: dict | None = None, train: Unit | None = None, **settings) -> Unit:
    """``p.rollouts`` rollouts of ``train`` (None: ``train_unit``'s policy of these arguments)."""
    from mavp.eval.rollout import EvalConfig

    # what the cache key holds of EvalConfig's defaults (changing one of them changes the keys)
    cfg = {"task": task, "rollouts": p.rollouts, "seed": EvalConfig.seed, "controller": EvalConfig.controller,
           "pose_noise": EvalConfig.pose_noise, "localisation": EvalConfig.localisation,
           "temporal_ensemble": policy in p.temporal_ensemble,
           "max_duration_s": p.max_duration_s, "workers": p.eval_workers, "progress": p.progress} | settings
    cfg = cfg | run_time_pose(p, variant, frame) | settings
    tag = ", ".join(f"{k}={v}" for k, v in settings.items())
    # the rollouts run with the simulator parameters the demos were recorded with (EvalConfig.sim_params)
    train = train or train_unit(p, task, variant, policy, frame, sim_params)
    return Unit("eval", cfg, (train,), label=train.label + (f" ({tag})" if tag else ""))


def run_time_pose(p: BenchProfile, variant: str, frame: str | None = None) -> dict:
    """The evaluation settings that give a policy trained on map labels its map-frame pose at run
    time: localisation of the head stereo pair in the map, over the profile's odometry (Eq. 2-3).
    Nothing for the true-pose frame, nor for a variant that needs no map-frame pose."""
    from mavp.policy.variants import get_variant

    if (frame or p.map_frame) != "map" or get_variant(variant).pose_frame != "map":
        return {}
    return {"pose_source": "map", "odometry": p.odometry}


def sigma_multiples(p: BenchProfile) -> tuple[float, ...]:
    """Q4's multiples of the localisation Sigma: ``SIGMA_MULTIPLES`` on the map, none on the true
    pose (whose demos carry no localisation estimate)."""
    return SIGMA_MULTIPLES if p.map_frame == "map" else ()


def sigma_noise_unit(p: BenchProfile, task: str, variant: str, multiple: float) -> Unit:
    """Q4: the policy's pose input perturbed by ``multiple`` x the localisation Sigma of its demos,
    one offset held over each rollout."""
    return eval_unit(p, task, variant, pose_noise_scale=multiple, pose_noise_model="held")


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
    if q == "q4":  # the paper's table (noise drawn at every query), the same levels held per rollout, and
        # on the map multiples of the localisation Sigma held per rollout
        tasks, variants = experiment_tasks(p, q), ("map-pose", "map-pose-aug")
        return ([eval_unit(p, t, v, pose_noise=n) for t in tasks for v in variants for n in NOISE_LEVELS]
                + [eval_unit(p, t, v, pose_noise=n, pose_noise_model="held") for t in tasks for v in variants
                   for n in NOISE_LEVELS[1:]]
                + [sigma_noise_unit(p, t, v, k) for t in tasks for v in variants for k in sigma_multiples(p)])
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


# Q1-Q3's controlled comparisons (paper Sec. IV-B): (question, variant a, variant b), a - b
Q1_COMPARISONS = (("Q1", "map-pose-aug", "velocity"), ("Q1", "map-pose", "odometry-pose"),
                  ("Q2", "map-pose", "velocity-with-pose"), ("Q3", "map-pose", "map-pose-no-input"))


# ------------------------------------------------------------------------------ the gate and the demo
# ``mavp bench gate`` and ``mavp demo`` (mavp.eval.gate): one task, two variants, graphs of the
# same units as the experiments above, run by the same runner into OUT/cache.
GATE_TASK = "disassemble_and_deliver"
GATE_VARIANTS = ("velocity", "map-pose")  # the second minus the first is the comparison
DEMO_VARIANTS = ("velocity", "map-pose-aug")

GATE_PROFILES = {
    # the simulator's true pose as the map-frame pose: no map (map_episodes=0: one record unit)
    "quick": BenchProfile("quick", episodes=20, steps=2400, rollouts=30, tasks=(GATE_TASK,), map_episodes=0,
                          map_frame="ground-truth", no_base_error_control=True),
    "tiny": BenchProfile("tiny", episodes=2, steps=20, rollouts=2, tasks=(GATE_TASK,), map_episodes=0,
                         map_frame="ground-truth"),
}
# Sized for 2-core machines without bf16 in hardware (fp32 training): 1500 steps (map-pose-aug
# has nearly converged by then), 12 rollouts per variant, and rollouts end at 35 s where the
# task allows 45 (the demo's successes end well before; a failed rollout would otherwise run
# the full 45). The figures: docs/results/results.md, "Early gate, `mavp demo` and the components".
# The map of the first 8 demos is built alone (all cores) and relabelling localises in
# default_workers() processes. Its demos, map and map labels are the quick bench's units
# (q6_episodes: the quick bench's record steps, ``record_unit``).
_DEMO = dict(episodes=20, steps=1500, rollouts=12, tasks=(GATE_TASK,), max_duration_s=35.0, map_threads=-1,
             relabel_workers=0, q6_episodes=PROFILES["quick"].q6_episodes)
DEMO_PROFILES = {
    "demo": BenchProfile("demo", **_DEMO),
    "tiny": BenchProfile("tiny", episodes=2, steps=4, rollouts=2, tasks=(GATE_TASK,), map_episodes=1,
                         max_duration_s=3.0, map_threads=-1, relabel_workers=0),
    # the demo as it was before the map: the simulator's true pose as the map-frame pose
    "demo-true-pose": BenchProfile("demo-true-pose", **(_DEMO | dict(map_frame="ground-truth", map_episodes=0))),
}


def gate_units(p: BenchProfile) -> dict[str, dict[str, Unit]]:
    """The early gate: ``GATE_VARIANTS`` on the simulator's true pose ("base_error"), and with
    ``no_base_error_control`` the same with the base error model switched off; {setting:
    {variant: its eval unit}}. Each setting's variants train on one relabel of one record."""
    settings = {"base_error": None}
    if p.no_base_error_control:
        settings["no_base_error"] = _sim_params(no_base_error=True)
    return {name: {v: eval_unit(p, GATE_TASK, v, sim_params=params) for v in GATE_VARIANTS}
            for name, params in settings.items()}


def demo_units(p: BenchProfile) -> dict[str, dict[str, Unit]]:
    """``mavp demo``: ``DEMO_VARIANTS``, both trained on the demos relabelled in the profile's
    frame (the map's: velocity, which reads no map-frame pose, beside map-pose-aug, so the two
    train at once) with the fixed pose-input noise Sigma (``pose_noise_sigma``); map-pose-aug
    localises in the map at run time over the profile's odometry. {"demo": {variant: eval unit}}."""
    labels = relabel_unit(p, GATE_TASK)
    sigma = {"pose_noise_sigma": list(p.pose_noise_sigma)}
    return {"demo": {v: eval_unit(p, GATE_TASK, v, train=train_unit(p, GATE_TASK, v, labels=labels, overrides=sigma))
                     for v in DEMO_VARIANTS}}


__all__ = ["DEMO_PROFILES", "EXPERIMENTS", "GATE_PROFILES", "PROFILES", "BenchProfile", "demo_units", "gate_units",
           "units_for"]
