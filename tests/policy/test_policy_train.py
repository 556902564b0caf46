import json
import pickle

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from tests.helpers.policy import TINY, make_episodes

from mavp.data import features as F
from mavp.policy import train as train_mod
from mavp.policy.checkpoint import latest_checkpoint, list_checkpoints
from mavp.policy.runtime import load_policy
from mavp.policy.samples import ArrayDataset
from mavp.policy.train import train_policy

SHORT = {**TINY, "checkpoint_every": 3, "log_every": 1}


@pytest.fixture(scope="module")
def overfit_run(tmp_path_factory):
    torch.set_num_threads(1)
    eps = make_episodes(3, length=20, seed=0)
    run = train_policy(eps, tmp_path_factory.mktemp("overfit"), variant="map-pose",
                       steps=400, seed=0, overrides=TINY)
    return run, eps


def _weights(run):
    return load_file(latest_checkpoint(run) / "model.safetensors")


def _assert_same_weights(a, b):
    wa, wb = _weights(a), _weights(b)
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k


def test_act_overfits_a_tiny_dataset(overfit_run):
    run, _ = overfit_run
    rows = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    train_rows = [r for r in rows if "loss" in r]
    assert train_rows[-1]["step"] == 400
    assert train_rows[-1]["loss"] * 10 <= train_rows[0]["loss"]
    assert all(r["samples_per_s"] > 0 for r in train_rows)


def test_predictions_are_in_physical_units(overfit_run):
    run, eps = overfit_run
    policy = load_policy(run)
    assert policy.variant == "map-pose" and policy.spec.base_is_pose
    assert policy.chunk_size == 6 and policy.cameras == ("head_left", "wrist_left",
                                                          "wrist_right")
    arm_err, pose_err = [], []
    for ep in eps:
        for t in (2, 9, 16):
            out = policy.predict({
                "images": {c: ep.images[c][t] for c in policy.cameras},
                "state": ep.frames[F.STATE][t], "base_pose": ep.frames[F.BASE_POSE_MAP][t]})
            assert out["arm"].shape == (6, 14) and out["base"].shape == (6, 3)
            assert out["gripper"].shape == (6, 2) and out["torso"].shape == (6, 2)
            arm_err.append(np.abs(out["arm"][0] - F.action_part(ep.frames, F.ARM)[t]).mean())
            pose_err.append(np.abs(out["base"][0, :2] - ep.frames[F.BASE_POSE_MAP][t + 1, :2]))
    assert np.mean(arm_err) < 0.05                             # rad; joints swing +-0.5
    assert np.mean(pose_err) < 0.05                            # m; poses span ~2 m


def test_resume_in_two_steps_equals_one_uninterrupted_run(tmp_path):
    eps = make_episodes(3, length=16, seed=1)
    over = {**SHORT, "schedule": "constant", "image_shift_px": 2, "dropout": 0.1}
    whole = train_policy(eps, tmp_path / "whole", steps=6, overrides=over)
    split = tmp_path / "split"
    train_policy(eps, split, steps=3, overrides=over)
    assert [p.name for p in list_checkpoints(split)] == ["step_0000003"]
    train_policy(eps, split, steps=6, overrides=over)
    assert latest_checkpoint(split).name == "step_0000006"
    _assert_same_weights(whole, split)
    rows = [json.loads(ln)["step"] for ln in (split / "metrics.jsonl").read_text().splitlines()]
    assert rows == list(range(1, 7))


