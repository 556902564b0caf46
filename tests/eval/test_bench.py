"""``mavp bench``: unit keys, the cache (reuse, resume after a failure), and a tiny bench end to
end — locally and through a local Ray instance with two CPUs, which must give the same cells."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from mavp.eval import units as U
from mavp.eval.bench import run_bench
from mavp.eval.experiments import PROFILES, units_for, with_tasks


def test_keys_follow_config_deps_and_stage_version(monkeypatch):
    a = U.Unit("record", {"task": "t", "episodes": 2, "progress": True})
    assert a.key == U.Unit("record", {"task": "t", "episodes": 2, "progress": False}).key  # progress is not keyed
    assert a.key != U.Unit("record", {"task": "t", "episodes": 3}).key
    b = U.Unit("relabel", {"source": "ground-truth"}, (a,))
    b2 = U.Unit("relabel", {"source": "ground-truth"}, (U.Unit("record", {"task": "u", "episodes": 2}),))
    assert b.key != b2.key
    before = b.key
    monkeypatch.setitem(U.STAGE_VERSIONS, "relabel", U.STAGE_VERSIONS["relabel"] + 1)
    assert b.key != before
    with pytest.raises(ValueError, match="unknown stage"):
        U.Unit("nope", {})
    with pytest.raises(TypeError):
        U.Unit("record", {"bad": object()})


def test_a_task_revision_keys_that_tasks_records_only(monkeypatch):
    """``Task.revision`` enters the record units of its task (revision 0 adds nothing), so a
    changed demonstration is recorded anew and no other task's cache is touched."""
    from mavp.eval.experiments import record_unit
    from mavp.sim.tasks.lidded_box_packing import LiddedBoxPacking

    p = PROFILES["quick"]
    dd, lbp = record_unit(p, "disassemble_and_deliver"), record_unit(p, "lidded_box_packing")
    assert "task_revision" not in dd.config and lbp.config["task_revision"] == LiddedBoxPacking.revision >= 1
    assert all(d.config["task_revision"] == LiddedBoxPacking.revision for d in lbp.deps)
    monkeypatch.setattr(LiddedBoxPacking, "revision", LiddedBoxPacking.revision + 1)
    assert record_unit(p, "lidded_box_packing").key != lbp.key
    assert record_unit(p, "disassemble_and_deliver").key == dd.key


def test_shared_units_are_made_once():
    p = PROFILES["tiny"]
    us = U.closure(units_for("q1", p))
    stages = [u.stage for u in us]
    assert stages.count("record") == 1 and stages.count("map") == 1
    assert stages.count("relabel") == 2  # the true pose the policies train on; the map's, for Fig. 5
    assert stages.count("train") == 6 and stages.count("eval") == 6
    q4 = U.closure(units_for("q4", p))
    assert {u.key for u in q4 if u.stage == "train"} <= {u.key for u in us if u.stage == "train"}


def test_quick_runs_q1_on_both_tasks_q4_q7_on_dd_and_tasks_adds_lbp_without_changing_its_units():
    quick = PROFILES["quick"]
    dd, lbp = "disassemble_and_deliver", "lidded_box_packing"
    q1 = units_for("q1", quick)
    assert [u.config["task"] for u in q1 if u.stage == "eval"] == [dd] * 6 + [lbp] * 6 + [dd, lbp]  # + controls
    for q in ("q4", "q7"):
        assert {u.config["task"] for u in units_for(q, quick) if u.stage == "eval"} == {dd}
    assert {u.config["task"] for u in units_for("q8", quick)} == {dd, lbp}
    both = with_tasks(quick, f"{dd}, {lbp}")
    assert both.tasks == quick.tasks  # the policy tasks' records and maps are keyed as before
    assert {u.key for u in units_for("q1", both)} == {u.key for u in q1}
    assert {u.key for u in units_for("q4", quick)} < {u.key for u in units_for("q4", both)}
    assert {u.key for u in units_for("q8", quick)} == {u.key for u in units_for("q8", both)}
    # a task outside the profile's policy tasks becomes one (its record continues its map's)
    bag = with_tasks(quick, ["bag_packing"])
    assert "bag_packing" in bag.tasks and {u.config["task"] for u in units_for("q7", bag)} == {"bag_packing"}
    rec = [u for u in U.closure(units_for("q1", bag)) if u.stage == "record"]
    assert sorted(u.config["episodes"] for u in rec) == [quick.q6_episodes, quick.map_episodes, quick.episodes]
    for bad in ("", "nope", [dd, "nope"]):
        with pytest.raises(ValueError, match="task"):
            with_tasks(quick, bad)
    with pytest.raises(ValueError, match="profile"):
        run_bench("q1", "/nonexistent", profile="quik")


