"""Moving regions masked at query time (``LocaliserConfig.moving_masks``): the settings, a
patch that moves between an earlier frame and the query is masked out, and queries still
localise with the masks on (one query, and ``evaluate_localisation`` with earlier frames)."""

from __future__ import annotations

import numpy as np
import pytest
from tests.helpers.localisation import QUERY_EPISODE

from mavp.data import features as F
from mavp.localisation import EarlierFrame, Localiser, LocaliserConfig, evaluate_localisation
from mavp.mapping import load_map

ON = LocaliserConfig(moving_masks="stereo-flow")


def test_settings_are_checked_and_say_which_frames_to_pass():
    assert LocaliserConfig().moving_masks == "auto" and LocaliserConfig().earlier_offsets() == (3, 1)
    assert LocaliserConfig(moving_masks="off").earlier_offsets() == ()
    assert ON.earlier_offsets() == (3, 1)
    assert LocaliserConfig(moving_masks="stereo-flow", moving_gap_frames=1).earlier_offsets() == (1,)
    assert ON.earlier_frames(10) == [7, 9] and ON.earlier_frames(2) == [0, 1] and ON.earlier_frames(0) == []
    assert LocaliserConfig(moving_masks="off").earlier_frames(10) == []
    with pytest.raises(ValueError, match="moving_masks must be one of"):
        LocaliserConfig(moving_masks="vggt4d")
    with pytest.raises(ValueError, match="moving_gap_frames"):
        LocaliserConfig(moving_masks="stereo-flow", moving_gap_frames=0)
    assert LocaliserConfig().moving_test == "keypoints"
    with pytest.raises(ValueError, match="moving_test must be one of"):
        LocaliserConfig(moving_test="sparse")