def test_killed_run_resumes_from_its_last_checkpoint(tmp_path, monkeypatch):
    eps = make_episodes(3, length=16, seed=2)
    over = {**SHORT, "schedule": "cosine", "warmup_steps": 2, "image_shift_px": 2}
    whole = train_policy(eps, tmp_path / "whole", steps=8, overrides=over)
    killed = tmp_path / "killed"
    lr_at = train_mod._lr_at

    def dies_at_step_5(step, tcfg):
        if step == 5:
            raise KeyboardInterrupt("simulated kill")
        return lr_at(step, tcfg)

    monkeypatch.setattr(train_mod, "_lr_at", dies_at_step_5)
    with pytest.raises(KeyboardInterrupt):
        train_policy(eps, killed, steps=8, overrides=over)
    monkeypatch.setattr(train_mod, "_lr_at", lr_at)
    assert latest_checkpoint(killed).name == "step_0000003"
    train_policy(eps, killed, steps=8, overrides=over)
    _assert_same_weights(whole, killed)
    steps = [json.loads(ln)["step"] for ln in (killed / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 9))                         # no row twice
    before = latest_checkpoint(killed).stat().st_mtime_ns
    train_policy(eps, killed, steps=8, overrides=over)        # finished: nothing to do
    assert latest_checkpoint(killed).stat().st_mtime_ns == before


def test_seed_decides_the_result(tmp_path):
    eps = make_episodes(3, length=12, seed=3)
    a = train_policy(eps, tmp_path / "a", steps=3, seed=5, overrides=SHORT)
    b = train_policy(eps, tmp_path / "b", steps=3, seed=5, overrides=SHORT)
    c = train_policy(eps, tmp_path / "c", steps=3, seed=6, overrides=SHORT)
    _assert_same_weights(a, b)
    assert not torch.equal(_weights(a)["action_head.weight"], _weights(c)["action_head.weight"])


def test_checkpoint_loads_without_pickle(overfit_run, monkeypatch):
    run, _ = overfit_run
    suffixes = {p.suffix for p in run.rglob("*") if p.is_file()}
    assert suffixes <= {".json", ".jsonl", ".safetensors"}

    def forbidden(*args, **kwargs):
        raise AssertionError("pickle used")

    monkeypatch.setattr(torch, "load", forbidden)
    monkeypatch.setattr(pickle, "load", forbidden)
    monkeypatch.setattr(pickle, "loads", forbidden)
    policy = load_policy(run)
    assert policy.step_trained == 400


def test_config_records_the_run(tmp_path):
    eps = make_episodes(6, length=10, seed=4, failed=(2,))
    the_map = {"path": "/maps/room", "sha256": "ab" * 32}
    sigma = {"sigma_x_m": 0.01, "sigma_y_m": 0.02, "sigma_yaw_rad": 0.003, "samples": 10}
    ds = ArrayDataset(eps, meta={"map": the_map, "localisation_noise": sigma})
    run = train_policy(ds, tmp_path / "run", variant="map-pose-aug", steps=2,
                       overrides={**SHORT, "eval_every": 1})
    cfg = json.loads((run / "config.json").read_text())
    assert (cfg["policy"], cfg["variant"], cfg["preset"]) == ("act", "map-pose-aug", "cpu")
    assert cfg["map"] == the_map and cfg["dataset"] == "<in-memory>"
    assert cfg["pose_noise"] == {"sigma_x_m": 0.01, "sigma_y_m": 0.02, "sigma_yaw_rad": 0.003}
    assert cfg["hyper"]["act"]["d_model"] == 32 and cfg["hyper"]["train"]["steps"] == 2
    assert cfg["hyper"]["train"]["lr"] == TINY["lr"]
    assert cfg["episodes"]["skipped_failed"] == [2]
    assert len(cfg["episodes"]["val"]) == 1
    assert sorted(cfg["episodes"]["train"] + cfg["episodes"]["val"]) == [0, 1, 3, 4, 5]
    rows = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    assert any("val_l1" in r and np.isfinite(r["val_arm_mae_rad"]) for r in rows)
    assert json.loads((run / "stats.json").read_text())["schema"] == "mavp.policy_stats/1"


