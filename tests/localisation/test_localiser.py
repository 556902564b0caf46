"""Query localisation in a small real map: held-out queries, gating of a wrong scene, input
errors, and ``mavp map evaluate`` from the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.helpers.localisation import MAP_EPISODES, QUERY_EPISODE, TASK

from mavp.localisation import Localiser, LocaliserConfig, evaluate_localisation


@pytest.fixture(scope="session")
def localiser(loc_map, robot):
    return Localiser(loc_map, LocaliserConfig(), robot=robot)


@pytest.fixture(scope="session")
def map_eval(loc_map, loc_dataset):
    return evaluate_localisation(loc_map, loc_dataset, queries=12, seed=0)


def test_held_out_queries_localise_accurately(map_eval):
    r = map_eval
    assert r["schema"] == "mavp.map_eval/1"
    assert QUERY_EPISODE in r["query_episodes"]
    assert not set(MAP_EPISODES) & set(r["query_episodes"])  # a map episode is never a query
    assert r["queries"] == 12
    # 9-12 of 12 on the maps of ten other recordings (seeds 1-10); another host's renderer makes
    # another recording, and CI's once gave 10
    assert r["consistent_pairs"] >= 9, r["rejections"]
    assert r["deployable_pairs"] == (r["consistent_pairs"] if r["map_complete"] else 0)
    assert r["median_position_error_cm"] < 1.5 and r["median_yaw_error_deg"] < 0.5
    assert set(r["latency_ms_per_stereo_query"]) >= {"p50", "p95"}
    assert r["thresholds"]["consistency_cm"] == 3.0 and r["thresholds"]["min_inliers"] == 30


def test_a_query_reports_the_pose_stereo_agreement_and_quality(localiser, loc_dataset):
    ep = loc_dataset.episode(QUERY_EPISODE)
    f = ep.length // 2
    L = loc_dataset.images(QUERY_EPISODE, "head_left", frames=np.array([f]))[0]
    R = loc_dataset.images(QUERY_EPISODE, "head_right", frames=np.array([f]))[0]
    res = localiser.localise(L, R, ep.frames["observation.state"][f])
    assert res.accepted and res.consistent, res.reason
    assert res.map_from_cam.shape == (4, 4)
    assert res.consistency_m < 0.03 and res.consistency_deg < 2.0
    assert res.left.inliers >= 30 and res.right.inliers >= 30
    assert res.position_sigma_m is not None and res.position_sigma_m < 0.01
    # the robot mask is the mapping projection: no keypoint on the robot
    arm = localiser.robot_mask(ep.frames["observation.state"][f], "left")
    assert arm.shape == L.shape[:2]


def test_a_query_view_keeps_its_strongest_keypoints_up_to_the_cap(loc_map, robot, loc_dataset):
    """``max_keypoints`` caps each query view (default 640); None takes the map's build setting."""
    from mavp.mapping import load_map

    ep = loc_dataset.episode(QUERY_EPISODE)
    f = ep.length // 2
    L = loc_dataset.images(QUERY_EPISODE, "head_left", frames=np.array([f]))[0]
    R = loc_dataset.images(QUERY_EPISODE, "head_right", frames=np.array([f]))[0]
    state = ep.frames["observation.state"][f]
    assert LocaliserConfig().max_keypoints == 640
    full = Localiser(loc_map, LocaliserConfig(max_keypoints=None), robot=robot)
    assert full.extractor.max_keypoints == load_map(loc_map).meta["build_config"]["max_keypoints"]
    few = Localiser(loc_map, LocaliserConfig(max_keypoints=120), robot=robot)
    a, b = full.localise(L, R, state), few.localise(L, R, state)
    assert a.left.keypoints > 120 and a.right.keypoints > 120
    assert b.left.keypoints <= 120 and b.right.keypoints <= 120


