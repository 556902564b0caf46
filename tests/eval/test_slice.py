"""The early-gate slice end to end on a tiny configuration: record -> relabel -> train ->
closed-loop evaluation, through the CLI, with every reported metric present (the gate and the
demo themselves: test_gate.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from mavp.cli.main import app
from mavp.data import Dataset, dataset_info

runner = CliRunner()


def _ok(args):
    result = runner.invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("slice")
    data, data_map, run = root / "data", root / "data_map", root / "run"
    _ok(["sim", "record", "--task", "disassemble_and_deliver", "--episodes", "2", "--out", str(data),
         "--workers", "2"])
    _ok(["relabel", str(data), "--ground-truth", "--out", str(data_map)])
    cfg = root / "train.yaml"
    cfg.write_text("overrides:\n  progress: false\n  d_model: 32\n  ff_dim: 64\n  checkpoint_every: 10\n")
    _ok(["train", str(data_map), "--variant", "map-pose", "--steps", "12", "--out", str(run), "--config", str(cfg)])
    return {"data": data, "data_map": data_map, "run": run, "root": root}


def test_recorded_dataset_is_complete(tiny):
    info = dataset_info(tiny["data"])
    assert info["schema"] == "mavp.dataset_info/1"
    assert info["episodes"] == 2 and info["successes"] == 2
    assert info["cameras"] == ["head_left", "head_right", "wrist_left", "wrist_right"]
    assert info["has_ground_truth"]
    ds = Dataset(tiny["data"])
    assert ds.calibration["stereo"]["baseline_m"] == pytest.approx(0.10)
    assert ds.mavp_meta("sim")["params_hash"].startswith("sha256:")
    assert ds.mavp_file_path("robot.urdf").read_text().startswith("<?xml")
    out = _ok(["dataset", "info", str(tiny["data"]), "--json"])
    assert json.loads(out)["episodes"] == 2


def test_relabelled_dataset_is_marked_as_ground_truth(tiny):
    ds = Dataset(tiny["data_map"])
    assert ds.mavp_meta("map")["source"] == "simulator-ground-truth"
    ep = ds.episode(0)
    gt = ds.ground_truth(0)["base_pose_world"]
    assert ep.frames["observation.base_pose_map"].shape == (ep.length, 3)
    assert abs(ep.frames["observation.base_pose_map"] - gt).max() < 1e-5


def test_eval_reports_every_metric(tiny, tmp_path):
    out = tmp_path / "ev"
    cfg = tmp_path / "eval.yaml"
    cfg.write_text("replan_every: 5\n")
    text = _ok(["eval", str(tiny["run"]), "--task", "disassemble_and_deliver", "--rollouts", "2", "--out", str(out),
                "--workers", "1", "--json", "--config", str(cfg)])
    res = json.loads(text[text.index("{"):])
    for key in ("schema", "run", "task", "policy", "variant", "controller", "localisation_mode", "pose_noise",
                "odometry", "rollouts", "successes", "success_rate", "success_ci95", "ci_method",
                "per_step_success", "position_rmse_cm", "yaw_rmse_deg", "localisation", "timing", "seeds"):
        assert key in res, key
    assert res["schema"] == "mavp.eval/1" and res["rollouts"] == 2 and res["seeds"] == [1000, 1001]
    assert res["position_rmse_cm"] is not None and res["timing"]["policy_ms_p50"] > 0
    assert res["timing"]["achieved_hz_p50"] > 0
    assert (out / "trajectories.png").stat().st_size > 1000
    assert json.loads((out / "eval.json").read_text()) == res


def test_print_config_and_bad_config(tiny, tmp_path):
    out = _ok(["eval", str(tiny["run"]), "--rollouts", "3", "--print-config"])
    assert "rollouts: 3" in out and "controller: ff+fb" in out
    bad = tmp_path / "bad.yaml"
    bad.write_text("rolouts: 3\n")
    result = runner.invoke(app, ["eval", str(tiny["run"]), "--config", str(bad)])
    assert result.exit_code != 0
    assert "unknown option" in str(result.exception)


def test_offline_pose_sensitivity_of_the_tiny_policy(tiny):
    from mavp.data import Dataset
    from mavp.eval.sensitivity import pose_sensitivity

    res = pose_sensitivity({"map-pose": tiny["run"]}, Dataset(tiny["data_map"]), frames=3, samples=2,
                           levels=("low", "high"))
    rows = res["runs"]["map-pose"]
    assert res["frames"] == 3 and rows["low"]["n"] == 6
    for lv in ("low", "high"):
        assert np.isfinite(rows[lv]["dp_cm_mean"]) and rows[lv]["dp_cm_mean"] >= 0
    assert rows["high"]["noise_cm"] == 4.0


def test_eval_writes_rollout_videos_on_request(tiny, tmp_path):
    import av

    from mavp.eval.rollout import EvalConfig, evaluate

    res = evaluate(EvalConfig(run=str(tiny["run"]), task="disassemble_and_deliver", rollouts=2, workers=1,
                              max_duration_s=0.5, video=1), out_dir=tmp_path, progress=False)
    assert res["rollouts"] == 2
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == ["rollout_1000.mp4"]  # only the first rollout
    with av.open(str(videos[0])) as c:
        frames = sum(1 for _ in c.decode(video=0))
    assert frames == 6  # the first observation and one per control step (0.5 s at 10 Hz)


def test_sessions_drive_back_without_resetting_the_robot(tiny, tmp_path):
    """Q8's protocol: the second trial of a session starts where the base drove back to under
    its own estimate (here the true pose), near a demonstration's start, not at a reset pose."""
    from mavp.data import features as F
    from mavp.eval.rollout import EvalConfig, evaluate

    res = evaluate(EvalConfig(run=str(tiny["run"]), task="disassemble_and_deliver", rollouts=3, workers=1,
                              max_duration_s=0.5, session_trials=2), out_dir=tmp_path, progress=False)
    s = res["sessions"]
    assert s["trials_per_session"] == 2 and s["sessions"] == 2 and len(s["success_by_trial"]) == 2
    assert s["returns"] == 1 and s["returns_reached"] == 1
    recs = json.loads((tmp_path / "rollouts.json").read_text())["rollouts"]
    assert [(r["session"], r["trial_in_session"]) for r in recs] == [(0, 0), (0, 1), (1, 0)]
    assert recs[0]["return"] is None and recs[1]["return"]["reached"]
    ds = Dataset(tiny["data_map"])
    starts = np.stack([ds.episode(i).frames[F.BASE_POSE_MAP][0] for i in ds.episode_indices])
    second = np.asarray(recs[1]["trajectory"][0])
    assert np.hypot(*(starts[:, :2] - second[:2]).T).min() < 0.04  # parked at a demo start (3 cm tolerance)
    with pytest.raises(ValueError, match="session_trials"):
        EvalConfig(run="x", task="disassemble_and_deliver", session_trials=0)


