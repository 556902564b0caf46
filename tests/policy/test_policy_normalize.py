import json

import numpy as np
import pytest
import torch

from mavp.policy.normalize import FeatureStats, Normalizer, wrap_angle


def _normalizer(rng):
    pose = np.stack([rng.normal(2, 3, 500), rng.normal(-1, 0.5, 500),
                     rng.uniform(-np.pi, np.pi, 500)], axis=1)
    state = rng.normal(0.3, 0.7, (500, 18))
    state[:, 17] = 0.25                                      # a constant dimension
    return Normalizer({"pose": FeatureStats.compute(pose, angle_dims=(2,)),
                       "state": FeatureStats.compute(state)}), pose, state


def test_encode_decode_round_trip_numpy_and_torch():
    rng = np.random.default_rng(0)
    norm, pose, state = _normalizer(rng)
    pose[:3, 2] = [np.pi, -np.pi + 1e-6, np.pi - 1e-6]
    enc = norm.encode("pose", pose)
    assert enc.shape == (500, 4) and enc.dtype == np.float32
    np.testing.assert_allclose(enc[:, 2], np.cos(pose[:, 2]), atol=1e-6)
    np.testing.assert_allclose(enc[:, 3], np.sin(pose[:, 2]), atol=1e-6)
    assert abs(enc[:, 0].mean()) < 1e-5 and abs(enc[:, 0].std() - 1) < 1e-4
    dec = norm.decode("pose", enc.astype(np.float64))
    np.testing.assert_allclose(dec[:, :2], pose[:, :2], atol=1e-5)
    assert np.abs(wrap_angle(dec[:, 2] - pose[:, 2])).max() < 1e-6
    assert (dec[:, 2] > -np.pi).all() and (dec[:, 2] <= np.pi).all()
    t = torch.from_numpy(state)
    back = norm.decode("state", norm.encode("state", t).double())
    assert isinstance(back, torch.Tensor)
    np.testing.assert_allclose(back.numpy(), state, atol=1e-5)


def test_json_round_trip_is_exact(tmp_path):
    norm, _, _ = _normalizer(np.random.default_rng(1))
    path = norm.save(tmp_path / "stats.json")
    loaded = Normalizer.load(path)
    assert loaded.stats == norm.stats
    assert json.loads(path.read_text())["schema"] == "mavp.policy_stats/1"
    x = np.random.default_rng(2).normal(size=(7, 18))
    np.testing.assert_array_equal(loaded.encode("state", x), norm.encode("state", x))


def test_constant_dimension_has_a_std_floor_and_angles_are_not_scaled():
    norm, _, _ = _normalizer(np.random.default_rng(3))
    assert norm.stats["state"].std[17] == pytest.approx(1e-2)
    assert norm.stats["pose"].mean[2] == 0.0 and norm.stats["pose"].std[2] == 1.0
    assert norm.encoded_dim("pose") == 4 and norm.encoded_dim("state") == 18


def test_bad_input_is_rejected():
    norm, _, _ = _normalizer(np.random.default_rng(4))
    with pytest.raises(ValueError, match="expected last dim 3"):
        norm.encode("pose", np.zeros((2, 4)))
    with pytest.raises(ValueError, match="NaN"):
        FeatureStats.compute(np.array([[np.nan, 1.0]]))


def test_torch_wrap_matches_numpy():
    a = np.array([np.pi, -np.pi, 3 * np.pi, -1e-17, 7.0, -7.0])
    np.testing.assert_allclose(wrap_angle(torch.from_numpy(a)).numpy(), wrap_angle(a))
