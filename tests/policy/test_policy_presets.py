import pytest
from tests.helpers.policy import TINY, make_episodes

from mavp.policy.presets import PRESETS, resolve
from mavp.policy.runtime import load_policy
from mavp.policy.train import train_policy


def test_presets_resolve_to_full_validated_sections():
    cpu = resolve("act", "cpu")
    assert set(cpu) == {"encoder", "act", "train", "variant"}
    assert cpu["act"]["chunk_size"] == PRESETS["cpu"]["act"]["chunk_size"]
    assert cpu["train"]["weight_decay"] == 1e-4                # a default filled in
    paper = resolve("act", "paper", steps=10)
    assert (paper["train"]["batch_size"], paper["train"]["lr"]) == (32, 3e-5)
    # a family's own train fields (FAMILY_TRAIN) win over the preset's, and only for that family
    assert resolve("dp", "paper")["train"]["lr"] == 2e-5 and paper["train"]["lr"] == 3e-5
    assert resolve("fm", "cpu")["train"]["autocast"] == cpu["train"]["autocast"] == "auto"
    # the cpu preset's rate is every family's (docs/results/policy_recipe.md)
    assert cpu["train"]["lr"] == resolve("dp", "cpu")["train"]["lr"] == resolve("fm", "cpu")["train"]["lr"] == 3e-4
    assert resolve("fm", "cpu", overrides={"lr": 5e-4})["train"]["lr"] == 5e-4
    assert paper["act"]["chunk_size"] == 30 and paper["train"]["steps"] == 10


def test_overrides_by_section_or_bare_name():
    h = resolve("act", "cpu", overrides={"act.d_model": 64, "n_heads": 2, "lr": 1e-3,
                                         "pose_input": "none"})
    assert (h["act"]["d_model"], h["act"]["n_heads"], h["train"]["lr"]) == (64, 2, 1e-3)
    assert h["variant"] == {"pose_input": "none"}
    with pytest.raises(ValueError, match="names no field"):
        resolve("act", "cpu", overrides={"learning_rate": 1e-3})
    with pytest.raises(ValueError, match="divisible"):
        resolve("act", "cpu", overrides={"d_model": 100, "n_heads": 8})
    with pytest.raises(ValueError, match="unknown preset"):
        resolve("act", "gpu")
    with pytest.raises(ValueError, match="unknown policy"):
        resolve("bc", "cpu")


def test_relative_targets_is_a_variant_override(tmp_path):
    assert resolve("act", "cpu", overrides={"variant.relative_targets": True})["variant"] == {"relative_targets": True}
    eps = make_episodes(2, length=8, seed=9)
    run = train_policy(eps, tmp_path / "run", variant="map-pose", steps=2, overrides={**TINY, "relative_targets": True})
    policy = load_policy(run)
    assert policy.spec.relative_targets and policy.spec.base_action == "map-pose"
    with pytest.raises(ValueError, match="relative_targets needs pose targets"):
        train_policy(eps, tmp_path / "bad", variant="velocity-with-pose", steps=2,
                     overrides={**TINY, "relative_targets": True})


def test_odometry_pose_without_pose_input(tmp_path):
    eps = make_episodes(2, length=8, seed=9)
    run = train_policy(eps, tmp_path / "run", variant="odometry-pose", steps=2,
                       overrides={**TINY, "pose_input": "none"})
    policy = load_policy(run)
    assert policy.spec.pose_input == "none" and policy.spec.base_action == "odom-pose"
    out = policy.predict({"images": {c: eps[0].images[c][0] for c in policy.cameras},
                          "state": eps[0].frames["observation.state"][0], "base_pose": None})
    assert out["base"].shape == (6, 3)


def test_state_parts_hide_the_rest_of_the_joint_state(tmp_path):
    import numpy as np

    from mavp.data.features import STATE, STATE_SLICES

    with pytest.raises(ValueError, match="state_parts"):
        resolve("act", "cpu", overrides={"encoder.state_parts": ["arm"]})
    eps = make_episodes(2, length=8, seed=9)
    run = train_policy(eps, tmp_path / "run", variant="map-pose", steps=2,
                       overrides={**TINY, "encoder.state_parts": ["gripper", "torso"]})
    policy = load_policy(run)  # the parts come back with the run's config
    assert policy.config["hyper"]["encoder"]["state_parts"] == ["gripper", "torso"]
    obs = {"images": {c: eps[0].images[c][0] for c in policy.cameras},
           "state": eps[0].frames[STATE][0].copy(), "base_pose": np.zeros(3)}

    def predict(state):
        policy.reset()
        return policy.predict(obs | {"state": state})["base"]

    seen = predict(obs["state"])
    arms = obs["state"].copy()
    arms[STATE_SLICES["left_arm"]] += 0.7
    arms[STATE_SLICES["right_arm"]] -= 0.5
    np.testing.assert_array_equal(predict(arms), seen)       # the arms are not seen
    grip = obs["state"].copy()
    grip[STATE_SLICES["gripper"]] = 1.0 - grip[STATE_SLICES["gripper"]]
    assert not np.array_equal(predict(grip), seen)           # the grippers are
