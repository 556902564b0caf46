import cv2
import numpy as np
import pytest
import torch
from tests.helpers.policy import TINY, make_episodes

from mavp.data import features as F
from mavp.policy.runtime import load_policy
from mavp.policy.train import train_policy

FAST = {**TINY, "checkpoint_every": 5}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    torch.set_num_threads(1)
    eps = make_episodes(2, length=12, seed=7)
    root = tmp_path_factory.mktemp("runtime")
    pose = train_policy(eps, root / "pose", variant="map-pose", steps=5, overrides=FAST)
    vel = train_policy(eps, root / "vel", variant="velocity", steps=5, overrides=FAST)
    return {"pose": pose, "vel": vel, "eps": eps}


def _obs(ep, t, cams, scale=1):
    images = {c: ep.images[c][t] for c in cams}
    if scale != 1:
        images = {c: cv2.resize(im, None, fx=scale, fy=scale) for c, im in images.items()}
    return {"images": images, "state": ep.frames[F.STATE][t].copy(),
            "base_pose": ep.frames[F.BASE_POSE_MAP][t].copy()}


def test_missing_or_malformed_inputs_fail_clearly(runs):
    policy = load_policy(runs["pose"])
    obs = _obs(runs["eps"][0], 3, policy.cameras)
    with pytest.raises(ValueError, match="needs obs\\['base_pose'\\]"):
        policy.predict({**obs, "base_pose": None})
    with pytest.raises(ValueError, match="shape \\(3,\\)"):
        policy.predict({**obs, "base_pose": np.zeros(4)})
    with pytest.raises(ValueError, match="NaN"):
        policy.predict({**obs, "state": np.full(18, np.nan)})
    with pytest.raises(ValueError, match="shape \\(18,\\)"):
        policy.predict({**obs, "state": np.zeros(16)})
    with pytest.raises(ValueError, match="lacks camera 'wrist_right'"):
        policy.predict({**obs, "images": {c: obs["images"][c] for c in policy.cameras[:2]}})
    with pytest.raises(ValueError, match="uint8"):
        bad = dict(obs["images"], head_left=obs["images"]["head_left"].astype(np.float32))
        policy.predict({**obs, "images": bad})
    with pytest.raises(RuntimeError, match="temporal_ensemble_m"):
        policy.step(obs)


def test_velocity_variant_needs_no_pose_and_images_of_any_size(runs):
    policy = load_policy(runs["vel"])
    assert not policy.spec.has_pose_input and policy.image_size == (32, 24)
    ep = runs["eps"][1]
    obs = {**_obs(ep, 4, policy.cameras, scale=4), "base_pose": None}   # 128 x 96 input
    out = policy.predict(obs)
    assert out["base"].shape == (policy.chunk_size, 3)
    direct = cv2.resize(obs["images"]["head_left"], (32, 24), interpolation=cv2.INTER_AREA)
    same = policy.predict({**obs, "images": {**obs["images"], "head_left": direct}})
    np.testing.assert_array_equal(out["base"], same["base"])


def _chunks_and_steps(policy, ep, n: int) -> tuple[list[dict], list[dict]]:
    """From a reset: the chunk ``predict`` gives and the action ``step`` gives at frames 0 .. n-1."""
    policy.reset()
    chunks, actions = [], []
    for t in range(n):
        obs = _obs(ep, t, policy.cameras)
        chunks.append(policy.predict(obs))
        actions.append(policy.step(obs))
    return chunks, actions


def _ensembled_arm_at_step_1(chunks: list[dict], m: float) -> np.ndarray:
    w = np.exp(-m * np.arange(2))  # the oldest prediction weighs most
    return (w[0] * chunks[0]["arm"][1] + w[1] * chunks[1]["arm"][0]) / w.sum()


def test_pose_targets_have_wrapped_yaw_and_step_ensembles(runs):
    policy = load_policy(runs["pose"], temporal_ensemble_m=0.1)
    ep = runs["eps"][0]
    chunks, actions = _chunks_and_steps(policy, ep, 4)
    for out in chunks:
        assert (np.abs(out["base"][:, 2]) <= np.pi).all()
    assert actions[0]["arm"].shape == (14,)
    np.testing.assert_allclose(actions[0]["arm"], chunks[0]["arm"][0], atol=1e-6)
    np.testing.assert_allclose(actions[1]["arm"], _ensembled_arm_at_step_1(chunks, 0.1), atol=1e-6)
    policy.reset()
    np.testing.assert_allclose(policy.step(_obs(ep, 3, policy.cameras))["arm"],
                               chunks[3]["arm"][0], atol=1e-6)


def test_step_takes_the_newest_chunk_for_the_parts_named(runs):
    """``ensemble_newest=("base",)``: the base part of ``step`` is the newest chunk's first step,
    the arm still the ensemble's average."""
    policy = load_policy(runs["pose"], temporal_ensemble_m=0.1, ensemble_newest=("base",))
    chunks, actions = _chunks_and_steps(policy, runs["eps"][0], 3)
    np.testing.assert_allclose(actions[2]["base"], chunks[2]["base"][0], atol=1e-6)
    np.testing.assert_allclose(actions[1]["arm"], _ensembled_arm_at_step_1(chunks, 0.1), atol=1e-6)


def test_not_a_run_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no config.json"):
        load_policy(tmp_path)