def test_clear_errors_before_training(tmp_path):
    eps = make_episodes(2, length=8, seed=5)
    with pytest.raises(ValueError, match="pose_noise_sigma"):
        train_policy(eps, tmp_path / "a", variant="map-pose-aug", steps=1, overrides=SHORT)
    with pytest.raises(ValueError, match=r"unknown override 'act.d_modle': act has no field 'd_modle'; "
                                         r"its fields: \[.*'d_model'"):
        train_policy(eps, tmp_path / "b", steps=1, overrides={"act.d_modle": 8})
    # another family's section (a recipe written for DP, given to an ACT training) names the sections there are
    with pytest.raises(ValueError, match=r"unknown override 'dp.n_obs_steps': the sections of a 'act' training are "
                                         r"\['encoder', 'act', 'train', 'variant'\]"):
        train_policy(eps, tmp_path / "b", steps=1, overrides={"dp.n_obs_steps": 2})
    with pytest.raises(RuntimeError, match="CUDA"):
        if torch.cuda.is_available():
            raise RuntimeError("CUDA present: nothing to check")
        train_policy(eps, tmp_path / "c", steps=1, preset="paper")
    train_policy(eps, tmp_path / "d", steps=1, overrides=SHORT)
    with pytest.raises(ValueError, match="different arguments"):
        train_policy(eps, tmp_path / "d", variant="velocity", steps=2, overrides=SHORT)
    for ep in eps:
        del ep.frames[F.BASE_POSE_MAP]
    with pytest.raises(KeyError, match="mavp relabel"):
        train_policy(eps, tmp_path / "e", steps=1, overrides=SHORT)
    with pytest.raises(ValueError, match="no usable episodes"):
        train_policy(make_episodes(1, failed=(0,)), tmp_path / "f", steps=1, overrides=SHORT)


def test_auto_autocast_takes_bf16_only_where_the_hardware_has_it(tmp_path):
    """The presets' "auto": bf16 on a CPU with AVX512-BF16 or AMX, fp32 elsewhere (emulated
    bf16 is far slower than fp32); what it came to is in the run's config.json."""
    from mavp.policy.presets import TrainConfig, resolve, resolve_autocast

    native = torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    assert resolve_autocast("auto", "cpu") == ("bf16" if native else "none")
    assert resolve_autocast("none", "cpu") == "none" and resolve_autocast("bf16", "cpu") == "bf16"
    if not torch.cuda.is_available():
        assert resolve_autocast("auto", "cuda") == "none"
    assert resolve("act", "cpu")["train"]["autocast"] == "auto"
    with pytest.raises(ValueError, match="autocast must be one of"):
        TrainConfig(autocast="fp16")
    eps = make_episodes(2, length=10, seed=7)
    run = train_policy(eps, tmp_path / "auto", steps=2, overrides={**SHORT, "autocast": "auto"})
    assert json.loads((run / "config.json").read_text())["autocast"] == resolve_autocast("auto", "cpu")


def test_bf16_autocast_trains_and_loads(tmp_path):
    eps = make_episodes(2, length=10, seed=6)
    run = train_policy(eps, tmp_path / "bf16", steps=4, overrides={**SHORT, "autocast": "bf16"})
    rows = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    assert all(np.isfinite(r["loss"]) for r in rows)
    for w in _weights(run).values():
        assert w.dtype == torch.float32                       # autocast keeps fp32 weights
    out = load_policy(run).predict({"images": {c: eps[0].images[c][0] for c in
                                               ("head_left", "wrist_left", "wrist_right")},
                                    "state": eps[0].frames[F.STATE][0],
                                    "base_pose": eps[0].frames[F.BASE_POSE_MAP][0]})
    assert np.isfinite(out["arm"]).all()


def test_resume_keeps_the_recorded_hyperparameters(tmp_path, monkeypatch):
    eps = make_episodes(3, length=10, seed=8)
    run = train_policy(eps, tmp_path / "run", steps=2, overrides=SHORT)
    from mavp.policy import presets

    changed = {**presets.PRESETS["cpu"], "train": {**presets.PRESETS["cpu"]["train"],
                                                   "weight_decay": 0.5}}
    monkeypatch.setitem(presets.PRESETS, "cpu", changed)      # the preset changes later on
    train_policy(eps, run, steps=4, overrides={**SHORT, "progress": True})
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["hyper"]["train"]["weight_decay"] == 1e-4 and cfg["hyper"]["train"]["steps"] == 4
    assert latest_checkpoint(run).name == "step_0000004"
