"""Diffusion Policy and Flow Matching on the shared DiT: overfitting, physical-unit chunks for
every variant, reproducible sampling, EMA through checkpoints and resume, observation history."""

import json
import pickle

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from tests.helpers.policy import TINY_DIT, make_episodes

from mavp.data import features as F
from mavp.policy.checkpoint import latest_checkpoint
from mavp.policy.families import build_policy
from mavp.policy.presets import resolve
from mavp.policy.runtime import load_policy
from mavp.policy.samples import ArrayDataset, BatchMaker, FrameTable
from mavp.policy.train import train_policy
from mavp.policy.variants import VARIANTS, get_variant

FAMILIES = ("dp", "fm")
SHORT = {**TINY_DIT, "checkpoint_every": 3, "log_every": 1}
SIGMA = {"sigma_x_m": 0.01, "sigma_y_m": 0.01, "sigma_yaw_rad": 0.005, "samples": 10}


def _obs(ep, t, cams, pose=True):
    return {"images": {c: ep.images[c][t] for c in cams}, "state": ep.frames[F.STATE][t],
            "base_pose": ep.frames[F.BASE_POSE_MAP][t] if pose else None}


@pytest.fixture(scope="module")
def overfit_runs(tmp_path_factory):
    torch.set_num_threads(1)
    eps = make_episodes(3, length=20, seed=0)
    root = tmp_path_factory.mktemp("dit_overfit")
    runs = {f: train_policy(eps, root / f, policy=f, variant="map-pose", steps=400, seed=0,
                            overrides={**TINY_DIT, "prediction_type": "sample"})
            for f in FAMILIES}
    return runs, eps


@pytest.mark.parametrize("family", FAMILIES)
def test_overfits_a_tiny_dataset(overfit_runs, family):
    runs, eps = overfit_runs
    rows = [json.loads(ln) for ln in (runs[family] / "metrics.jsonl").read_text().splitlines()]
    train_rows = [r for r in rows if "loss" in r]
    assert train_rows[-1]["step"] == 400
    assert train_rows[-1]["loss"] * 10 <= train_rows[0]["loss"]
    policy = load_policy(runs[family])                 # EMA weights, sampled chunks
    arm_err, pose_err = [], []
    for ep in eps:
        for t in (2, 9, 16):
            out = policy.predict(_obs(ep, t, policy.cameras))
            arm_err.append(np.abs(out["arm"][0] - F.action_part(ep.frames, F.ARM)[t]).mean())
            pose_err.append(np.abs(out["base"][0, :2] - ep.frames[F.BASE_POSE_MAP][t + 1, :2]))
    assert np.mean(arm_err) < 0.1                      # rad; joints swing +-0.5
    assert np.mean(pose_err) < 0.1                     # m; poses span ~2 m


@pytest.mark.parametrize("family", FAMILIES)
def test_sampling_is_reproducible_with_a_seed(overfit_runs, family):
    runs, eps = overfit_runs
    obs = _obs(eps[1], 5, ("head_left", "wrist_left", "wrist_right"))
    a = load_policy(runs[family], seed=3).predict(obs)["arm"]
    b = load_policy(runs[family], seed=3).predict(obs)["arm"]
    c = load_policy(runs[family], seed=4).predict(obs)["arm"]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    policy = load_policy(runs[family], seed=3)
    policy.predict(obs)
    policy.reset(seed=3)                               # restarts the sampling stream
    np.testing.assert_array_equal(policy.predict(obs)["arm"], a)


def test_checkpoint_holds_the_ema_and_loads_without_pickle(overfit_runs, monkeypatch):
    runs, _ = overfit_runs
    ckpt = latest_checkpoint(runs["dp"])
    suffixes = {p.suffix for p in runs["dp"].rglob("*") if p.is_file()}
    assert suffixes <= {".json", ".jsonl", ".safetensors"}
    live, ema = load_file(ckpt / "model.safetensors"), load_file(ckpt / "ema.safetensors")
    assert live.keys() == ema.keys()
    assert any(not torch.equal(live[k], ema[k]) for k in live)

    def forbidden(*args, **kwargs):
        raise AssertionError("pickle used")

    monkeypatch.setattr(torch, "load", forbidden)
    monkeypatch.setattr(pickle, "load", forbidden)
    monkeypatch.setattr(pickle, "loads", forbidden)
    policy = load_policy(runs["dp"])
    assert policy.step_trained == 400 and policy.action_steps == 4
    for k, v in policy.model.state_dict().items():
        assert torch.equal(v, ema[k]), k
    raw = load_policy(runs["dp"], use_ema=False)
    assert torch.equal(raw.model.state_dict()["dit.head.weight"], live["dit.head.weight"])