def test_quick_trains_dp_and_fm_for_their_own_steps_and_says_so():
    from dataclasses import replace

    from mavp.eval.experiments import BenchProfile
    from mavp.eval.tables import _header

    quick = PROFILES["quick"]
    trains = {u.config["policy"]: u for u in U.closure(units_for("q7", quick)) if u.stage == "train"}
    assert {f: u.config["steps"] for f, u in trains.items()} == {"act": quick.steps, **quick.family_steps}
    assert "3000 steps" in trains["dp"].label and f"{quick.steps} steps" in trains["act"].label
    # q1's ACT cells are the same units whatever DP and FM train for
    same = replace(quick, family_steps={})
    assert {u.key for u in units_for("q1", quick)} == {u.key for u in units_for("q1", same)}
    assert "1500 training steps (DP 3000, FM 3000)" in _header("q7", quick, "x")[2]
    assert "(DP" not in _header("q7", same, "x")[2]
    with pytest.raises(ValueError, match="family_steps names families"):
        BenchProfile("x", episodes=1, steps=1, rollouts=1, families=("act",), family_steps={"dp": 2})


def test_bench_ensembles_the_rollouts_of_the_families_it_names_and_says_so():
    from dataclasses import replace

    from mavp.eval.experiments import BenchProfile
    from mavp.eval.tables import _header

    def ensembled(p):
        return {u.deps[0].config["policy"]: u.config["temporal_ensemble"] for u in units_for("q7", p)
                if u.stage == "eval" and u.deps[0].config["variant"] == "map-pose-aug"}

    quick = PROFILES["quick"]
    assert ensembled(quick) == ensembled(PROFILES["paper"]) == {"act": True, "dp": False, "fm": False}
    # naming FM changes FM's evaluations only; ACT's and DP's cells keep their keys
    with_fm = replace(quick, temporal_ensemble=("act", "fm"))
    assert ensembled(with_fm) == {"act": True, "dp": False, "fm": True}
    changed = {u.deps[0].config["policy"] for u, v in zip(units_for("q7", quick), units_for("q7", with_fm), strict=True)
               if u.key != v.key}
    assert changed == {"fm"}
    assert "(ACT temporally ensembled, DP and FM on their open-loop chunks)" in _header("q7", quick, "x")[2]
    assert "(ACT and FM temporally ensembled, DP on its open-loop chunks)" in _header("q7", with_fm, "x")[2]
    with pytest.raises(ValueError, match="temporal_ensemble names families"):
        BenchProfile("x", episodes=1, steps=1, rollouts=1, families=("act",), temporal_ensemble=("fm",))


def test_quick_puts_the_map_in_the_loop_with_the_true_pose_as_a_control():
    """The quick profile is the paper's method: map-frame variants train on map-localised labels
    (map-pose-aug with Sigma from that localisation) and localise in the map at run time over
    the head stereo VO; q1 adds map-pose-aug on the true pose as a control, the very cell of the
    true-pose profile; variants that read no map-frame pose train once, on either profile."""
    from dataclasses import replace

    from mavp.eval.experiments import run_time_pose

    quick = PROFILES["quick"]
    gt = replace(quick, map_frame="ground-truth")
    assert quick.map_frame == "map" and quick.odometry == "vo" and PROFILES["paper"].map_frame == "map"
    q1 = [u for u in units_for("q1", quick) if u.stage == "eval"]
    by_variant = {u.deps[0].config["variant"]: u for u in q1[:6]}
    for v in ("map-pose", "map-pose-aug", "velocity-with-pose", "map-pose-no-input"):
        u = by_variant[v]
        assert (u.config["pose_source"], u.config["odometry"]) == ("map", "vo"), v
        assert u.deps[0].deps[0].config["source"] == "map", v
    assert by_variant["map-pose-aug"].deps[0].config["overrides"] == {}  # Sigma: the relabel's estimate
    gt_keys = {u.key for u in units_for("q1", gt)}
    for v in ("velocity", "odometry-pose"):
        assert "pose_source" not in by_variant[v].config and by_variant[v].key in gt_keys, v
    control, = [u for u in q1 if u.config["task"] == "disassemble_and_deliver" and "pose_source" not in u.config
                and u.deps[0].config["variant"] == "map-pose-aug"]
    assert control.key in gt_keys and "pose_source" not in control.config
    assert control.deps[0].config["overrides"] == {"pose_noise_sigma": list(quick.pose_noise_sigma)}
    assert all(u.config["odometry"] == "vo" for u in units_for("q8", quick))
    wheel = replace(quick, odometry="wheel")
    assert run_time_pose(wheel, "map-pose-aug") == {"pose_source": "map", "odometry": "wheel"}
    assert run_time_pose(gt, "map-pose-aug") == {} and run_time_pose(quick, "velocity") == {}
    with pytest.raises(ValueError, match="odometry"):
        replace(quick, odometry="lidar")
    with pytest.raises(ValueError, match="map_frame"):
        replace(quick, map_frame="world")