def test_eval_writes_a_rerun_recording_on_request(tiny, tmp_path):
    pytest.importorskip("rerun", reason="optional extra: pip install 'mavp[viz]'")
    from mavp.eval.rollout import EvalConfig, evaluate

    evaluate(EvalConfig(run=str(tiny["run"]), task="disassemble_and_deliver", rollouts=2, workers=1,
                        max_duration_s=0.5, rerun=1), out_dir=tmp_path, progress=False)
    files = sorted((tmp_path / "rerun").glob("*.rrd"))
    assert [f.name for f in files] == ["rollout_1000.rrd"]  # only the first rollout
    short = files[0].stat().st_size
    evaluate(EvalConfig(run=str(tiny["run"]), task="disassemble_and_deliver", rollouts=1, workers=1,
                        max_duration_s=1.5, rerun=1), out_dir=tmp_path / "longer", progress=False)
    assert (tmp_path / "longer" / "rerun" / "rollout_1000.rrd").stat().st_size > short > 10_000  # images per step


def test_rollouts_are_the_same_in_one_process_and_in_two(tiny, tmp_path):
    """A worker keeps its policy and simulator for its next batch of seeds (in one process:
    four batches of one seed); each rollout still depends on its seed alone."""
    from mavp.eval import rollout
    from mavp.eval.rollout import EvalConfig, evaluate

    cfg = dict(run=str(tiny["run"]), task="disassemble_and_deliver", rollouts=4, max_duration_s=1.0)
    one = evaluate(EvalConfig(**cfg, workers=1), out_dir=tmp_path / "one", progress=False)
    assert not rollout._SETUP  # released after an in-process evaluation
    two = evaluate(EvalConfig(**cfg, workers=2), out_dir=tmp_path / "two", progress=False)
    assert one["seeds"] == two["seeds"] == [1000, 1001, 1002, 1003]
    a, b = (json.loads((tmp_path / n / "rollouts.json").read_text())["rollouts"] for n in ("one", "two"))
    for ra, rb in zip(a, b, strict=True):
        assert ra["seed"] == rb["seed"] and ra["trajectory"] == rb["trajectory"] and ra["targets"] == rb["targets"]
        assert ra["closes"] == rb["closes"] and isinstance(ra["closes"], list)  # the simulator's close events
        assert ra["releases"] == rb["releases"] and isinstance(ra["releases"], list)


def test_pose_noise_as_a_multiple_of_the_localisation_sigma(tiny, tmp_path):
    """pose_noise_scale K perturbs the pose input by K x the Sigma the demos' relabel estimated
    (demos without one: tests/safety/test_cli_errors.py)."""
    from mavp.data.derive import derive_dataset
    from mavp.eval.rollout import EvalConfig, check_sources
    from mavp.policy.runtime import load_policy

    sigma = {"sigma_x_m": 0.006, "sigma_y_m": 0.007, "sigma_yaw_rad": 0.0004, "samples": 40}
    src = Dataset(tiny["data_map"])
    same = {i: {"observation.base_pose_map": src.episode(i).frames["observation.base_pose_map"]}
            for i in src.episode_indices}
    data = derive_dataset(src, tmp_path / "data", same, {"observation.base_pose_map": (3, ["x", "y", "yaw"])},
                          mavp_meta={"localisation_noise": sigma})
    cfg = tmp_path / "train.yaml"
    cfg.write_text("overrides:\n  progress: false\n  d_model: 32\n  ff_dim: 64\n")
    _ok(["train", str(data), "--variant", "map-pose", "--steps", "2", "--out", str(tmp_path / "run"),
         "--config", str(cfg)])
    policy = load_policy(tmp_path / "run")
    options = check_sources(EvalConfig(run=str(tmp_path / "run"), pose_noise_scale=2.0), policy)
    assert options.pose_noise_sigma == pytest.approx((0.012, 0.014, 0.0008))
    assert options.pose_noise == "none"
    assert check_sources(EvalConfig(run=str(tmp_path / "run")), policy).pose_noise_sigma is None