def test_a_stereo_pair_is_gated_on_its_fused_position_sigma(loc_map, robot, loc_dataset):
    """With both views, the two views' fused camera-centre covariance (C_l^-1 + C_r^-1)^-1 is
    held to ``max_position_sigma_cm`` / sqrt(2); a single view (no right image,
    ``require_stereo`` off) is held to the limit itself."""
    ep = loc_dataset.episode(QUERY_EPISODE)
    f = ep.length // 2
    L = loc_dataset.images(QUERY_EPISODE, "head_left", frames=np.array([f]))[0]
    R = loc_dataset.images(QUERY_EPISODE, "head_right", frames=np.array([f]))[0]
    state = ep.frames["observation.state"][f]
    open_ = Localiser(loc_map, LocaliserConfig(max_position_sigma_cm=None), robot=robot).localise(L, R, state)
    assert open_.accepted, open_.reason
    cl, cr = open_.left.position_covariance_m2, open_.right.position_covariance_m2
    view_cm = [np.sqrt(np.trace(c) / 3) * 100 for c in (cl, cr)]
    fused_cm = np.sqrt(np.trace(np.linalg.inv(np.linalg.inv(cl) + np.linalg.inv(cr))) / 3) * 100
    assert fused_cm < min(view_cm)
    assert open_.position_sigma_m * 100 == pytest.approx(fused_cm, rel=1e-6)
    limit = float(fused_cm * np.sqrt(2.0) * 1.01)
    loc = Localiser(loc_map, LocaliserConfig(max_position_sigma_cm=limit, require_stereo=False), robot=robot)
    assert loc.localise(L, R, state).accepted
    alone = loc.localise(L, None, state)
    assert alone.accepted == (view_cm[0] <= limit)
    below = Localiser(loc_map, LocaliserConfig(max_position_sigma_cm=min(view_cm) * 0.99, require_stereo=False),
                      robot=robot).localise(L, None, state)
    assert not below.accepted and "position sigma" in below.reason
    tight = Localiser(loc_map, LocaliserConfig(max_position_sigma_cm=float(fused_cm * np.sqrt(2.0) * 0.98)),
                      robot=robot)
    res = tight.localise(L, R, state)
    assert not res.accepted and res.reason.startswith("stereo: position sigma")


def test_another_room_is_rejected(localiser):
    """Gating: the same task rendered in a room with other wall and furniture textures."""
    from mavp.sim.env import SimEnv
    from mavp.sim.params import load_sim_params

    params = load_sim_params()
    params["textures"]["seed"] = 11
    env = SimEnv(TASK, params=params, render=True)
    try:
        accepted = 0
        for seed in (3, 4):
            obs = env.reset(seed=seed)
            res = localiser.localise(obs.images["head_left"], obs.images["head_right"], obs.state)
            accepted += res.accepted
            assert res.reason
    finally:
        env.close()
    assert accepted == 0


def test_blank_images_are_rejected_not_raised(localiser):
    h, w = localiser.cameras["left"]["height"], localiser.cameras["left"]["width"]
    res = localiser.localise(np.zeros((h, w, 3), np.uint8), np.zeros((h, w, 3), np.uint8))
    assert not res.accepted and "keypoints" in res.reason


def test_bad_inputs_raise_clear_errors(localiser, loc_map):
    with pytest.raises(ValueError, match="uint8"):
        localiser.localise(np.zeros((10, 10, 3), np.uint8))
    h, w = localiser.cameras["left"]["height"], localiser.cameras["left"]["width"]
    img = np.zeros((h, w, 3), np.uint8)
    with pytest.raises(ValueError, match="NaN"):
        localiser.localise(img, img, np.full(18, np.nan))
    with pytest.raises(ValueError, match="robot model"):
        Localiser(loc_map).localise(img, img, np.zeros(18))
    with pytest.raises(ValueError, match="min_inliers"):
        LocaliserConfig(min_inliers=3)


def test_cli_map_evaluate_json(loc_map, loc_dataset, tmp_path):
    from typer.testing import CliRunner

    from mavp.cli.main import app

    out = tmp_path / "eval"
    res = CliRunner().invoke(app, ["map", "evaluate", str(loc_map), str(loc_dataset.root), "--queries", "3",
                                   "--seed", "1", "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    printed = json.loads(res.output)
    saved = json.loads((out / "map_eval.json").read_text())
    assert printed["schema"] == saved["schema"] == "mavp.map_eval/1"
    assert printed["queries"] == 3 and "per_query" in saved