def test_quick_frozen_trains_every_policy_on_one_encoder_of_all_six_tasks_demos():
    from mavp.eval.experiments import ALL_TASKS, FROZEN_TRAIN_OVERRIDES

    quick, frozen = PROFILES["quick"], PROFILES["quick-frozen"]
    trains = [u for u in U.closure(units_for("q7", frozen)) if u.stage == "train"]
    assert trains and all(t.config["encoder"] is True and t.deps[-1].stage == "encoder" for t in trains)
    assert len({t.deps[-1].key for t in trains}) == 1                      # one encoder for the bench
    enc = trains[0].deps[-1]
    assert [r.config["task"] for r in enc.deps] == list(ALL_TASKS)
    assert all(t.config["overrides"].items() >= FROZEN_TRAIN_OVERRIDES.items() for t in trains)
    # the encoder's demos: the first map_episodes of each task, the policy tasks' map records and
    # continuations of the other four's q6 records, so nothing is recorded twice
    assert all(r.config["episodes"] == frozen.map_episodes for r in enc.deps)
    q6_records = {u.key for u in U.closure(units_for("q6", frozen)) if u.stage == "record"}
    assert all(r.key in q6_records or {d.key for d in r.deps} <= q6_records for r in enc.deps)
    # --tasks changes neither the encoder nor the trainings of the task it shares
    six = with_tasks(frozen, ALL_TASKS)
    six_trains = {u.key: u for u in U.closure(units_for("q7", six)) if u.stage == "train"}
    assert {t.deps[-1].key for t in six_trains.values()} == {enc.key}
    assert {t.key for t in trains} <= set(six_trains)
    # the from-scratch profile is untouched: no encoder anywhere, its own keys
    scratch = U.closure(units_for("q7", quick))
    assert not any(u.stage == "encoder" or "encoder" in u.config for u in scratch)
    assert not {t.key for t in trains} & {u.key for u in scratch}


def test_q4_adds_held_noise_cells_without_touching_the_papers():
    p = PROFILES["tiny"]
    evals = [u for u in units_for("q4", p) if u.stage == "eval"]
    fresh = [u for u in evals if "pose_noise_model" not in u.config]
    held = [u for u in evals if u.config.get("pose_noise_model") == "held"]
    assert len(fresh) == 4 * len(p.tasks) * 2 and len(held) == 3 * len(p.tasks) * 2
    assert {u.config["pose_noise"] for u in held} == {"low", "medium", "high"}
    assert not {u.key for u in held} & {u.key for u in fresh}
    # the paper's cells are the q1 cells at "none" (shared, same keys)
    assert {u.key for u in fresh if u.config["pose_noise"] == "none"} <= {u.key for u in units_for("q1", p)}


def test_q4_on_the_map_adds_multiples_of_the_localisation_sigma():
    from mavp.eval.experiments import SIGMA_MULTIPLES

    p = PROFILES["quick"]
    assert p.map_frame == "map"
    evals = [u for u in units_for("q4", p) if u.stage == "eval"]
    scaled = [u for u in evals if u.config.get("pose_noise_scale")]
    assert len(scaled) == len(SIGMA_MULTIPLES) * len(p.q4_tasks) * 2
    assert {u.config["pose_noise_scale"] for u in scaled} == set(SIGMA_MULTIPLES)
    assert all(u.config["pose_noise"] == "none" and u.config["pose_noise_model"] == "held" for u in scaled)
    assert all(u.config["pose_source"] == "map" for u in scaled)  # localised at run time, as the other cells
    assert len({u.key for u in scaled}) == len(scaled) and not {u.key for u in scaled} & {u.key for u in evals
                                                                                             if u not in scaled}
    # on the true pose the demos carry no localisation Sigma: no such cells
    assert not [u for u in units_for("q4", PROFILES["tiny"]) if u.config.get("pose_noise_scale")]


def test_a_failed_unit_keeps_its_output_and_is_redone(tmp_path, monkeypatch):
    calls = []

    def flaky(cfg, deps, out, threads):
        out.mkdir(parents=True, exist_ok=True)
        (out / "part.txt").write_text(str(len(calls)))
        calls.append(1)
        if len(calls) == 1:
            raise OSError("disk went away")

    monkeypatch.setitem(U.STAGES, "relabel", flaky)
    cache = U.Cache(tmp_path)
    u = U.Unit("relabel", {"source": "x"})
    with pytest.raises(U.UnitError, match="partial output is kept"):
        U.run_local([u], cache)
    assert (cache.path(u) / "part.txt").exists() and not cache.done(u)
    log = U.run_local([u], cache)
    assert cache.done(u) and log.entries[0]["cached"] is False
    log = U.run_local([u], cache)  # now from the cache, without calling the stage
    assert log.entries[0]["cached"] is True and len(calls) == 2