def test_auto_turns_moving_masks_on_for_a_map_that_removed_moving_landmarks(loc_map, robot):
    """"auto" reads the map's quality report: on when more than ``moving_auto_fraction`` of its
    landmarks were removed as moving (and a robot model is given), off otherwise."""
    m = load_map(loc_map)
    kept = m.meta["quality"]["points"]
    m.meta["quality"]["moving_landmarks_removed"] = 0
    off = Localiser(m, LocaliserConfig(), robot=robot)
    assert off.moving_masks_mode == "off" and off.earlier_offsets() == () and off.earlier_frames(10) == []
    assert off.config == LocaliserConfig()  # the config as given: "auto" is resolved beside it
    m.meta["quality"]["moving_landmarks_removed"] = kept // 4  # 20% of the landmarks went
    loc = Localiser(m, LocaliserConfig(), robot=robot)
    assert loc.moving_landmark_fraction == pytest.approx((kept // 4) / (kept + kept // 4))
    assert loc.moving_masks_mode == "stereo-flow" and loc.earlier_frames(10) == [7, 9]
    assert loc.config.moving_masks == "auto" and loc.earlier_offsets() == (3, 1)
    assert Localiser(m, LocaliserConfig(moving_auto_fraction=0.5), robot=robot).moving_masks_mode == "off"
    assert Localiser(m, LocaliserConfig(moving_masks="off"), robot=robot).moving_masks_mode == "off"
    assert Localiser(m, LocaliserConfig()).moving_masks_mode == "off"  # no robot model: no masks
    with pytest.raises(ValueError, match="moving_auto_fraction"):
        LocaliserConfig(moving_auto_fraction=1.0)


def test_moving_masks_need_the_robot_model(loc_map):
    with pytest.raises(ValueError, match="robot model"):
        Localiser(loc_map, ON)


@pytest.fixture(scope="module")
def moving_on(loc_map, robot):
    return Localiser(loc_map, ON, robot=robot)


def _frames(ds, frames):
    ep = ds.episode(QUERY_EPISODE)
    idx = np.asarray(frames)
    L = ds.images(QUERY_EPISODE, "head_left", frames=idx)
    R = ds.images(QUERY_EPISODE, "head_right", frames=idx)
    return L, R, ep.frames[F.STATE][idx].astype(float), ep.frames[F.ODOM_POSE][idx].astype(float)


def _paste(img, patch, x, y):
    out = img.copy()
    h, w = patch.shape[:2]
    out[y:y + h, x:x + w] = patch
    return out


def test_a_patch_that_moves_is_masked_and_the_query_still_localises(moving_on, loc_dataset):
    f = loc_dataset.episode(QUERY_EPISODE).length // 2
    L, R, S, O = _frames(loc_dataset, [f - 3, f])
    rng = np.random.default_rng(0)
    patch = np.repeat(rng.integers(0, 255, (8, 10, 1), dtype=np.uint8), 6, axis=0).repeat(6, axis=1)
    patch = np.concatenate([patch] * 3, axis=2)[:40, :48]  # a 40 x 48 px textured card
    x, y, disparity, drop = 40, 30, 12, 14  # it falls 14 px between the frames
    before = EarlierFrame(_paste(L[0], patch, x, y), _paste(R[0], patch, x - disparity, y), S[0], O[0])
    left, right = _paste(L[1], patch, x, y + drop), _paste(R[1], patch, x - disparity, y + drop)
    masks = moving_on.moving_masks(left, right, S[1], O[1], [before])
    assert set(masks) == {"left", "right"}
    m = masks["left"]
    card = np.zeros_like(m)
    card[y + drop + 4:y + drop + 36, x + 4:x + 44] = True
    assert m[card].mean() > 0.5, m[card].mean()
    static = ~moving_on.robot_mask(S[1], "left")
    static[max(y - 10, 0):y + drop + 60, max(x - 10, 0):x + 70] = False
    assert m[static].mean() < 0.05, m[static].mean()
    res = moving_on.localise(left, right, S[1], O[1], [before])
    assert res.accepted, res.reason
    assert "moving_masks" in res.timings_ms
    # what localise uses: the test at the keypoints ("keypoints", the default), or the dense
    # mask read there ("pixels"); both drop the card's keypoints and keep nearly all the others
    feats = {role: moving_on._view_features(img, role, S[1], {}) for role, img in (("left", left), ("right", right))}
    px = np.floor(feats["left"].keypoints).astype(int)
    on_card, off = card[px[:, 1], px[:, 0]], static[px[:, 1], px[:, 0]]
    fast = moving_on.moving_keypoints(left, right, S[1], feats, O[1], [before])["left"]
    dense = moving_on.moving_keypoints(left, right, S[1], feats, O[1], [before], mode="pixels")["left"]
    np.testing.assert_array_equal(dense, m[px[:, 1], px[:, 0]])
    assert on_card.sum() >= 5 and fast[on_card].mean() > 0.8 and dense[on_card].mean() > 0.8
    assert fast[off].mean() < 0.05 and (fast == dense).mean() > 0.9
    # without earlier frames (a run's first query) only the robot is masked
    assert moving_on.moving_masks(left, right, S[1], O[1], []) == {}


def test_robot_masks_are_kept_read_only_and_equal_the_projection(moving_on, loc_dataset):
    from mavp.robot.projection import ArmMaskProjector

    _, _, S, _ = _frames(loc_dataset, [5])
    m = moving_on.robot_mask(S[0], "left")
    assert moving_on.robot_mask(S[0], "left") is m and not m.flags.writeable
    np.testing.assert_array_equal(m, ArmMaskProjector(moving_on.robot).project(S[0], "head_left", moving_on.dilate_px))
    assert moving_on.robot_mask(S[0], "left", 2).sum() < m.sum()


def test_the_cameras_motion_comes_from_the_vo_where_given(moving_on, loc_map, loc_dataset, robot):
    """With VO poses for the query and the earlier frame (``moving_ego_motion="stereo-vo"``),
    the masks test the flow against the VO's motion, not one fitted to the two images: a VO
    that is 8 cm off makes the static scene move; "images" ignores the VO."""
    from mavp.geometry import transform_from_pose2d

    f = loc_dataset.episode(QUERY_EPISODE).length // 2
    L, R, S, O = _frames(loc_dataset, [f - 3, f])
    cam = [transform_from_pose2d(O[k]) @ robot.base_from_cam(S[k], "head_left") for k in range(2)]
    off = cam[1] @ transform_from_pose2d(np.array([0.0, 0.08, 0.0]))  # 8 cm off, along the camera's y axis

    def static_fraction(loc, vo_before, vo_now):
        masks = loc.moving_masks(L[1], R[1], S[1], O[1], [EarlierFrame(L[0], R[0], S[0], O[0], vo_before)], vo_now)
        static = ~loc.robot_mask(S[1], "left")
        return masks["left"][static].mean()

    assert static_fraction(moving_on, cam[0], cam[1]) < 0.05  # the odometry's motion: nothing moves
    assert static_fraction(moving_on, cam[0], off) > 0.3
    assert static_fraction(moving_on, None, off) < 0.05  # no VO pose for the earlier frame: fitted
    images = Localiser(loc_map, LocaliserConfig(moving_masks="stereo-flow", moving_ego_motion="images"), robot=robot)
    assert static_fraction(images, cam[0], off) < 0.05
    with pytest.raises(ValueError, match="moving_ego_motion must be one of"):
        LocaliserConfig(moving_ego_motion="truth")
    with pytest.raises(ValueError, match="vo_from_cam must be a finite"):
        static_fraction(moving_on, cam[0], np.full((4, 4), np.nan))


def test_earlier_frames_carry_the_vo_pose_only_within_one_stretch_of_tracking():
    from mavp.localisation.evaluate import earlier_with_vo
    from mavp.odometry.episode import EpisodeTrack

    poses = np.stack([np.eye(4)] * 6)
    poses[:, 0, 3] = np.arange(6)
    lost = np.array([False, False, False, True, False, False])  # lost at frame 3: frames 3-5 are one stretch
    track = EpisodeTrack(poses, lost, keyframes=1, seconds=0.0)
    img = {k: np.zeros((2, 2, 3), np.uint8) for k in range(6)}
    state, odom = np.zeros((6, 18)), np.zeros((6, 3))
    earlier, now = earlier_with_vo(5, [2, 4], img, img, state, odom, track)
    assert now[0, 3] == 5 and earlier[0].vo_from_cam is None and earlier[1].vo_from_cam[0, 3] == 4
    earlier, now = earlier_with_vo(2, [0, 1], img, img, state, odom, track)
    assert [e.vo_from_cam[0, 3] for e in earlier] == [0, 1]
    earlier, now = earlier_with_vo(2, [0, 1], img, img, state, odom, None)  # no VO: nothing carried
    assert now is None and all(e.vo_from_cam is None for e in earlier)


def test_evaluate_passes_earlier_frames(loc_map, loc_dataset):
    r = evaluate_localisation(loc_map, loc_dataset, queries=4, seed=3, config=ON)
    assert r["moving_masks"] == "stereo-flow"
    assert r["consistent_pairs"] >= 3, r["rejections"]
    assert r["median_position_error_cm"] < 1.5