@pytest.mark.parametrize("family", FAMILIES)
def test_chunks_in_physical_units_for_every_variant(tmp_path, family):
    eps = make_episodes(2, length=8, seed=11)
    ds = ArrayDataset(eps, meta={"localisation_noise": SIGMA})
    lo = np.min([ep.frames[F.BASE_POSE_MAP][:, :2].min() for ep in eps]) - 0.5
    hi = np.max([ep.frames[F.BASE_POSE_MAP][:, :2].max() for ep in eps]) + 0.5
    for variant, spec in VARIANTS.items():
        run = train_policy(ds, tmp_path / variant, policy=family, variant=variant, steps=1,
                           overrides=TINY_DIT)
        policy = load_policy(run)
        out = policy.predict(_obs(eps[0], 3, policy.cameras, pose=spec.has_pose_input))
        assert {k: v.shape for k, v in out.items()} == {"base": (6, 3), "torso": (6, 2),
                                                       "arm": (6, 14), "gripper": (6, 2)}
        assert all(np.isfinite(v).all() for v in out.values())
        if spec.base_is_pose:
            assert (np.abs(out["base"][:, 2]) <= np.pi).all()
            if spec.base_action == "map-pose":   # metres of the map frame, not normalised
                assert ((out["base"][:, :2] > lo) & (out["base"][:, :2] < hi)).all()
    # the chunk is the normaliser's decoding of the sampled, normalised chunk
    policy.reset(seed=9)
    obs = _obs(eps[1], 2, policy.cameras)
    expected = policy.normalizer.decode("action", policy.model.predict(
        policy.prepare(obs), generator=torch.Generator().manual_seed(9))[0])
    np.testing.assert_allclose(policy.predict(obs)["arm"], expected[:, 5:19].numpy(),
                               atol=1e-6)


@pytest.mark.parametrize("family", FAMILIES)
def test_resume_continues_from_the_saved_step_with_the_ema(tmp_path, family):
    eps = make_episodes(3, length=16, seed=1)
    ds = ArrayDataset(eps, meta={"localisation_noise": SIGMA})
    over = {**SHORT, "schedule": "constant", "image_shift_px": 2, "dropout": 0.1}
    kw = {"policy": family, "variant": "map-pose-aug", "overrides": over}
    whole = train_policy(ds, tmp_path / "whole", steps=6, **kw)
    split = tmp_path / "split"
    train_policy(ds, split, steps=3, **kw)
    assert latest_checkpoint(split).name == "step_0000003"
    train_policy(ds, split, steps=6, **kw)
    assert latest_checkpoint(split).name == "step_0000006"
    for name in ("model", "ema"):
        a = load_file(latest_checkpoint(whole) / f"{name}.safetensors")
        b = load_file(latest_checkpoint(split) / f"{name}.safetensors")
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k]), (name, k)
    rows = [json.loads(ln)["step"] for ln in (split / "metrics.jsonl").read_text().splitlines()]
    assert rows == list(range(1, 7))


def test_two_observation_steps_in_training_and_at_runtime(tmp_path):
    eps = make_episodes(2, length=10, seed=12)
    spec = get_variant("map-pose")
    table = FrameTable(ArrayDataset(eps), [0, 1], spec, ("head_left",), (32, 24), False)
    np.testing.assert_array_equal(table.obs_rows(np.array([0, 1, 10, 15]), 2),
                                  [[0, 0], [0, 1], [10, 10], [14, 15]])
    batch = BatchMaker(table, table.compute_stats(horizon=6), 6, n_obs_steps=2)(np.array([3, 12]))
    assert batch["images"].shape == (2, 2, 1, 24, 32, 3) and batch["state"].shape == (2, 2, 18)
    assert batch["pose"].shape == (2, 2, 4) and batch["action"].shape == (2, 6, 22)

    run = train_policy(eps, tmp_path / "two", policy="fm", steps=2,
                       overrides={**TINY_DIT, "n_obs_steps": 2})
    policy = load_policy(run, seed=1)
    assert policy.n_obs_steps == 2
    first = policy.predict(_obs(eps[0], 0, policy.cameras))   # history [0, 0]
    policy.reset(seed=1)
    policy.observe(_obs(eps[0], 0, policy.cameras))
    again = policy.predict(_obs(eps[0], 0, policy.cameras))   # history [0, 0] again
    np.testing.assert_array_equal(first["arm"], again["arm"])
    policy.reset(seed=1)
    policy.observe(_obs(eps[0], 5, policy.cameras))
    other = policy.predict(_obs(eps[0], 0, policy.cameras))   # history [5, 0]
    assert not np.array_equal(first["arm"], other["arm"])


