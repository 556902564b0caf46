"""Every script in benchmarks/ runs on a tiny input, so that none rots unseen.

Each test runs one script as a user does (``python benchmarks/NAME.py ARGS``, in a subprocess
from the repository root, with the mavp these tests import) with the smallest arguments, and
checks that it finished and wrote its JSON; no figure and no timing is asserted. The scripts
that read a recording or a map take the session's (``loc_dataset``, ``loc_map``) and the
learning curves a copy of the tiny bench's cache (``tiny_q5_local``), so that nothing is recorded
or built twice; those, and the ones that record, build a map or train, are in the slow tier.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mavp

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
# benchmark -> the test that runs it (a new script without one fails test_every_benchmark_has_a_smoke_test)
SMOKE = {
    "bench_dataset.py": "test_dataset_and_workers", "bench_workers.py": "test_dataset_and_workers",
    "bench_policy.py": "test_policy", "bench_serve.py": "test_serve", "bench_sim.py": "test_sim",
    "bench_localisation.py": "test_localisation_gating_and_odometry",
    "bench_gating.py": "test_localisation_gating_and_odometry",
    "bench_odometry.py": "test_localisation_gating_and_odometry",
    "bench_mapping.py": "test_mapping", "bench_learning_curves.py": "test_learning_curves",
    "bench_map_completeness.py": "test_map_completeness",
    "bench_encoder.py": "test_encoder", "bench_checksums.py": "test_checksums",
    "bench_conveyor_closes.py": "test_conveyor_closes",
}


def _run(script: str, *args, timeout: float = 600) -> str:
    """Run benchmarks/``script`` with ``args``; its stdout (a failure shows its output)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    here = str(Path(mavp.__file__).resolve().parents[1])  # the mavp under test, installed or not
    env["PYTHONPATH"] = os.pathsep.join([here, *filter(None, [env.get("PYTHONPATH")])])
    proc = subprocess.run([sys.executable, str(BENCHMARKS / script), *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{script} {' '.join(map(str, args))} failed:\n{proc.stdout[-3000:]}\n" \
                                 f"{proc.stderr[-3000:]}"
    return proc.stdout


def _json(path: Path, schema_prefix: str) -> dict:
    doc = json.loads(Path(path).read_text())
    assert str(doc.get("schema", "")).startswith(schema_prefix), doc.get("schema")
    return doc


def test_every_benchmark_has_a_smoke_test():
    scripts = {p.name for p in BENCHMARKS.glob("*.py")}
    assert scripts == set(SMOKE), f"benchmarks without a smoke test here: {sorted(scripts - set(SMOKE))}"
    assert all(name in globals() for name in SMOKE.values())


def test_dataset_and_workers(tmp_path):
    _run("bench_dataset.py", "--frames", 10, "--only", "x264_crf15_444", "--out", tmp_path / "dataset.json")
    assert set(_json(tmp_path / "dataset.json", "mavp.bench/dataset")["options"]) == {"x264_crf15_444"}
    _run("bench_workers.py", "--workers", 1, "--repeats", 2, "--frames", 2, "--out", tmp_path / "workers.json")
    assert _json(tmp_path / "workers.json", "mavp.bench/workers")["workers"] == 1


def test_checksums(tmp_path):
    from tests.helpers.safety import write_dataset

    data = write_dataset(tmp_path / "data", episodes=2, length=4)
    _run("bench_checksums.py", data, "--repeats", 1, "--out", tmp_path / "checksums.json")
    assert _json(tmp_path / "checksums.json", "mavp.bench/checksums")["dataset"]["episodes"] == 2


@pytest.mark.slow
def test_policy(tmp_path):
    _run("bench_policy.py", "--policies", "act", "--threads", 1, "--steps", 2, "--calls", 2, "--repeats", 1,
         "--out", tmp_path / "policy.json")
    assert set(_json(tmp_path / "policy.json", "mavp.bench_policy")["families"]["act"]["modes"]) == {"fp32", "bf16"}


@pytest.mark.slow
def test_serve(tmp_path):
    _run("bench_serve.py", "--steps", 5, "--storm", 1, "--warmup", 0.3, "--storm-attempts", 5,
         "--out", tmp_path / "serve.json")
    _json(tmp_path / "serve.json", "mavp.bench_serve")


@pytest.mark.slow
def test_sim(tmp_path):
    _run("bench_sim.py", "--seeds", 1, "--record-episodes", 1, "--out", tmp_path / "sim.json")
    assert _json(tmp_path / "sim.json", "mavp.bench/sim")["record"]["episodes"] == 1


def test_localisation_gating_and_odometry(loc_map, loc_dataset, tmp_path):
    data = loc_dataset.root
    for masks in ("off", "stereo-flow"):
        _run("bench_localisation.py", loc_map, data, "--queries", 2, "--vo-frames", 10, "--moving-masks", masks,
             "--out", tmp_path / f"localisation_{masks}")
        doc = _json(tmp_path / f"localisation_{masks}" / "results.json", "mavp.bench_localisation")
        assert doc["queries"] == 2 and doc["moving_masks"] == masks
    _run("bench_gating.py", loc_map, data, "--queries", 2, "--wrong-scene", f"same={data}",
         "--out", tmp_path / "gating")
    assert set(_json(tmp_path / "gating" / "results.json", "mavp.bench_gating")["queries"]) == {"held-out", "same"}
    _run("bench_odometry.py", data, "--episodes", 1, "--frames", 10, "--out", tmp_path / "odometry")
    _json(tmp_path / "odometry" / "results.json", "mavp.bench_odometry")


def test_mapping(loc_dataset, tmp_path):
    """The smallest map (one demo, two pairs) and COLMAP's stock pipeline beside it."""
    _run("bench_mapping.py", loc_dataset.root, "--episodes", 1, "--pairs", 2, "--variants", "full",
         "--out", tmp_path / "mapping")
    _json(tmp_path / "mapping" / "results.json", "mavp.bench_mapping")


def test_map_completeness(loc_dataset, tmp_path):
    """One build of the smallest map (one demo, two pairs) on the session's recording, which
    the script finds in its work folder under the recording's seed and reuses."""
    seed = json.loads((Path(loc_dataset.root) / "meta" / "mavp" / "sim.json").read_text())["seed"]
    work = tmp_path / "completeness"
    work.mkdir()
    (work / f"seed{seed}").symlink_to(Path(loc_dataset.root).resolve(), target_is_directory=True)
    out = _run("bench_map_completeness.py", "--seeds", seed, "--episodes", 1, "--pairs", 2, "--threads", 1,
               "--work", work)
    doc = _json(work / "results.json", "mavp.bench_map_completeness")
    assert [b["seed"] for b in doc["builds"]] == [seed] and doc["versions"]["pycolmap"], out
    assert doc["builds"][0]["record_wall_s"] == 0.0  # reused, not recorded


def test_learning_curves(tiny_q5_local, tmp_path):
    """One point, which the tiny bench's q5 already computed: nothing is recorded or trained."""
    bench, _ = tiny_q5_local
    shutil.copytree(bench / "cache", tmp_path / "cache")
    out = _run("bench_learning_curves.py", "--out", tmp_path, "--profile", "tiny",
               "--points", "conveyor_picking:map-pose-aug:4:on")
    assert "0 to compute" in out, out  # the point is q5's ff+fb cell, computed once per session
    doc = _json(tmp_path / "learning_curves.json", "mavp.bench_learning_curves")
    assert [(p["task"], p["variant"], p["steps"]) for p in doc["points"]] == [("conveyor_picking", "map-pose-aug", 4)]


def test_conveyor_closes(tiny_q5_local, tmp_path):
    """The tiny bench's conveyor demos and its two evaluations (1 s rollouts: no close in them)."""
    bench, _ = tiny_q5_local
    demos = next((bench / "cache" / "record").iterdir())
    evals = sorted((bench / "cache" / "eval").iterdir())
    out = _run("bench_conveyor_closes.py", "--demos", demos, *[a for k, e in enumerate(evals)
                                                              for a in ("--eval", f"cell {k}={e}")],
               "--out", tmp_path / "closes.json")
    doc = _json(tmp_path / "closes.json", "mavp.bench_conveyor_closes")
    assert doc["demos"]["n"] == 2 and all(1.0 < t < 60.0 for t in doc["demos"]["close_t_range_s"]), out
    assert sorted(doc["rollouts"]) == [f"cell {k}" for k in range(len(evals))]
    assert all(r["n"] == 1 and r["closed"] == len(r["rows"]) for r in doc["rollouts"].values())


def _learning_curves_module():
    """benchmarks/bench_learning_curves.py as a module (benchmarks/ is not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("blc", BENCHMARKS / "bench_learning_curves.py")
    blc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(blc)
    return blc


def test_learning_curves_encoder_fields_give_the_points_their_own_encoder():
    """``--encoder``: a frozen profile's encoder with changed fields is another encoder unit, so
    every training on it is another unit; a profile without one, or a field PretrainConfig lacks,
    is refused before anything runs."""
    from mavp.eval.units import closure

    blc = _learning_curves_module()
    want = [("disassemble_and_deliver", "velocity", 100, "on")]

    def encoders(pts):
        return [u for u in closure([pts[0][-1]]) if u.stage == "encoder"]

    base = blc.points("quick-frozen", want, None)
    big = blc.points("quick-frozen", want, None, {"feature_pool": None}, 0.0, {"image_size": [256, 192]})
    (enc_base,), (enc_big,) = encoders(base), encoders(big)
    assert enc_big.config["image_size"] == [256, 192] and "image_size" not in enc_base.config
    assert enc_big.key != enc_base.key and big[0][-1].key != base[0][-1].key
    with pytest.raises(ValueError, match="quick-frozen"):
        blc.points("quick", want, None, None, 0.0, {"image_size": [256, 192]})
    with pytest.raises(ValueError, match=r"unknown PretrainConfig fields \['image_width'\]; choose from"):
        blc.points("quick-frozen", want, None, None, 0.0, {"image_width": 256})


def test_learning_curves_ensemble_newest_gives_new_evals_of_the_same_trainings():
    """``--ensemble-newest base``: the rollouts take the base from the newest chunk, so each point
    is a new eval unit on the very training the default points have; a family the profile does
    not ensemble, or an unknown part, is refused before anything runs."""
    blc = _learning_curves_module()
    want = [("disassemble_and_deliver", "velocity", 100, "on")]
    (*_, plain), = blc.points("quick", want, None)
    (*_, newest), = blc.points("quick", want, None, ensemble_newest="base")
    assert newest.config["ensemble_newest"] == ["base"] and "ensemble_newest" not in plain.config
    assert newest.key != plain.key and newest.deps[0].key == plain.deps[0].key
    with pytest.raises(ValueError, match="ensembles \\['act'\\], not 'dp'"):
        blc.points("quick", [("disassemble_and_deliver", "velocity", 100, "on", "dp")], None, ensemble_newest="base")
    with pytest.raises(ValueError, match="unknown action parts \\['wheels'\\]"):
        blc.points("quick", want, None, ensemble_newest="wheels")


def test_learning_curves_first_park_ignores_a_pose_controllers_jitter():
    """``first_stop``: the first frame after driving from which the base stays within 1.5 cm
    for a second; 2 cm/s corrections while parked do not count as driving on."""
    blc = _learning_curves_module()
    t = np.arange(60)
    x = np.minimum(t, 20) * 0.03 + np.where(t > 20, 0.002 * np.sin(t), 0.0)  # drive 3 cm/step, then jitter
    poses = np.c_[x, np.zeros(60), np.zeros(60)]
    assert blc.first_stop(poses, 10.0) == 20
    assert blc.first_stop(poses[:15], 10.0) is None  # still driving
    assert blc.first_stop(np.zeros((30, 3)), 10.0) is None  # never moved


def test_command_drift_is_zero_for_a_base_that_executes_its_commands_and_the_shortfall_otherwise():
    blc = _learning_curves_module()
    hz, n = 10.0, 40
    cmd = np.tile([0.2, 0.05, 0.1], (n, 1))  # forward, left and turning, body frame

    def drive(gain: float) -> np.ndarray:
        poses = [np.array([1.0, -2.0, 0.3])]
        for vx, vy, wz in gain * cmd[:-1]:
            x, y, yaw = poses[-1]
            c, s = np.cos(yaw), np.sin(yaw)
            poses.append(np.array([x + (c * vx - s * vy) / hz, y + (s * vx + c * vy) / hz, yaw + wz / hz]))
        return np.array(poses)

    assert np.allclose(blc.command_drift(drive(1.0), cmd, hz, n - 1), 0.0, atol=1e-9)
    short = blc.command_drift(drive(0.9), cmd, hz, n - 1)  # a base 10% slow: the commands would have gone further
    assert short[0] > 0 and np.isclose(short[2], np.degrees(0.1 * 0.1 * (n - 1) / hz))


def test_start_yaw_kept_is_one_for_a_base_that_never_turns_and_zero_for_one_that_corrects():
    blc = _learning_curves_module()
    start = np.array([-9.0, -4.0, 0.5, 3.0, 8.0])
    assert blc.start_yaw_kept(start, start + 0.3) == pytest.approx(1.0)
    assert blc.start_yaw_kept(start, np.full(5, 0.4)) == pytest.approx(0.0, abs=1e-9)
    assert blc.start_yaw_kept(start, 0.5 * start) == pytest.approx(0.5)
    assert blc.start_yaw_kept(start[:2], start[:2]) is None and blc.start_yaw_kept(np.zeros(5), start) is None


def test_learning_curves_overrides_name_a_recipe_apart_from_the_default():
    """``--overrides``: values parsed as JSON where they are JSON; the points' training units get
    new keys and labels, the default recipe's keep theirs (the cache of earlier runs stays valid)."""
    blc = _learning_curves_module()
    assert blc.parse_overrides("lr=3e-4, act.d_model=192,encoder.frozen=null,schedule=cosine") == {
        "lr": 3e-4, "act.d_model": 192, "encoder.frozen": None, "schedule": "cosine"}
    assert blc.parse_overrides('cameras=["head_left","head_right"],lr=1e-3') == {
        "cameras": ["head_left", "head_right"], "lr": 1e-3}
    assert blc.parse_overrides(None) == {}
    with pytest.raises(ValueError, match="key=value"):
        blc.parse_overrides("lr")
    wanted = [("disassemble_and_deliver", "map-pose-aug", 4, "on")]
    (*_, plain), = blc.points("tiny", wanted, None)
    (*_, again), = blc.points("tiny", wanted, None, {})
    (*_, fast), = blc.points("tiny", wanted, None, {"lr": 3e-4})
    assert plain.key == again.key and fast.key != plain.key
    train = fast.deps[0]
    assert train.config["overrides"]["lr"] == 3e-4 and "pose_noise_sigma" in train.config["overrides"]
    assert train.label.endswith("(lr=0.0003)") and train.deps == plain.deps[0].deps
    # the park hold is an eval setting: same training, its own eval key; off keeps the key
    (*_, held), = blc.points("tiny", wanted, None, None, 0.04)
    (*_, off), = blc.points("tiny", wanted, None, None, 0.0)
    assert off.key == plain.key and held.key != plain.key and held.deps[0].key == plain.deps[0].key
    assert held.config["park_hold_m"] == 0.04


def test_missed_closes_take_each_failed_rollouts_first_close_that_held_nothing():
    blc = _learning_curves_module()

    def close(held, off):
        return {"t": 1.0, "side": "right", "object": "peg", "held": held, "distance_cm": float(np.linalg.norm(off)),
                "offset_cm": off}

    rollouts = [
        {"success": True, "closes": [close("peg", [0, 0, 0])]},
        {"success": False, "closes": [close("peg", [0, 0, 0]), close(None, [0, -3, 2]), close(None, [9, 9, 9])]},
        {"success": False, "closes": [close(None, [1, -5, 2])]},
        {"success": False, "closes": []},  # never closed
    ]
    out = blc.missed_closes(rollouts)
    assert out["missed"] == 2 and out["rollouts"][0] is None and out["rollouts"][3] is None
    assert out["rollouts"][1]["offset_cm"] == [0, -3, 2]
    assert out["median_offset_cm"] == [0.5, -4.0, 2.0]
    assert blc.missed_closes([{"success": False, "trajectory": []}]) == {}  # recorded before close events


def test_missed_releases_take_each_failed_rollouts_last_release_at_a_named_point():
    blc = _learning_curves_module()

    def release(target, off):
        return {"t": 1.0, "side": "right", "object": "bag", "position_m": [0, 0, 1], "target": target,
                "target_cm": None if off is None else float(np.linalg.norm(off)), "offset_cm": off}

    rollouts = [
        {"success": True, "releases": [release("hook", [0, 0, 0])]},
        {"success": False, "releases": [release("hook", [9, 9, 9]), release("hook", [3, 0, 2]), release(None, None)]},
        {"success": False, "releases": [release("hook", [1, -1, 4])]},
        {"success": False, "releases": [release(None, None)]},  # let go only where the task names no point
    ]
    out = blc.missed_releases(rollouts)
    assert out["missed"] == 2 and out["rollouts"][0] is None and out["rollouts"][3] is None
    assert out["rollouts"][1]["offset_cm"] == [3, 0, 2]
    assert out["median_offset_cm"] == [2.0, -0.5, 3.0]
    assert blc.missed_releases([{"success": False, "closes": []}]) == {}  # recorded before release events


def test_learning_curves_points_name_their_policy_family():
    """A point's fifth field picks DP or FM (default ACT); the family's training unit is the one
    ``mavp bench q7`` trains (same key), and an unknown family is refused with the valid ones."""
    from mavp.eval.experiments import PROFILES, train_unit

    blc = _learning_curves_module()
    wanted = blc.parse_points("disassemble_and_deliver:map-pose-aug:4:on:fm,disassemble_and_deliver:velocity:4:on")
    assert [w[4] for w in wanted] == ["fm", "act"]
    (*fm, fm_eval), (*act, _) = blc.points("tiny", wanted, None)
    assert fm[4] == "fm" and act[4] == "act" and fm_eval.deps[0].config["policy"] == "fm"
    from dataclasses import replace

    q7 = train_unit(replace(PROFILES["tiny"], map_frame="ground-truth", steps=4), "disassemble_and_deliver",
                    "map-pose-aug", "fm")
    assert fm_eval.deps[0].key == q7.key
    with pytest.raises(ValueError, match=r"act\|dp\|fm"):
        blc.parse_points("disassemble_and_deliver:velocity:4:on:diffusion")


@pytest.mark.slow
def test_encoder(loc_dataset, tmp_path):
    """Two pretraining steps on 16 frames of the session's recording, then both recipes 4 steps."""
    _run("bench_encoder.py", "--data", loc_dataset.root, "--pretrain-steps", 2, "--image-size", "64x48",
         "--max-images", 16, "--steps", 4, "--repeats", 1, "--work", tmp_path / "work", "--out", tmp_path / "enc.json")
    doc = json.loads((tmp_path / "enc.json").read_text())
    assert doc["versions"]["mujoco"] and "bench" in doc