def test_local_runs_the_records_first_so_that_trainings_start_together(tmp_path, monkeypatch):
    """Two tasks' record -> train chains: both records are made before either training, and the
    two trainings run side by side (one worker each), not one after the other."""
    import contextlib

    import mavp.parallel

    made = []

    def stage(cfg, deps, out, threads):
        out.mkdir(parents=True, exist_ok=True)
        made.append((cfg["name"], threads))

    class InProcess:  # the pool's map, in this process, so that the patched stages run
        def map(self, fn, items):
            made.append(("pool", len(items)))
            return [fn(i) for i in items]

    monkeypatch.setitem(U.STAGES, "record", stage)
    monkeypatch.setitem(U.STAGES, "train", stage)
    monkeypatch.setattr(mavp.parallel, "worker_pool", lambda n: contextlib.nullcontext(InProcess()))
    trains = [U.Unit("train", {"name": f"train {t}"}, (U.Unit("record", {"name": f"record {t}"}),)) for t in "ab"]
    U.run_local(trains, U.Cache(tmp_path))
    assert made == [("record a", 1), ("record b", 1), ("pool", 2), ("train a", 1), ("train b", 1)], made


def test_unknown_experiments_are_clear_errors():
    with pytest.raises(ValueError, match="unknown experiment"):
        units_for("q9", PROFILES["tiny"])


def test_q8_localises_in_a_map_of_the_demos_and_shares_one_policy(tmp_path):
    """q8's graph: demos -> map (first map_episodes demos) -> map relabel -> one map-pose-aug
    policy -> sessions localising in the map at run time, in both alignment modes."""
    from mavp.eval.tables import table_q8

    p = PROFILES["tiny"]
    evals = units_for("q8", p)
    assert [(u.config["localisation"], u.config["pose_source"], u.config["session_trials"]) for u in evals] == [
        ("initial", "map", 2), ("ongoing", "map", 2)]
    assert len({u.deps[0].key for u in evals}) == 1  # the same checkpoint for both modes
    train = evals[0].deps[0]
    relabel = train.deps[0]
    assert train.config["variant"] == "map-pose-aug" and relabel.config["source"] == "map"
    assert relabel.deps[1].stage == "map" and relabel.deps[1].config["episodes"] == [0, 1]
    # the table from (hand-written) eval results in the cache
    cache = U.Cache(tmp_path / "cache")
    for u, succ in zip(evals, (0, 2), strict=True):
        d = cache.path(u)
        d.mkdir(parents=True)
        (d / "eval.json").write_text(json.dumps({
            "rollouts": 2, "successes": succ, "success_rate": succ / 2, "success_ci95": [0.1, 0.9],
            "estimate_error_cm_p50": 1.5 + succ, "sessions": {"success_by_trial": [succ / 2, succ / 2]}}))
    t = table_q8(cache, p, tmp_path)
    cell = t["cells"]["disassemble_and_deliver"]
    assert cell["initial"]["successes"] == 0 and cell["ongoing"]["successes"] == 2
    assert cell["initial"]["paper_value"] == 64 and cell["ongoing"]["paper_value"] == 90
    row = [line for line in t["lines"] if line.startswith("| disassemble_and_deliver")][0]
    assert "64% / 90%" in row and "1.5 cm / 3.5 cm" in row and "0 0 / 100 100" in row
    assert (tmp_path / "session_drift.png").stat().st_size > 1000


def test_q7_table_and_figure_from_the_cached_cells(tmp_path):
    """q7's table holds one row per task with both variants of every family and the paper's
    values, and its figure is linked under the table."""
    from dataclasses import replace

    from mavp.eval.stats import wilson_interval
    from mavp.eval.tables import table_q7

    p = replace(PROFILES["tiny"], families=("act", "dp"), q7_tasks=("disassemble_and_deliver", "bag_packing"),
                tasks=("disassemble_and_deliver", "bag_packing"))
    cache = U.Cache(tmp_path / "cache")
    evals = units_for("q7", p)
    assert len(evals) == 2 * 2 * 2  # tasks x families x (velocity, map-pose-aug)
    for k, u in enumerate(evals):
        d = cache.path(u)
        d.mkdir(parents=True)
        # the evaluation's own interval: at 10/10 its upper bound is a rounding error below the rate
        hits = 10 if k == 4 else k % 5
        (d / "eval.json").write_text(json.dumps({"rollouts": 10, "successes": hits, "success_rate": hits / 10,
                                                 "success_ci95": list(wilson_interval(hits, 10))}))
    t = table_q7(cache, p, tmp_path)
    cells = t["cells"]
    assert set(cells) == {"disassemble_and_deliver", "bag_packing"}
    assert cells["bag_packing"]["dp"]["map-pose-aug"]["paper_value"] == 68
    assert [c["successes"] for task in cells.values() for fam in task.values() for c in fam.values()] == \
        [(10 if k == 4 else k % 5) for k in range(8)]
    rows = [line for line in t["lines"] if line.startswith("| bag_packing")]
    assert len(rows) == 1 and "18% / 66%" in rows[0] and "28% / 68%" in rows[0]
    assert "![success per family and task against the paper (red ticks)](families.png)" in t["lines"]
    assert (tmp_path / "families.png").stat().st_size > 1000


