"""Fourier features of the pose input (``EncoderConfig.pose_frequencies``)."""

import math

import numpy as np
import pytest
import torch
from tests.helpers.policy import TINY, make_episodes

from mavp.data import features as F
from mavp.policy.encoder import EncoderConfig, ObservationEncoder, fourier_features
from mavp.policy.runtime import load_policy
from mavp.policy.train import train_policy


def test_fourier_features_are_the_pose_and_its_octaves():
    x = torch.tensor([[0.25, -0.5, 1.0, 0.0]])
    assert torch.equal(fourier_features(x, 0), x)
    y = fourier_features(x, 3)
    assert y.shape == (1, 4 * 7)
    assert torch.equal(y[:, :4], x)
    # sin block then cos block, each (P, K) flattened with the frequencies innermost
    assert y[0, 4 + 1 * 3 + 2].item() == pytest.approx(math.sin(4 * math.pi * -0.5), abs=1e-6)
    assert y[0, 4 + 12 + 0 * 3 + 1].item() == pytest.approx(math.cos(2 * math.pi * 0.25), abs=1e-6)


def test_the_pose_token_reads_the_encoded_pose_and_bad_values_are_refused():
    cfg = EncoderConfig(cameras=("head_left",), image_size=(32, 16), channels=(8, 8), groups=4,
                        pose_frequencies=4)
    enc = ObservationEncoder(cfg, d_model=16, state_dim=3, pose_dim=4)
    assert enc.pose_proj[0].in_features == 4 * 9
    out = enc(torch.rand(2, 1, 3, 16, 32), torch.zeros(2, 3), torch.zeros(2, 4))
    assert out.shape == (2, enc.num_tokens, 16)
    for bad in (-1, 17, 2.0):
        with pytest.raises(ValueError, match="pose_frequencies"):
            EncoderConfig(pose_frequencies=bad)


def test_a_run_with_pose_frequencies_trains_records_them_and_predicts(tmp_path):
    torch.set_num_threads(1)
    eps = make_episodes(2, length=16, seed=0)
    run = train_policy(eps, tmp_path / "run", variant="map-pose-aug", steps=3, seed=0,
                       overrides={**TINY, "pose_frequencies": 5, "pose_noise_sigma": [0.01, 0.01, 0.005]})
    policy = load_policy(run)
    assert policy.config["hyper"]["encoder"]["pose_frequencies"] == 5
    ep = eps[0]
    out = policy.predict({"images": {c: ep.images[c][3] for c in policy.cameras},
                          "state": ep.frames[F.STATE][3], "base_pose": ep.frames[F.BASE_POSE_MAP][3]})
    assert out["base"].shape == (TINY["chunk_size"], 3) and np.isfinite(out["base"]).all()
