"""Open-loop replay (``mavp.eval.replay``): the labels it compares against are the ones training
uses, and its figures tell a fitted policy from an untrained one."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tests.helpers.policy import TINY, make_episodes

from mavp.data import features as F
from mavp.eval.replay import replay, write_replay
from mavp.policy.samples import ArrayDataset
from mavp.policy.train import train_policy
from mavp.policy.variants import ACTION_PARTS, get_variant, per_frame_actions


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.set_num_threads(1)
    eps = make_episodes(2, length=40, seed=3)
    for ep in eps:  # a simulated recording's step ground truth: step 0 done from frame 20 on
        done = np.zeros((ep.length, 2), np.float32)
        done[20:, 0] = 1
        ep.frames[F.GT_STEPS_DONE] = done
    ds = ArrayDataset(eps, meta={"sim": {"steps": [{"name": "reach"}, {"name": "carry"}]}})
    root = tmp_path_factory.mktemp("replay")
    short = train_policy(ds, root / "short", variant="map-pose", steps=2, overrides=TINY)
    long = train_policy(ds, root / "long", variant="map-pose", steps=300, overrides=TINY)
    return ds, short, long


def test_the_labels_are_the_training_labels_and_steps_are_split(trained):
    ds, short, _ = trained
    res = replay(short, ds, 1, every=3)
    H = res["chunk"]
    labels = per_frame_actions(ds.episode(1).frames, get_variant("map-pose"))
    arm = ACTION_PARTS["arm"]
    t = res["frames"][2]
    end = min(t + H - 1, len(labels) - 1)
    want = float(np.abs(labels[end, arm] - labels[t, arm]).sum())
    assert res["parts"]["arm"]["motion_label"][2] == pytest.approx(want, rel=1e-5)
    assert res["frames"] == list(range(0, 40, 3))
    assert set(res["by_step"]) == {"reach", "carry"}
    assert res["by_step"]["reach"]["frames"] + res["by_step"]["carry"]["frames"] == len(res["frames"])


def test_a_fitted_policy_replays_closer_to_its_demos(trained):
    ds, short, long = trained
    a, b = replay(short, ds, 0, every=2), replay(long, ds, 0, every=2)
    for part in ("base", "arm"):
        assert b["summary"][part]["mae"] < 0.5 * a["summary"][part]["mae"], (part, a["summary"], b["summary"])
    assert abs(b["summary"]["arm"]["motion_ratio"] - 1) < abs(a["summary"]["arm"]["motion_ratio"] - 1)


def test_replay_writes_json_and_figure_and_refuses_a_missing_episode(trained, tmp_path):
    ds, short, _ = trained
    out = write_replay(replay(short, ds, 0, every=10), tmp_path / "r")
    assert json.loads((out / "replay.json").read_text())["schema"] == "mavp.replay/1"
    assert (out / "replay.png").stat().st_size > 0
    with pytest.raises(ValueError, match=r"episode 7 is not in .* it has \[0, 1\]"):
        replay(short, ds, 7)
    with pytest.raises(ValueError, match="every must be >= 1"):
        replay(short, ds, 0, every=0)
