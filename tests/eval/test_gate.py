"""The early gate and ``mavp demo``: graphs of the bench's units (their sizes, labels and the
units they share with the bench), run by the bench's runner into ``OUT/cache`` so that a rerun
computes nothing, and the demo end to end on its tiny profile."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from mavp.cli.main import app
from mavp.eval import units as U
from mavp.eval.experiments import (
    DEMO_PROFILES,
    GATE_PROFILES,
    GATE_TASK,
    PROFILES,
    demo_units,
    gate_units,
    map_unit,
    relabel_unit,
)

runner = CliRunner()


def _ok(args):
    result = runner.invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


def test_the_demo_is_the_quick_benchs_demos_map_and_labels_with_two_policies():
    """Its sizes are the demo's (20 demos, a map of the first 8, 1500 steps, 12 rollouts of at most
    35 s), both variants train at once on the map labels with the fixed Sigma, and only
    map-pose-aug localises in the map at run time, over the head stereo VO."""
    p = DEMO_PROFILES["demo"]
    evals = demo_units(p)["demo"]
    assert list(evals) == ["velocity", "map-pose-aug"]
    trains = {v: e.deps[0] for v, e in evals.items()}
    labels = {t.deps[0].key for t in trains.values()}
    quick_labels = relabel_unit(PROFILES["quick"], GATE_TASK, "map")
    assert labels == {quick_labels.key}  # the very units the quick bench relabels and maps with
    record, m = quick_labels.deps
    assert record.config["episodes"] == 20 and m.config["episodes"] == list(range(8))
    assert m.key == map_unit(PROFILES["quick"], GATE_TASK, "full").key
    for t in trains.values():
        assert t.config["steps"] == 1500 and t.config["overrides"] == {"pose_noise_sigma": [0.01, 0.01, 0.0087]}
    for e in evals.values():
        assert e.config["rollouts"] == 12 and e.config["max_duration_s"] == 35.0 and e.config["temporal_ensemble"]
    assert evals["map-pose-aug"].config["pose_source"] == "map" and evals["map-pose-aug"].config["odometry"] == "vo"
    assert "pose_source" not in evals["velocity"].config  # EvalConfig's: the true pose, the base odometry
    # how it runs (not keyed): the map alone on every core, the relabel in default_workers() processes
    demo_labels = trains["velocity"].deps[0]
    assert demo_labels.deps[1].config["threads"] == -1 and demo_labels.config["workers"] == 0
    true_pose = demo_units(DEMO_PROFILES["demo-true-pose"])["demo"]
    assert {e.deps[0].deps[0].config["source"] for e in true_pose.values()} == {"ground-truth"}
    assert all("pose_source" not in e.config for e in true_pose.values())


def test_the_gate_compares_with_and_without_base_error_on_the_true_pose():
    graph = gate_units(GATE_PROFILES["quick"])
    assert list(graph) == ["base_error", "no_base_error"]
    records = set()
    for evals in graph.values():
        assert list(evals) == ["velocity", "map-pose"]
        for e in evals.values():
            assert e.config["rollouts"] == 30 and e.config["max_duration_s"] is None and "pose_source" not in e.config
            assert e.deps[0].config["steps"] == 2400 and e.deps[0].config["overrides"] == {}
            labels = e.deps[0].deps[0]
            assert labels.config == {"source": "ground-truth"}
            assert labels.deps[0].config["episodes"] == 20 and not labels.deps[0].deps  # one record, no map
            records.add(labels.deps[0].key)
    assert len(records) == 2  # the control's demos are recorded without the base error
    assert list(gate_units(GATE_PROFILES["tiny"])) == ["base_error"]


def test_a_run_for_another_number_of_steps_is_never_reused(tmp_path):
    """An earlier profile's policy (2400 steps) has another unit key than this one's (1500), and a
    run folder of an earlier mavp (from before the unit cache) is left alone, not linked over."""
    from mavp.eval.gate import _link

    p = DEMO_PROFILES["demo"]
    now, earlier = (demo_units(q)["demo"]["velocity"].deps[0] for q in (p, replace(p, steps=2400)))
    assert now.key != earlier.key
    old = tmp_path / "run_demo_velocity"
    old.mkdir()
    (old / "config.json").write_text("{}")
    target = tmp_path / "cache" / "train" / now.key / "run"
    target.mkdir(parents=True)
    assert _link(tmp_path, "run_demo_velocity", target) == target
    assert not old.is_symlink() and (old / "config.json").read_text() == "{}"
    assert _link(tmp_path, "eval_demo_velocity", target) == tmp_path / "eval_demo_velocity"
    assert (tmp_path / "eval_demo_velocity").resolve() == target.resolve()
    other = tmp_path / "cache" / "train" / earlier.key / "run"
    other.mkdir(parents=True)
    _link(tmp_path, "eval_demo_velocity", other)  # a link is moved to this run's unit
    assert (tmp_path / "eval_demo_velocity").resolve() == other.resolve()


def test_gate_and_demo_hand_their_units_to_the_bench_runner(tmp_path, monkeypatch):
    import mavp.eval.gate as gate

    seen = []

    def stop(units, cache, *args, **kwargs):
        seen.append(([u.key for u in units], cache.root))
        raise KeyboardInterrupt

    monkeypatch.setattr(gate, "run_local", stop)
    for run, profile, graph in ((gate.run_gate, "quick", gate_units(GATE_PROFILES["quick"])),
                                (gate.run_demo, "demo", demo_units(DEMO_PROFILES["demo"]))):
        with pytest.raises(KeyboardInterrupt):
            run(tmp_path / profile, profile=profile)
        assert seen[-1] == ([e.key for evals in graph.values() for e in evals.values()], tmp_path / profile / "cache")
    with pytest.raises(ValueError, match="unknown demo profile 'nope'"):
        gate.run_demo(tmp_path / "x", profile="nope")


@pytest.mark.slow
def test_demo_runs_end_to_end_on_the_tiny_profile_and_a_rerun_computes_nothing(tmp_path, monkeypatch):
    """`mavp demo` (the README's main job) on its tiny profile: every stage runs (demos, the shared
    map, relabelling by localising in it, training, map-localised rollouts) and the report,
    results and plot are written. Run again, every unit comes from OUT/cache: no stage runs."""
    out = tmp_path / "demo"
    text = _ok(["demo", "--profile", "tiny", "--out", str(out)])
    assert "velocity" in text and "map-pose-aug" in text
    res = json.loads((out / "results.json").read_text())
    assert res["schema"] == "mavp.demo/1"
    rows = res["comparisons"][0]["rows"]
    assert set(rows) == {"velocity", "map-pose-aug"}
    assert all(r["rollouts"] == 2 for r in rows.values())
    assert rows["map-pose-aug"]["odometry"] == "vo" and rows["velocity"]["odometry"] == "wheel"
    lo, hi = res["comparisons"][0]["difference"]["ci95"]
    assert -1.0 <= lo <= hi <= 1.0
    report = (out / "report.md").read_text()
    assert report.count("|") > 10
    assert (out / "base_trajectories.png").stat().st_size > 1000
    m = res["comparisons"][0]["map"]
    assert m["registered_images"] == m["selected_images"] > 0 and m["relabel"]["episodes"] == 2
    assert m["relabel"]["localisations_accepted"] > 0
    assert json.loads((out / "demo_maplabels" / "meta" / "mavp" / "map.json").read_text())["sha256"]
    assert (out / "demo_map" / "meta.json").is_file() and (out / "run_demo_map-pose-aug" / "config.json").is_file()
    assert (out / "eval_demo_velocity" / "eval.json").is_file() and (out / "demo" / "meta" / "info.json").is_file()
    assert "map" in report
    assert res["units"] and not any(u["cached"] for u in res["units"])

    def must_not_run(*args, **kwargs):
        raise AssertionError("a rerun of the demo computed a unit its cache holds")

    for stage in U.STAGES:
        monkeypatch.setitem(U.STAGES, stage, must_not_run)
    _ok(["demo", "--profile", "tiny", "--out", str(out)])
    again = json.loads((out / "results.json").read_text())
    assert all(u["cached"] for u in again["units"]) and len(again["units"]) == len(res["units"])
    assert again["comparisons"] == res["comparisons"]
    assert (out / "report.md").read_text() == report