def test_q6_variants_start_from_the_full_map_which_is_q8s():
    """q6's graph: one full map per task (the very map q8 localises in, from the policy demos'
    record) and each ablation built from a copy of it; every map localises the same held-out
    queries, recorded apart from the demos."""
    from mavp.mapping import VARIANTS

    p = PROFILES["tiny"]
    evals = units_for("q6", p)
    assert len(evals) == len(VARIANTS) * len(p.q6_tasks)
    maps = {u.deps[0].config["variant"]: u.deps[0] for u in evals}
    full = maps["full"]
    q8_map = units_for("q8", p)[0].deps[0].deps[0].deps[1]
    assert full.key == q8_map.key and len(full.deps) == 1
    for v, m in maps.items():
        assert m.config["episodes"] == [0, 1]
        if v != "full":
            assert [d.key for d in m.deps] == [full.deps[0].key, full.key]
    queries = {u.deps[1].key for u in evals}
    assert len(queries) == 1 and evals[0].deps[1].config["seed"] != full.deps[0].config["seed"]
    for u in evals:  # the map's own demos for the truth; the full map also meets another room's queries
        full = u.deps[0].config["variant"] == "full"
        assert u.deps[-1].key == u.deps[0].deps[0].key
        assert u.config["masks"] == full and u.config["wrong_scene"] == full and len(u.deps) == 3 + full
        if full:  # another room's queries as the wrong scene
            assert u.deps[2].config["task"] != u.deps[0].deps[0].config["task"]
            textures = u.deps[2].config["sim_params"]["textures"]["seed"]
            assert textures != u.deps[0].deps[0].config["sim_params"]["textures"]["seed"]  # another room


def test_quick_q6_maps_the_other_tasks_from_fewer_demos_and_keeps_q8s_maps():
    """In the quick profile the four tasks only q6 records take q6_episodes demos per map; the two
    policy tasks keep map_episodes, so their q6 full map is still the map q8 and relabel use."""
    from mavp.eval.experiments import map_unit
    from mavp.eval.tables import _header, _q6_demos

    p = PROFILES["quick"]
    assert p.q6_episodes < p.map_episodes
    for t in p.q6_tasks:
        m = map_unit(p, t, "full")
        n = p.map_episodes if t in p.tasks else p.q6_episodes
        assert m.config["episodes"] == list(range(n))
        assert m.deps[0].config["episodes"] == n  # the map's record holds only the map's demos
    q8_maps = {u.deps[0].deps[0].deps[1].key for u in units_for("q8", p)}
    assert q8_maps == {map_unit(p, t, "full").key for t in p.tasks}
    # the policy record continues from a copy of the map's record: q6 alone records 8, not 20
    for u in units_for("q8", p):
        relabel = u.deps[0].deps[0]
        policy_record, m = relabel.deps
        assert policy_record.config["episodes"] == p.episodes
        assert policy_record.deps == (m.deps[0],) and m.deps[0].config["episodes"] == p.map_episodes
    # so does q5's conveyor record, from its q6 map's fewer demos: q5 records 20 demos, not 24
    q5_records = [u for u in U.closure(units_for("q5", p)) if u.stage == "record"]
    # (x4 -> x8 -> x20, the steps every task's record takes, so --tasks keeps the keys)
    by_n = {u.config["episodes"]: u for u in q5_records}
    assert sorted(by_n) == [p.q6_episodes, p.map_episodes, p.episodes]
    assert by_n[p.episodes].deps == (by_n[p.map_episodes],) and by_n[p.map_episodes].deps == (by_n[p.q6_episodes],)
    q6_records = [u for u in U.closure(units_for("q6", p)) if u.stage == "record"]
    assert all(u.config["episodes"] in (2, p.map_episodes, p.q6_episodes) for u in q6_records)
    assert "8 demos for" in _q6_demos(p) and "4 for the other tasks" in _q6_demos(p)
    # and the tables' headers name the map each experiment's labels came from
    assert "a map of the first 4;" in " ".join(_header("q5", p, "feedback"))
    assert "a map of the first 8;" in " ".join(_header("q1-q3", p, "variants"))
    mixed = " ".join(_header("q7", replace(p, q7_tasks=("lidded_box_packing", "bag_packing")), "families"))
    assert "a map of the first 8 (lidded_box_packing), 4 (bag_packing);" in mixed
    assert _q6_demos(PROFILES["tiny"]) == "2 demos per task"


