"""Frozen encoders: pretraining, cached features, their invalidation, training on them."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file
from tests.helpers.policy import TINY, TINY_DIT, make_episodes

from mavp.data import features as F
from mavp.policy.checkpoint import latest_checkpoint, list_checkpoints
from mavp.policy.frozen import (
    FROZEN_FILE,
    BackboneConfig,
    FeatureCache,
    ResNet18Trunk,
    load_frozen_encoder,
)
from mavp.policy.pretrain import PretrainConfig, pretrain_encoder
from mavp.policy.runtime import load_policy
from mavp.policy.samples import ArrayDataset, FrameTable
from mavp.policy.train import train_policy
from mavp.policy.variants import get_variant

TINY_PRETRAIN = {"image_size": (32, 24), "channels": (8, 16, 16), "mask_patch": 8,
                 "steps": 60, "batch_size": 16, "warmup_steps": 5, "lr": 3e-3,
                 "log_every": 20, "eval_every": 30, "val_fraction": 0.1, "progress": False}
SHORT = {**TINY, "checkpoint_every": 3, "log_every": 1}


@pytest.fixture(scope="module")
def episodes():
    # stored larger than the encoder reads them: the cache and the runtime both resize
    return make_episodes(3, length=20, seed=0, size=(48, 36))


@pytest.fixture(scope="module")
def encoder_file(tmp_path_factory, episodes):
    torch.set_num_threads(1)
    path = tmp_path_factory.mktemp("enc") / "enc.safetensors"
    return pretrain_encoder([episodes], path, PretrainConfig(**TINY_PRETRAIN))


def _frozen(path):
    return {**SHORT, "encoder.frozen": str(path)}


def test_pretraining_reduces_its_loss_and_writes_a_loadable_file(encoder_file, tmp_path,
                                                                  episodes):
    info = json.loads(encoder_file.with_suffix(".json").read_text())
    val = [r["val_loss"] for r in info["history"] if "val_loss" in r]
    assert info["history"][0]["step"] == 0 and info["history"][-1]["step"] == 60
    assert val[-1] < 0.7 * val[0]
    assert info["images"]["train"] + info["images"]["val"] == 3 * 3 * 10  # stride 2
    enc = load_frozen_encoder(encoder_file)
    assert enc.sha256 == info["sha256"] and len(enc.key) == 16
    assert enc.image_size == (32, 24) and enc.feature_shape == (16, 3, 4)
    feats = enc.features(np.zeros((2, 24, 32, 3), np.uint8))
    assert feats.shape == (2, 16, 3, 4) and feats.dtype == torch.float32
    assert not any(p.requires_grad for p in enc.parameters())
    # seeded: the same inputs give the same file
    again = pretrain_encoder([episodes], tmp_path / "again.safetensors",
                             PretrainConfig(**TINY_PRETRAIN))
    assert load_frozen_encoder(again).sha256 == enc.sha256


def test_denoise_objective_also_learns(tmp_path, episodes):
    cfg = PretrainConfig(**{**TINY_PRETRAIN, "objective": "denoise", "steps": 30})
    info = json.loads(pretrain_encoder([episodes], tmp_path / "d.safetensors", cfg)
                      .with_suffix(".json").read_text())
    val = [r["val_loss"] for r in info["history"] if "val_loss" in r]
    assert val[-1] < val[0]


def test_cached_features_equal_the_runtime_features(encoder_file, episodes, tmp_path):
    run = train_policy(episodes, tmp_path / "run", variant="map-pose", steps=2,
                       overrides=_frozen(encoder_file))
    config = json.loads((run / "config.json").read_text())
    rec = config["frozen_encoder"]
    assert rec["sha256"] == load_frozen_encoder(encoder_file).sha256
    assert (run / FROZEN_FILE).is_file() and rec["feature_shape"] == [16, 3, 4]
    stats = json.loads((run / "features.json").read_text())
    assert stats["misses"] == 9 and stats["hits"] == 0      # 3 episodes x 3 cameras

    enc = load_frozen_encoder(run / FROZEN_FILE)
    cache = FeatureCache(run / "features")
    table = FrameTable(ArrayDataset(episodes), [0, 1, 2], get_variant("map-pose"),
                       TINY["cameras"], (64, 48), progress=False, frozen=enc, cache=cache)
    assert cache.hits == 9 and cache.misses == 0             # read back from disk
    policy = load_policy(run)
    assert policy.image_size == (32, 24)
    for ep_i, t in ((0, 0), (1, 7), (2, 19)):
        ep = episodes[ep_i]
        obs = {"images": {c: ep.images[c][t] for c in policy.cameras},
               "state": ep.frames[F.STATE][t], "base_pose": ep.frames[F.BASE_POSE_MAP][t]}
        live = policy.prepare(obs)["features"]
        cached = table.features[0, table.episode_start == 20 * ep_i][t][None]
        assert live.shape == cached.shape == (1, 3, 16, 3, 4)
        assert live.dtype == cached.dtype == torch.float32
        assert torch.allclose(live, cached, rtol=1e-5, atol=1e-6)


def test_a_checksummed_dataset_hits_the_cache_without_decoding(encoder_file, tmp_path, monkeypatch):
    from tests.helpers.dataset import write_dataset

    from mavp.data import Dataset

    write_dataset(tmp_path / "ds", 3)
    ds = Dataset(tmp_path / "ds")
    assert ds.checksummed
    enc, spec, cams = load_frozen_encoder(encoder_file), get_variant("velocity"), ["head_left", "wrist_left"]
    cache = FeatureCache(tmp_path / "features")
    first = FrameTable(ds, [0, 1, 2], spec, cams, (64, 48), progress=False, frozen=enc, cache=cache)
    assert (cache.hits, cache.misses) == (0, 6)
    # the features are those of the decoded images, as the content-keyed path gives them
    content = FeatureCache(None).features(enc, ds.images(1, "wrist_left", size=enc.image_size))
    assert torch.equal(first.features[0, first.episode_start == 20, 1], content)

    def no_decoding(*args, **kwargs):
        raise AssertionError("decoded images on a cache hit")

    monkeypatch.setattr(Dataset, "images", no_decoding)
    again = FrameTable(Dataset(tmp_path / "ds"), [0, 1, 2], spec, cams, (64, 48), progress=False,
                       frozen=enc, cache=cache)
    assert (cache.hits, cache.misses) == (6, 6)
    assert torch.equal(again.features, first.features)
    # another recorded sha256 (other video content) is another entry
    monkeypatch.setattr(Dataset, "checksum", lambda self, i, name: "0" * 64)
    with pytest.raises(AssertionError, match="decoded images on a cache hit"):
        FrameTable(Dataset(tmp_path / "ds"), [0], spec, cams, (64, 48), progress=False,
                   frozen=enc, cache=cache)


def test_cache_is_invalidated_when_the_encoder_changes(encoder_file, episodes, tmp_path):
    frames = episodes[0].images["head_left"][:, :24, :32].copy()
    cache = FeatureCache(tmp_path / "features")
    a = load_frozen_encoder(encoder_file)
    fa = cache.features(a, frames)
    assert (cache.hits, cache.misses) == (0, 1)
    assert torch.equal(cache.features(a, frames), fa) and cache.hits == 1

    # the same path, other weights: another sha256, another key, recomputed
    changed = tmp_path / "enc.safetensors"
    weights = load_file(encoder_file)
    weights = {k: v * 1.5 if v.ndim == 4 else v for k, v in weights.items()}
    side = json.loads(encoder_file.with_suffix(".json").read_text())
    save_file(weights, changed)
    changed.with_suffix(".json").write_text(json.dumps({"backbone": side["backbone"]}))
    b = load_frozen_encoder(changed)
    assert b.sha256 != a.sha256 and b.key != a.key
    fb = cache.features(b, frames)
    assert cache.misses == 2 and not torch.allclose(fa, fb)
    assert torch.equal(fb, b.features(frames))
    assert sorted(p.name for p in (tmp_path / "features").iterdir()) == sorted([a.key, b.key])
    # other frames: another entry
    cache.features(a, frames[::-1].copy())
    assert cache.misses == 3


def test_frozen_training_resumes_like_an_uninterrupted_run(encoder_file, episodes, tmp_path):
    over = {**_frozen(encoder_file), "schedule": "constant", "image_shift_px": 2,
            "feature_shift_views": 2, "dropout": 0.1}
    whole = train_policy(episodes, tmp_path / "whole", steps=6, overrides=over)
    split = tmp_path / "split"
    train_policy(episodes, split, steps=3, overrides=over)
    assert [p.name for p in list_checkpoints(split)] == ["step_0000003"]
    train_policy(episodes, split, steps=6, overrides={**over, "progress": False})
    assert latest_checkpoint(split).name == "step_0000006"
    wa = load_file(latest_checkpoint(whole) / "model.safetensors")
    wb = load_file(latest_checkpoint(split) / "model.safetensors")
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    assert not any(k.startswith("encoder.backbones") for k in wa)  # no CNN is trained
    assert json.loads((split / "features.json").read_text())["views"] == 3
    rows = [json.loads(ln)["step"] for ln in (split / "metrics.jsonl").read_text().splitlines()]
    assert rows == list(range(1, 7))


def test_frozen_dp_with_two_observation_steps_trains_and_acts(encoder_file, episodes,
                                                              tmp_path):
    run = train_policy(episodes, tmp_path / "dp", policy="dp", variant="map-pose", steps=3,
                       overrides={**TINY_DIT, "n_obs_steps": 2,
                                  "encoder.frozen": str(encoder_file)})
    policy = load_policy(run)
    ep = episodes[1]
    obs = {"images": {c: ep.images[c][3] for c in policy.cameras},
           "state": ep.frames[F.STATE][3], "base_pose": ep.frames[F.BASE_POSE_MAP][3]}
    policy.observe(obs)
    out = policy.predict(obs)
    assert out["arm"].shape == (6, 14) and np.isfinite(out["arm"]).all()


def test_a_resnet18_file_of_your_own_plugs_in(episodes, tmp_path):
    torch.manual_seed(0)
    trunk = ResNet18Trunk(4)
    weights = {k: v for k, v in trunk.state_dict().items()}
    weights |= {"fc.weight": torch.zeros(10, 512), "fc.bias": torch.zeros(10)}  # ignored
    path = tmp_path / "r18.safetensors"
    save_file(weights, path)
    path.with_suffix(".json").write_text(json.dumps({"backbone": {
        "arch": "resnet18", "image_size": [64, 32], "pixel_mean": [0.485, 0.456, 0.406],
        "pixel_std": [0.229, 0.224, 0.225]}}))
    enc = load_frozen_encoder(path)
    assert enc.feature_shape == (512, 1, 2)
    run = train_policy(episodes, tmp_path / "run", variant="map-pose", steps=2,
                       overrides=_frozen(path))
    policy = load_policy(run)
    ep = episodes[0]
    out = policy.predict({"images": {c: ep.images[c][0] for c in policy.cameras},
                          "state": ep.frames[F.STATE][0],
                          "base_pose": ep.frames[F.BASE_POSE_MAP][0]})
    assert np.isfinite(out["base"]).all()


def test_a_wrong_encoder_file_is_one_clear_error(encoder_file, episodes, tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        train_policy(episodes, tmp_path / "r0", steps=1,
                     overrides=_frozen(tmp_path / "nope.safetensors"))
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a safetensors file at all")
    with pytest.raises(ValueError, match="is not a safetensors file"):
        load_frozen_encoder(junk)
    bare = tmp_path / "bare.safetensors"                     # weights, no config
    save_file({"conv1.weight": torch.zeros(64, 3, 7, 7)}, bare)
    with pytest.raises(ValueError, match=r"no encoder config.*bare\.json"):
        load_frozen_encoder(bare)
    bare.with_suffix(".json").write_text(json.dumps({"backbone": {"arch": "resnet18",
                                                                  "image_size": [64, 32]}}))
    with pytest.raises(ValueError, match="does not hold resnet18 weights.*missing"):
        load_frozen_encoder(bare)
    bare.with_suffix(".json").write_text(json.dumps({"backbone": {"arch": "vit"}}))
    with pytest.raises(ValueError, match="unknown backbone arch 'vit'; choose one of"):
        load_frozen_encoder(bare)
    with pytest.raises(ValueError, match="divisible by the backbone's stride 32"):
        BackboneConfig(arch="resnet18", image_size=(64, 48))
    # a run whose copy of the encoder was replaced
    run = train_policy(episodes, tmp_path / "run", steps=1, overrides=_frozen(encoder_file))
    data = bytearray((run / FROZEN_FILE).read_bytes())
    data[-1] ^= 1
    (run / FROZEN_FILE).write_bytes(bytes(data))
    with pytest.raises(ValueError, match="the file was changed or replaced"):
        load_policy(run)


def test_the_cli_pretrains_an_encoder_and_trains_on_it(episodes, tmp_path):
    from typer.testing import CliRunner

    from mavp.cli.main import app
    from mavp.data import DatasetWriter
    from mavp.data.features import VECTOR_FEATURES

    data = tmp_path / "data"
    with DatasetWriter(data, 10.0, {c: (36, 48) for c in TINY["cameras"]},
                       VECTOR_FEATURES) as writer:
        for ep in episodes:
            writer.add_episode({k: ep.frames[k] for k in VECTOR_FEATURES},
                               np.arange(ep.length) / 10.0, ep.images, "synthetic", True)
    enc = tmp_path / "enc.safetensors"
    res = CliRunner().invoke(app, ["policy", "pretrain", str(data), "--out", str(enc),
                                   "--image-size", "32x24", "--channels", "8,16,16",
                                   "--mask-patch", "8", "--steps", "5", "--threads", "1"])
    assert res.exit_code == 0, res.output
    assert "encoder written to" in res.output and enc.is_file()
    cfg = tmp_path / "train.yaml"
    model = {k: v for k, v in TINY.items() if k not in ("image_size", "channels")}
    cfg.write_text(json.dumps({"overrides": model}))
    res = CliRunner().invoke(app, ["train", str(data), "--variant", "velocity", "--out",
                                   str(tmp_path / "run"), "--steps", "2", "--encoder", str(enc),
                                   "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    rec = json.loads((tmp_path / "run" / "config.json").read_text())["frozen_encoder"]
    assert rec["sha256"] == load_frozen_encoder(enc).sha256


def test_an_encoder_unit_is_cached_and_feeds_train_units(episodes, tmp_path):
    from mavp.data import DatasetWriter
    from mavp.data.features import VECTOR_FEATURES
    from mavp.eval.units import Cache, Unit, run_unit

    cache = Cache(tmp_path / "cache")
    rec = Unit("record", {"task": "synthetic", "episodes": 3})
    with DatasetWriter(cache.path(rec), 10.0, {c: (36, 48) for c in TINY["cameras"]},
                       VECTOR_FEATURES) as writer:
        for ep in episodes:
            writer.add_episode({k: ep.frames[k] for k in VECTOR_FEATURES},
                               np.arange(ep.length) / 10.0, ep.images, "synthetic", True)
    (cache.path(rec) / "unit.json").write_text("{}")
    enc = Unit("encoder", {**{k: list(v) if isinstance(v, tuple) else v
                              for k, v in TINY_PRETRAIN.items()}, "steps": 5}, (rec,))
    assert run_unit(enc, cache)[0] is False and run_unit(enc, cache)[0] is True
    model = {k: v for k, v in TINY.items() if k not in ("image_size", "channels")}
    train = Unit("train", {"policy": "act", "variant": "velocity", "steps": 2, "encoder": True,
                           "overrides": model}, (rec, enc))
    run_unit(train, cache)
    rec_cfg = json.loads((cache.path(train) / "run" / "config.json").read_text())
    assert rec_cfg["frozen_encoder"]["sha256"] == json.loads(
        (cache.path(enc) / "encoder.json").read_text())["sha256"]
    assert (cache.path(enc) / "features").is_dir()           # shared by every training


def test_pooled_frozen_features_make_fewer_tokens(encoder_file, episodes, tmp_path):
    run = train_policy(episodes, tmp_path / "run", variant="map-pose", steps=2,
                       overrides={**_frozen(encoder_file), "feature_pool": [1, 2]})
    policy = load_policy(run)
    assert policy.model.encoder.num_tokens == 2 + 3 * 2
    ep = episodes[0]
    out = policy.predict({"images": {c: ep.images[c][4] for c in policy.cameras},
                          "state": ep.frames[F.STATE][4],
                          "base_pose": ep.frames[F.BASE_POSE_MAP][4]})
    assert np.isfinite(out["arm"]).all()
    with pytest.raises(ValueError, match="feature_pool must be .* and needs frozen"):
        train_policy(episodes, tmp_path / "bad", steps=1, overrides={**SHORT,
                                                                     "feature_pool": [1, 2]})