def test_samplers_match_a_plain_reference():
    spec = get_variant("velocity")
    torch.manual_seed(0)
    hyper = resolve("dp", "cpu", overrides={**TINY_DIT, "num_train_timesteps": 50})
    dp = build_policy("dp", hyper, spec).eval()
    assert dp.timesteps(5) == [49, 37, 24, 12, 0] and dp.timesteps(1) == [49]
    torch.manual_seed(0)
    fm = build_policy("fm", resolve("fm", "cpu", overrides={**TINY_DIT, "integrator": "midpoint",
                                                            "prediction_type": "velocity"}),
                      spec).eval()
    for p in fm.dit.parameters():                        # make the zero-initialised head speak
        p.data.add_(0.05 * torch.randn(p.shape))
    batch = {"images": torch.rand(2, 3, 3, 24, 32), "state": torch.randn(2, 18)}
    x0 = fm.initial_noise(batch, torch.Generator().manual_seed(5))
    mem, summary = fm.observation_memory(batch)

    def v(x, t):
        return fm.dit(x, torch.full((2,), t), mem, summary)

    with torch.no_grad():
        x = x0
        for t in (0.0, 0.5):                              # two midpoint steps, dt = 0.5
            x = x + 0.5 * v(x + 0.25 * v(x, t), t + 0.25)
        got = fm.predict(batch, torch.Generator().manual_seed(5), n_steps=2)
    torch.testing.assert_close(got, x)


def test_cpu_training_attention_equals_scaled_dot_product_attention():
    # Training on a CPU takes the explicit softmax (dit._Attention); inference takes torch's
    # kernel. Both must be the same attention, in value and in gradient.
    from mavp.policy.dit import _Attention

    torch.manual_seed(0)
    att = _Attention(32, 4, dropout=0.0)
    x, mem = torch.randn(3, 7, 32), torch.randn(3, 5, 32)
    for context in (None, mem):
        with torch.no_grad():
            ref = att(x, context)
        xg = x.clone().requires_grad_(True)
        got = att(xg, context)
        torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-6)
        got.square().sum().backward()
        ctx = x if context is None else context
        xr = x.clone().requires_grad_(True)
        with torch.nn.attention.sdpa_kernel(torch.nn.attention.SDPBackend.MATH):
            q = att.q(xr).view(3, 7, 4, 8).transpose(1, 2)
            kv = att.kv(xr if context is None else ctx).view(3, ctx.shape[1], 2, 4, 8).permute(2, 0, 3, 1, 4)
            y = torch.nn.functional.scaled_dot_product_attention(q, kv[0], kv[1])
            att.out(y.transpose(1, 2).reshape(3, 7, 32)).square().sum().backward()
        torch.testing.assert_close(xg.grad, xr.grad, rtol=1e-4, atol=1e-5)


def test_presets_follow_the_paper():
    for family in FAMILIES:
        paper = resolve(family, "paper")
        assert (paper["train"]["batch_size"], paper["train"]["lr"]) == (64, 2e-5)
        assert (paper[family]["chunk_size"], paper[family]["n_action_steps"],
                paper[family]["n_obs_steps"]) == (32, 24, 2)
        cpu = resolve(family, "cpu")
        assert (cpu[family]["chunk_size"], cpu[family]["n_action_steps"]) == (32, 24)
        assert cpu[family]["use_ema"] and cpu[family]["n_obs_steps"] == 1
    assert resolve("act", "paper")["train"]["batch_size"] == 32     # ACT's own setup
    with pytest.raises(ValueError, match="n_action_steps"):
        resolve("dp", "cpu", overrides={"n_action_steps": 40})
    with pytest.raises(ValueError, match="prediction_type"):
        resolve("fm", "cpu", overrides={"prediction_type": "epsilon"})