def test_the_longest_chain_starts_first():
    """The Ray executor starts ready units by the estimated length of the work waiting on them."""
    p = PROFILES["quick"]
    todo = U.closure(units_for("q6", p))
    level = U.critical_path_s(todo)
    for u in todo:  # a unit's chain is at least its own cost plus any unit that waits on it
        own = U.estimated_seconds(u)
        assert level[u.key] >= own > 0
        for d in u.deps:
            assert level[d.key] >= U.estimated_seconds(d) + level[u.key] - 1e-9
    records = sorted((u for u in todo if u.stage == "record"), key=lambda u: -level[u.key])
    assert records[0].config["seed"] == 0 and records[-1].config["seed"] == 500  # map demos before queries
    assert U.critical_path_s(todo, done={u.key for u in todo})[records[0].key] == 0.0


@pytest.mark.slow
def test_a_record_continues_from_a_copy_of_its_first_episodes(tmp_path):
    """A record whose dependency is a shorter record of the same demos starts from a copy of it
    (episode k keeps seed k) and records only the rest; the shorter record is left as it was.
    Recorded with small cameras: the copy and the continuation do not depend on image size."""
    from mavp.data import Dataset
    from mavp.eval.experiments import _sim_params

    sim = _sim_params()
    sim = sim | {"cameras": sim["cameras"] | {"head_size": [80, 60], "wrist_size": [32, 24]}}
    cfg = {"task": "drawer_packing", "seed": 0, "sim_params": sim, "progress": False}
    first = U.Unit("record", cfg | {"episodes": 1})
    both = U.Unit("record", cfg | {"episodes": 2}, (first,))
    cache = U.Cache(tmp_path)
    assert U.run_unit(first, cache)[0] is False
    before = sorted(f.relative_to(cache.path(first)) for f in cache.path(first).rglob("*"))
    assert U.run_unit(both, cache)[0] is False
    assert sorted(f.relative_to(cache.path(first)) for f in cache.path(first).rglob("*")) == before
    ds, ds1 = Dataset(cache.path(both)), Dataset(cache.path(first))
    assert ds.episode_indices == [0, 1] and ds1.episode_indices == [0]
    assert [ds.episode(e).extra["seed"] for e in (0, 1)] == [0, 1]
    a, b = ds.episode(0).frames, ds1.episode(0).frames
    assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)


def test_q6_table_from_map_results(tmp_path):
    """Table IV's rows and the per-task figures, from (hand-written) map results in the cache."""
    from mavp.eval.experiments import map_eval_unit, map_unit
    from mavp.eval.tables import table_q6
    from mavp.mapping import VARIANTS

    p = PROFILES["tiny"]
    cache = U.Cache(tmp_path / "cache")
    for i, v in enumerate(VARIANTS):
        complete = v != "no-arm-mask"
        d = cache.path(map_unit(p, "disassemble_and_deliver", v)) / "map"
        d.mkdir(parents=True)
        (d / "meta.json").write_text(json.dumps({
            "quality": {"complete": complete, "registered_images": 10 - i, "selected_images": 10, "points": 500,
                        "mean_reprojection_error_px": 0.5},
            "timings_s": {"matching": 99.0, "reconstruction": 99.0, "total": 300.0},
            "cpu_s": {"matching": 2.0 * (1 + i), "reconstruction": 8.0 * (1 + i), "features": 5.0}}))
        e = cache.path(map_eval_unit(p, "disassemble_and_deliver", v))
        e.mkdir(parents=True)
        (e / "map_eval.json").write_text(json.dumps({
            "queries": 4, "consistent_pairs": 4 - (i > 2), "deployable_pairs": (4 - (i > 2)) * complete,
            "map_complete": complete, "median_position_error_cm": 0.3, "median_yaw_error_deg": 0.04,
            "wrong_scene": {"queries": 4, "accepted": 0},
            "reference_poses": {"median_position_error_cm": 0.2, "median_rotation_error_deg": 0.06,
                                "scale_error_pct": 0.16},
            "masks": {"arm_mask_iou_undilated": 0.97, "dynamic_recall": 0.9, "dynamic_precision": 0.2}}))
    t = table_q6(cache, p, tmp_path)
    cells = t["cells"]
    assert cells["full"]["complete_maps"] == 1 and cells["no-arm-mask"]["deployable_pairs"] == 0
    assert cells["full"]["relative_cost"] == pytest.approx(1.0)
    assert cells["temporal-only"]["relative_cost"] == pytest.approx(3.0)  # CPU seconds, not the wall's 99 s
    row = t["extra"]["per_task"]["disassemble_and_deliver"]
    assert row["registered_images"] == 10 and row["build_cpu_s"] == pytest.approx(15.0)
    assert row["wrong_scene_task"] != "disassemble_and_deliver"
    line = [x for x in t["lines"] if x.startswith("| disassemble_and_deliver")][0]
    assert "10/10" in line and "0.20 / 0.06" in line and "0/4" in line and "0.90 / 0.20" in line


