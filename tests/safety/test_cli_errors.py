"""Every bad config value, argument and damaged input is one line naming it, before any work;
a traceback only with --debug; Ctrl-C keeps finished work and says so (issue 30)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest
from tests.helpers.safety import one_line_error, run_mavp

CASES = [  # (command, config file text, what the one line must name)
    (["map", "build", "{data}", "--out", "{out}"], "map: {bogus: 1}", ["map: unknown MapConfig field(s) bogus",
                                                                     "known: arm_mask_dilate_px"]),
    (["map", "build", "{data}", "--out", "{out}"], 'map: "abc"', ["option map: expected a mapping"]),
    (["map", "build", "{data}", "--out", "{out}"], "map: {max_turn_deg: abc}", ["map.max_turn_deg: expected float"]),
    (["relabel", "{data}", "--ground-truth", "--out", "{out}"], "localiser: {bogus: 1}",
     ["localiser: unknown LocaliserConfig field(s) bogus"]),
    (["relabel", "{data}", "--ground-truth", "--out", "{out}"], "alignment: [1]", ["option alignment"]),
    (["map", "evaluate", "{data}", "{data}"], "localiser: {bogus: 1}", ["localiser: unknown LocaliserConfig"]),
    (["train", "{data}", "--out", "{out}"], "overrides: [1, 2]", ["option overrides: expected a mapping"]),
    (["train", "{data}", "--out", "{out}"], "overrides: {lr: fast}", ["overrides: train.lr: expected float",
                                                                      "'fast'"]),
    (["train", "{data}", "--out", "{out}"], "overrides: {bogus: 1}", ["overrides: override 'bogus' names no field"]),
    (["train", "{data}", "--out", "{out}"], "steps: many", ["option steps: expected an integer"]),
    (["sim", "record", "--out", "{out}"], "episodes: abc", ["option episodes: expected an integer, got 'abc'"]),
    (["sim", "record", "--out", "{out}"], "resume: maybe", ["option resume: expected true or false"]),
    (["eval", "{data}", "--out", "{out}"], "rollouts: [3]", ["option rollouts: expected an integer"]),
    (["eval", "{data}", "--out", "{out}"], "replan_every: soon", ["option replan_every: expected an integer"]),
    (["eval", "{data}", "--out", "{out}"], "park_hold_m: far", ["option park_hold_m: expected"]),
]


@pytest.mark.parametrize("args, text, expected", CASES, ids=[f"{c[0][0]}-{c[1]}" for c in CASES])
def test_a_bad_config_value_is_one_line_naming_file_and_option(args, text, expected, tmp_path, monkeypatch, capsys):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(text + "\n")
    out = tmp_path / "out"
    fill = {"data": str(tmp_path / "no-data"), "out": str(out)}
    code, _, err = run_mavp(monkeypatch, capsys, *[a.format(**fill) for a in args], "--config", cfg)
    one_line_error(code, err, str(cfg), *expected)
    assert not out.exists()                            # before any work: not even the folder


def test_a_truncated_checkpoint_is_one_line(run, tmp_path, monkeypatch, capsys):
    import shutil

    from mavp.policy.checkpoint import CheckpointError, latest_checkpoint
    from mavp.policy.runtime import load_policy

    damaged = tmp_path / "run"
    shutil.copytree(run, damaged)
    weights = latest_checkpoint(damaged) / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="model.safetensors: checksum mismatch"):
        load_policy(damaged)
    code, _, err = run_mavp(monkeypatch, capsys, "eval", damaged, "--rollouts", "1", "--out", tmp_path / "ev")
    one_line_error(code, err, str(weights), "the checkpoint is damaged")


def test_a_broken_state_json_is_one_line(run, tmp_path, monkeypatch, capsys):
    import shutil

    from mavp.policy.checkpoint import latest_checkpoint

    damaged = tmp_path / "run"
    shutil.copytree(run, damaged)
    state_path = latest_checkpoint(damaged) / "state.json"
    state = json.loads(state_path.read_text())
    del state["config"]
    state_path.write_text(json.dumps(state))
    code, _, err = run_mavp(monkeypatch, capsys, "eval", damaged, "--rollouts", "1", "--out", tmp_path / "ev")
    one_line_error(code, err, str(state_path), "keys ['config'] are missing")
    state_path.write_text("{not json")
    code, _, err = run_mavp(monkeypatch, capsys, "eval", damaged, "--rollouts", "1", "--out", tmp_path / "ev")
    one_line_error(code, err, str(state_path), "not readable JSON")


def test_an_unexpected_error_is_one_line_unless_debug(synthetic, monkeypatch, capsys):
    import mavp.data

    def bug(*args, **kwargs):
        raise TypeError("a bug")

    monkeypatch.setattr(mavp.data, "dataset_info", bug)
    code, _, err = run_mavp(monkeypatch, capsys, "dataset", "info", synthetic)
    assert code == 1 and "Traceback" not in err
    assert err.strip() == "mavp: error: TypeError: a bug (rerun with --debug for the traceback)"
    for args in (["--debug", "dataset", "info", synthetic], ["dataset", "info", synthetic, "--debug"]):
        monkeypatch.setattr(sys, "argv", ["mavp", *map(str, args)])
        from mavp.cli.main import main

        with pytest.raises(TypeError, match="a bug"):
            main()


def test_ctrl_c_says_finished_work_is_kept(synthetic, monkeypatch, capsys):
    import mavp.data
    import mavp.sim.record

    def interrupted(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)

    # Python's own Ctrl-C handler, whatever an earlier test in this process left installed
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        monkeypatch.setattr(mavp.data, "dataset_info", interrupted)
        code, _, err = run_mavp(monkeypatch, capsys, "dataset", "info", synthetic)
        assert code == 130
        assert "mavp: interrupted; finished work is kept (rerun the same command" in err and "Traceback" not in err
        monkeypatch.setattr(mavp.sim.record, "record_dataset", interrupted)
        code, _, err = run_mavp(monkeypatch, capsys, "sim", "record", "--out", synthetic.parent / "rec")
        assert code == 130 and "finished work is kept (rerun with --resume to continue)" in err
    finally:
        signal.signal(signal.SIGINT, previous)


def test_pool_workers_print_no_traceback_on_ctrl_c(tmp_path):
    """Ctrl-C reaches the whole process group; the workers leave it to the parent."""
    script = tmp_path / "pool.py"
    script.write_text(textwrap.dedent("""
        import signal, sys, time
        from mavp.parallel import worker_pool

        def slow_interrupt(*args):  # give a worker that did not ignore SIGINT time to print
            time.sleep(1.0)
            raise KeyboardInterrupt

        if __name__ == "__main__":
            signal.signal(signal.SIGINT, slow_interrupt)
            try:
                with worker_pool(2) as pool:
                    pool.apply(time.sleep, (0.1,))
                    print("ready", flush=True)
                    pool.map(time.sleep, [30, 30], chunksize=1)
            except KeyboardInterrupt:
                print("parent interrupted", file=sys.stderr, flush=True)
    """))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        import time

        time.sleep(1.0)  # both workers asleep in their task
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert "parent interrupted" in err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err


@pytest.mark.parametrize("args, expected", [
    (["eval", "{run}", "--rollouts", "1", "--pose-noise", "bogus"], "pose_noise must be one of"),
    (["eval", "{run}", "--rollouts", "1", "--pose-noise-model", "bogus"], "pose_noise_model must be one of"),
    (["eval", "{run}", "--rollouts", "1", "--pose-noise-scale", "-1"], "pose_noise_scale must be finite and >= 0"),
    (["eval", "{run}", "--rollouts", "1", "--pose-noise", "low", "--pose-noise-scale", "1"], "not both"),
    (["eval", "{run}", "--rollouts", "1", "--pose-noise-scale", "2"], "not relabelled by map localisation"),
    (["eval", "{run}", "--rollouts", "1", "--workers", "-1"], "workers must be >= 0"),
    (["eval", "{run}", "--rollouts", "1", "--ensemble-newest", "base"], "ensemble_newest needs temporal ensembling"),
    (["eval", "{run}", "--rollouts", "1", "--temporal-ensemble", "--ensemble-newest", "base,wheels"],
     "unknown action parts ['wheels']; choose from ['base', 'torso', 'arm', 'gripper']"),
    (["sim", "record", "--out", "{out}", "--workers", "-3"], "--workers must be >= 0"),
    (["relabel", "{data}", "--ground-truth", "--out", "{out}", "--every", "0"], "--every and --workers must be >= 1"),
    (["train", "{data}", "--out", "{out}", "--steps", "0"], "--steps must be >= 1"),
    (["map", "evaluate", "{data}", "{data}", "--queries", "0"], "--queries must be >= 1"),
])
def test_a_bad_argument_is_one_line_before_any_work(args, expected, run, synthetic, tmp_path, monkeypatch, capsys):
    import mavp.eval.rollout as rollout

    def must_not_run(*a, **k):
        raise AssertionError("work started before the arguments were checked")

    monkeypatch.setattr(rollout, "_worker", must_not_run)
    monkeypatch.setattr("mavp.sim.env.SimEnv", must_not_run)
    fill = {"run": str(run), "data": str(synthetic), "out": str(tmp_path / "out")}
    code, _, err = run_mavp(monkeypatch, capsys, *[a.format(**fill) for a in args])
    one_line_error(code, err, expected)
    assert not (tmp_path / "out").exists()
