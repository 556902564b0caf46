import dataclasses

import numpy as np
import pytest
from tests.helpers.policy import make_episodes

from mavp.data import features as F
from mavp.policy.variants import (
    ACTION_DIM,
    ACTION_PARTS,
    VARIANTS,
    get_variant,
    per_frame_actions,
    target_chunk,
)


def test_six_variants_match_the_paper_table():
    table = {name: (v.pose_input, v.base_action, v.pose_noise) for name, v in VARIANTS.items()}
    assert table == {
        "velocity": ("none", "velocity", False),
        "odometry-pose": ("odom", "odom-pose", False),
        "map-pose-no-input": ("none", "map-pose", False),
        "velocity-with-pose": ("map", "velocity", False),
        "map-pose": ("map", "map-pose", False),
        "map-pose-aug": ("map", "map-pose", True),
    }
    assert get_variant("map-pose").pose_input_key == F.BASE_POSE_MAP
    assert get_variant("odometry-pose").base_label_key == F.ODOM_POSE
    assert get_variant("velocity-with-pose").base_label_key == F.BASE_VELOCITY
    assert get_variant("velocity").pose_input_key is None


def test_spec_is_frozen_and_configurable_by_copy():
    spec = get_variant("odometry-pose", pose_input="none")
    assert spec.pose_input == "none" and VARIANTS["odometry-pose"].pose_input == "odom"
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.pose_input = "map"
    with pytest.raises(ValueError, match="pose_noise needs a pose input"):
        get_variant("map-pose-aug", pose_input="none")
    with pytest.raises(ValueError, match="unknown variant"):
        get_variant("map_pose")


def test_pose_targets_are_the_next_pose_and_hold_at_the_episode_end():
    ep = make_episodes(1, length=10)[0]
    spec = get_variant("map-pose")
    actions = per_frame_actions(ep.frames, spec)
    assert actions.shape == (10, ACTION_DIM)
    pose = ep.frames[F.BASE_POSE_MAP]
    horizon = 5
    for t in (0, 3, 7, 9):
        chunk = target_chunk(actions, t, horizon)
        for k in range(horizon):
            expected_base = pose[min(t + k + 1, 9)]          # pose after action t + k
            np.testing.assert_array_equal(chunk[k, ACTION_PARTS["base"]], expected_base)
            np.testing.assert_array_equal(chunk[k, ACTION_PARTS["arm"]],
                                          F.action_part(ep.frames, F.ARM)[min(t + k, 9)])
    last = target_chunk(actions, 9, horizon)
    assert (last == last[0]).all()                           # the last target repeats


def test_velocity_and_odometry_labels_read_their_series():
    ep = make_episodes(1, length=8)[0]
    vel = per_frame_actions(ep.frames, get_variant("velocity"))
    np.testing.assert_array_equal(vel[:, :3], F.action_part(ep.frames, F.BASE_VELOCITY))
    odo = per_frame_actions(ep.frames, get_variant("odometry-pose"))
    np.testing.assert_array_equal(odo[:-1, :3], ep.frames[F.ODOM_POSE][1:])
    for part, key in (("torso", F.TORSO), ("gripper", F.GRIPPER)):
        np.testing.assert_array_equal(odo[:, ACTION_PARTS[part]], F.action_part(ep.frames, key))


def test_missing_map_pose_says_to_relabel():
    ep = make_episodes(1, length=5)[0]
    del ep.frames[F.BASE_POSE_MAP]
    with pytest.raises(KeyError, match="mavp relabel"):
        per_frame_actions(ep.frames, get_variant("map-pose"))
    per_frame_actions(ep.frames, get_variant("velocity"))   # needs no map pose