def _cells(res: dict) -> dict:
    """success counts per cell (timings differ between runs; outcomes must not)."""
    out = {}
    for q, r in res.items():
        def walk(node, path):
            if isinstance(node, dict) and "successes" in node:
                rmse = node.get("position_rmse_cm")
                # training threads may differ between executors: equal outcomes, RMSE to 2%
                rmse = None if rmse is None else pytest.approx(rmse, rel=0.02)
                out["/".join(path)] = (node["n"], node["successes"], rmse)
            elif isinstance(node, dict):
                for k, v in node.items():
                    walk(v, [*path, k])
        walk(r["cells"], [q])
    return out


def test_tiny_bench_writes_tables_figures_and_manifest(tiny_q5_local, monkeypatch):
    out, res = tiny_q5_local
    r = json.loads((out / "q5" / "results.json").read_text())
    assert r["schema"] == "mavp.bench/q5/1" and r["map_frame"] == "ground-truth" and r["odometry"] == "wheel"
    assert r["tasks"] == ["conveyor_picking"]
    for cell in r["cells"].values():
        assert {"n", "successes", "success_rate", "success_ci95", "paper_value"} <= set(cell)
        assert cell["n"] == 1 and 0.0 <= cell["success_ci95"][0] <= cell["success_ci95"][1] <= 1.0
    assert "| ff+fb |" in (out / "q5" / "table.md").read_text()
    assert (out / "q5" / "feedback_ablation.png").stat().st_size > 1000
    m = json.loads((out / "manifest.json").read_text())
    assert m["profile"] == "tiny" and m["sim_params_sha256"].startswith("sha256:")
    import mujoco
    assert m["versions"]["mujoco"] == mujoco.__version__  # what the figures were measured with
    assert {"opencv", "pycolmap", "torch", "numpy"} <= {k for k, v in m["versions"].items() if v}
    assert {e["stage"] for e in m["units"]} == {"record", "relabel", "train", "eval"}
    assert all(not e["cached"] for e in m["units"])
    assert json.loads((out / "q5" / "manifest.json").read_text())["experiment"] == "q5"
    report = (out / "report.md").read_text()  # every experiment in OUT, its figures linked from its folder
    assert not any(line.startswith("# q5") for line in report.splitlines())
    assert "## q5: feedforward" in report and "| ff+fb |" in report
    assert "](q5/feedback_ablation.png)" in report and "units computed" in report
    assert "commit_at_end" not in m
    # run again: everything comes from the cache and the tables are the same; the checkout moves
    # during the run, so the manifest names the commit it started from and the one it ended on
    from mavp.eval import bench

    commits = iter(["a" * 40, "b" * 40])
    monkeypatch.setattr(bench, "_git_commit", lambda: next(commits))
    res2 = run_bench("q5", out, profile="tiny")
    m2 = json.loads((out / "manifest.json").read_text())
    assert all(e["cached"] for e in m2["units"]) and _cells(res2) == _cells(res)
    assert m2["commit"] == "a" * 40 and m2["commit_at_end"] == "b" * 40


def test_ray_executor_gives_the_same_cells(tiny_q5_local, tmp_path):
    """Ray relabels, trains and evaluates from the local run's demos (their copy is the cache's
    record unit, so the demos are not recorded again) and gives the same cells."""
    import shutil

    pytest.importorskip("ray")
    bench, local = tiny_q5_local
    shutil.copytree(bench / "cache" / "record", tmp_path / "cache" / "record")
    res = run_bench("q5", tmp_path, profile="tiny", executor="ray")
    assert _cells(res) == _cells(local)
    m = json.loads((Path(tmp_path) / "manifest.json").read_text())
    assert m["executor"] == "ray"
    assert [e["stage"] for e in m["units"] if e["cached"]] == ["record"]
    assert {e["stage"] for e in m["units"] if not e["cached"]} == {"relabel", "train", "eval"}


def test_report_gathers_every_experiment_in_the_folder(tmp_path):
    from mavp.eval.tables import write_report

    for q, title in (("q7", "# q7: families"), ("q1", "# q1-q3: variants")):
        (tmp_path / q).mkdir()
        (tmp_path / q / "table.md").write_text(f"{title}\n\nrow\n\n![plot](plot.png)\n[paper](https://x.org/a.png)\n")
    (tmp_path / "q1" / "manifest.json").write_text(json.dumps({
        "commit": "0123456789abcdef", "date": "2026-12-18", "profile": "quick", "executor": "ray", "wall_s": 600,
        "bench": "all", "units": [{"cached": True}, {"cached": False}]}))
    (tmp_path / "q7" / "manifest.json").write_text("{truncated")
    (tmp_path / "q1" / "manifest_empty_cache.json").write_text(json.dumps({
        "commit": "fedcba9876543210", "date": "2026-12-17", "profile": "quick", "executor": "ray", "wall_s": 1800,
        "bench": "q1", "units": [{"cached": False}] * 3}))
    text = write_report(tmp_path).read_text()
    assert "From an empty cache: commit fedcba9876, 2026-12-17" in text and "3 units computed, 0 taken" in text
    assert text.index("## q1-q3: variants") < text.index("## q7: families")  # the paper's order
    assert "commit 0123456789, 2026-12-18" in text and "10.0 min wall for `mavp bench all`" in text
    assert "1 units computed, 1 taken from the cache" in text and "no readable manifest" in text
    assert "](q1/plot.png)" in text and "](q7/plot.png)" in text and "](https://x.org/a.png)" in text
    # the command writes it again from the tables in OUT, and says so when there are none
    from typer.testing import CliRunner

    from mavp.cli.main import app

    (tmp_path / "report.md").unlink()
    res = CliRunner().invoke(app, ["bench", "report", str(tmp_path)])
    assert res.exit_code == 0 and "q1, q7" in res.output and (tmp_path / "report.md").read_text() == text
    res = CliRunner().invoke(app, ["bench", "report", str(tmp_path / "q1")])
    assert res.exit_code != 0 and "holds no experiment tables" in " ".join(res.output.replace("│", " ").split())


def test_dry_run_lists_the_units_and_what_the_cache_holds_and_runs_nothing(tmp_path):
    from typer.testing import CliRunner

    from mavp.cli.main import app
    from mavp.eval.bench import plan_bench

    plan = plan_bench("q5", tmp_path, profile="tiny")
    assert [u["stage"] for u in plan] == ["record", "relabel", "train", "eval", "eval"]  # dependencies first
    assert not any(u["cached"] for u in plan)
    # a unit the cache holds (its unit.json written) is listed as cached
    (tmp_path / "cache" / "record" / plan[0]["key"]).mkdir(parents=True)
    (tmp_path / "cache" / "record" / plan[0]["key"] / "unit.json").write_text("{}")
    res = CliRunner().invoke(app, ["bench", "q5", "--profile", "tiny", "--out", str(tmp_path), "--dry-run"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].startswith("cached   record") and lines[1].startswith("compute  relabel")
    assert lines[-1] == "5 units: 1 cached, 4 to compute (1 relabel, 1 train, 2 eval)"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"]  # no table, manifest or report
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == ["record"]


def test_policy_tables_say_when_their_map_is_incomplete(tmp_path):
    """A policy experiment on the map names each task's map quality in its table and results,
    and an incomplete map is a warning, not a key to look up."""
    from mavp.eval.experiments import map_unit
    from mavp.eval.tables import map_lines, policy_maps, with_map_lines

    quick = PROFILES["quick"]
    cache = U.Cache(tmp_path)
    meta = cache.path(map_unit(quick, "disassemble_and_deliver", "full")) / "map" / "meta.json"
    meta.parent.mkdir(parents=True)
    meta.write_text(json.dumps({"quality": {"complete": False, "registered_images": 340, "selected_images": 342,
                                            "points": 7058}}))
    maps = policy_maps(cache, quick, "q1")
    assert maps == {"disassemble_and_deliver": {"complete": False, "registered_images": 340,
                                                "selected_images": 342, "points": 7058}}
    text = "\n".join(map_lines(maps))
    assert "340/342 images registered" in text and "**INCOMPLETE**" in text and "**Warning:**" in text
    # under a table (q7's ends on its last row) the note is a paragraph of its own, not a row
    table = ["| task | cell |", "|---|---|", "| disassemble_and_deliver | 10/10 |"]
    assert with_map_lines(table, maps)[3:5] == ["", map_lines(maps)[0]]
    assert with_map_lines(table + ["", ""], maps) == with_map_lines(table, maps)
    assert policy_maps(cache, quick, "q6") == {}  # q6 reports its maps itself
    from dataclasses import replace

    assert policy_maps(cache, replace(quick, map_frame="ground-truth"), "q1") == {}
    assert policy_maps(cache, replace(quick, map_frame="ground-truth"), "q8") != {}  # q8 is always on the map
