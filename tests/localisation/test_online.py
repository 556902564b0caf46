"""Map localisation at run time (``MapLocalisedPose``): the simulator's head stereo pair is
localised in the small test map while the base drives; the fused map-frame pose, carried to the
simulator's world with the reference-image fit (SIMULATION ONLY), follows the true base pose."""

from __future__ import annotations

import numpy as np
import pytest
from tests.helpers.localisation import QUERY_EPISODE, TASK

from mavp.data import features as F
from mavp.geometry import pose2d_from_transform, transform_from_pose2d, wrap_angle
from mavp.localisation import AlignmentConfig, Localiser, LocaliserConfig
from mavp.localisation.evaluate import fit_world_from_map
from mavp.localisation.online import MapLocalisedPose
from mavp.mapping import load_map
from mavp.robot.interface import Command


@pytest.fixture(scope="module")
def env():
    from mavp.sim.env import SimEnv

    e = SimEnv(TASK, render=True, cameras=["head_left", "head_right"])
    yield e
    e.close()


def _world(fit, pose_map):
    return pose2d_from_transform(fit @ transform_from_pose2d(np.asarray(pose_map, float)))


def _fit(loc_map):
    world_from_map, rot = fit_world_from_map(load_map(loc_map))
    fit = np.eye(4)
    fit[:3, :3], fit[:3, 3] = rot, world_from_map[:3, 3]
    return fit


def _drive(env, source, steps: int):
    home = env.task.home_posture()
    obs = env.reset(QUERY_EPISODE)
    source.reset(obs)
    out = []
    for k in range(steps):
        pose = source.pose(obs)
        out.append((None if pose is None else pose.copy(), obs.privileged[F.GT_BASE_POSE].copy()))
        v = np.array([0.15, 0.0, 0.2]) if k < steps // 2 else np.array([0.0, 0.1, -0.2])
        env.apply(Command(v, home["torso"], home["arm"], np.zeros(2)))
        obs = env.observe()
    return out


def _aligned_from_first_fix(trace, accepted_steps):
    """The (pose, true pose) steps from the first accepted query on, after checking that the
    source gives a pose from that very step and at every step after it.

    How early the first fix comes depends on the query view's inlier fraction against the
    localiser's gate, which moves by a few hundredths with the map's exact points (a new MuJoCo
    release moved it; docs/dependencies.md), so it is bounded loosely, not counted."""
    assert accepted_steps, "no query was accepted"
    first = accepted_steps[0]
    assert first <= 20, f"the first fix came at step {first} of {len(trace)}"
    assert all(p is None for p, _ in trace[:first]) and all(p is not None for p, _ in trace[first:]), (
        first, [p is not None for p, _ in trace])
    return trace[first:]


class _AcceptedSteps(Localiser):
    """A Localiser that notes the source's step of every accepted query."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.source, self.accepted_steps = None, []

    def localise(self, *a, **kw):
        res = super().localise(*a, **kw)
        if res.accepted:
            self.accepted_steps.append(self.source._k)
        return res


def test_ongoing_map_pose_follows_the_true_pose(env, loc_map, robot):
    loc = _AcceptedSteps(loc_map, LocaliserConfig(), robot=robot)
    source = loc.source = MapLocalisedPose(loc, robot, AlignmentConfig(mode="ongoing"), every_n_steps=5)
    trace = _drive(env, source, 30)
    fit = _fit(loc_map)
    got = _aligned_from_first_fix(trace, loc.accepted_steps)
    err = [np.hypot(*(_world(fit, p)[:2] - gt[:2])) for p, gt in got]
    yaw = [abs(wrap_angle(_world(fit, p)[2] - gt[2])) for p, gt in got]
    assert np.median(err) < 0.03 and max(err) < 0.08, (np.median(err), max(err))
    assert max(yaw) < np.radians(2.0)
    s = source.stats.to_dict()
    assert s["queries"] >= 6 and s["accepted"] >= 4 and s["latency_ms_p50"] > 0


def test_initial_mode_stops_querying_after_the_first_fix(env, loc_map, robot):
    loc = Localiser(loc_map, LocaliserConfig(), robot=robot)
    source = MapLocalisedPose(loc, robot, AlignmentConfig(mode="initial"), every_n_steps=5)
    trace = _drive(env, source, 20)
    assert source.stats.accepted == 1 and source.stats.queries == source.stats.rejected + 1
    assert trace[-1][0] is not None


def test_moving_masks_get_the_steps_before_each_query(env, loc_map, robot):
    """With ``moving_masks`` on, each query gets the head pairs 3 and 1 steps back (those that
    exist); the source queries at every step until a fix is accepted, then every 5th; reset
    forgets the pairs."""
    seen = []

    class Recording(Localiser):
        def localise(self, left, right=None, state=None, odom_pose=None, earlier=(), vo_from_cam=None):
            assert vo_from_cam is None and all(e.vo_from_cam is None for e in earlier)  # no VO runs
            res = super().localise(left, right, state, odom_pose, earlier, vo_from_cam)
            seen.append((source._k, len(earlier), res.accepted))
            return res

    loc = Recording(loc_map, LocaliserConfig(moving_masks="stereo-flow"), robot=robot)
    source = MapLocalisedPose(loc, robot, AlignmentConfig(mode="ongoing"), every_n_steps=5)
    trace = _drive(env, source, 11)
    assert seen[0][:2] == (0, 0)
    assert all(n == (k >= 1) + (k >= 3) for k, n, _ in seen), seen
    first = next(i for i, (_, _, ok) in enumerate(seen) if ok)  # (the query demo's start may not localise)
    assert [k for k, _, _ in seen[: first + 1]] == list(range(first + 1)), seen
    assert [k for k, _, _ in seen[first + 1:]] == [k for k in range(seen[first][0] + 1, 11) if k % 5 == 0], seen
    assert trace[-1][0] is not None
    source.reset(env.observe())
    assert len(source._history) == 0


def test_missing_stereo_camera_is_a_clear_error(loc_map, robot):
    from mavp.robot.interface import Observation

    loc = Localiser(loc_map, LocaliserConfig(), robot=robot)
    source = MapLocalisedPose(loc, robot)
    obs = Observation(time=0.0, images={"head_left": np.zeros((240, 320, 3), np.uint8)}, state=np.zeros(18),
                      odom_pose=np.zeros(3))
    with pytest.raises(ValueError, match="head_right"):
        source.pose(obs)


def _vo(robot):
    from mavp.odometry import make_odometry

    cl, cr = robot.camera("head_left"), robot.camera("head_right")
    return make_odometry("stereo-klt", cl.K(), np.linalg.inv(cr.link_from_cam) @ cl.link_from_cam,
                         (cl.width, cl.height), K_right=cr.K())


def test_map_pose_with_visual_odometry_follows_the_true_pose(env, loc_map, robot):
    """--odometry vo: the head stereo VO replaces the base odometry between map fixes."""
    loc = _AcceptedSteps(loc_map, LocaliserConfig(), robot=robot)
    source = loc.source = MapLocalisedPose(loc, robot, AlignmentConfig(mode="ongoing"), every_n_steps=10,
                                           odometry=_vo(robot))
    trace = _drive(env, source, 30)
    fit = _fit(loc_map)
    got = _aligned_from_first_fix(trace, loc.accepted_steps)
    err = [np.hypot(*(_world(fit, p)[:2] - gt[:2])) for p, gt in got]
    assert np.median(err) < 0.03 and max(err) < 0.08, (np.median(err), max(err))
    s = source.stats.to_dict()
    assert s["vo_frames"] == 30 and s["vo_lost"] == 0 and s["queries"] >= 3


def test_visual_odometry_pose_tracks_the_base_in_its_own_frame(env, robot):
    """The odometry-pose baseline on VO: the base pose in the frame of the first step's base."""
    from mavp.geometry import se2_relative
    from mavp.localisation.online import VisualOdometryPose

    vo = _vo(robot)
    priors = []
    track = vo.track

    def recording(*a, motion_prior=None, **kw):
        priors.append(motion_prior)
        return track(*a, motion_prior=motion_prior, **kw)

    vo.track = recording
    source = VisualOdometryPose(vo, robot)
    trace = _drive(env, source, 30)
    # the VO gets the camera's motion by the base odometry: none at the first step, then each step's
    assert priors[0] is None and all(p is not None for p in priors[1:])
    steps = [np.linalg.norm(p[:3, 3]) for p in priors[1:]]
    assert 0.005 < np.median(steps) < 0.05, steps  # 0.15-0.2 m/s at 10 Hz, and the turn
    start = trace[0][1]
    assert np.allclose(trace[0][0], 0.0, atol=1e-6)  # identity at the start, like the base odometry
    true_rel = np.stack([se2_relative(start, gt) for _, gt in trace])
    est = np.stack([p for p, _ in trace])
    err = np.hypot(*(est[:, :2] - true_rel[:, :2]).T)
    assert np.abs(true_rel[-1, :2]).max() > 0.1  # it drove
    assert err.max() < 0.03, err.max()
    assert source.take_stats()["vo_frames"] == 30


def test_moving_masks_get_the_vo_poses_of_the_steps_before(env, loc_map, robot):
    """With the head VO as the odometry, each query and its earlier frames carry the VO's camera
    poses (the moving masks then take the camera's motion from it); after a loss of tracking
    the frames before it no longer do."""
    seen = []

    class Recording(Localiser):
        def localise(self, left, right=None, state=None, odom_pose=None, earlier=(), vo_from_cam=None):
            seen.append((source._k, vo_from_cam, [e.vo_from_cam for e in earlier]))
            return super().localise(left, right, state, odom_pose, earlier, vo_from_cam)

    loc = Recording(loc_map, LocaliserConfig(moving_masks="stereo-flow"), robot=robot)
    vo = _vo(robot)
    track, lose_at, calls = vo.track, 9, []

    def losing(*a, **kw):  # the VO reports a loss at one step, as when a carried box fills the view
        r = track(*a, **kw)
        calls.append(r)
        if len(calls) == lose_at + 1:
            from dataclasses import replace

            r = replace(r, tracking_lost=True)
        return r

    vo.track = losing
    source = MapLocalisedPose(loc, robot, AlignmentConfig(mode="ongoing"), every_n_steps=5, odometry=vo)
    _drive(env, source, 11)
    for k, now, before in seen:  # a query at step k: the VO poses of steps k-3 and k-1, and of k
        assert now is not None
        if k < lose_at:
            assert np.allclose(now, calls[k].odom_from_cam)
        steps = [j for j in (k - 3, k - 1) if j >= 0]
        assert len(before) == len(steps), seen
        for j, b in zip(steps, before, strict=True):
            if j < lose_at <= k:  # tracking was lost since step j: it no longer shares the stretch
                assert b is None
            else:
                assert b is not None and np.allclose(b, calls[j].odom_from_cam)
    assert any(j < lose_at <= k for k, _, _ in seen for j in (k - 3, k - 1))  # a query saw the loss
    assert any(k < lose_at and len(b) == 2 for k, _, b in seen)
    assert source.stats.vo_lost == 1


def _blind(obs):
    """The observation with both head images black: the stereo VO has nothing to track."""
    from dataclasses import replace

    images = dict(obs.images)
    for cam in ("head_left", "head_right"):
        images[cam] = np.zeros_like(images[cam])
    return replace(obs, images=images)


def _next(env):
    """The next step's observation with the base still."""
    home = env.task.home_posture()
    env.apply(Command(np.zeros(3), home["torso"], home["arm"], np.zeros(2)))
    return env.observe()


@pytest.mark.parametrize("mode", ["initial", "ongoing"])
def test_a_tracking_reset_ends_an_initial_alignment_session(env, loc_map, robot, mode):
    """As in the paper's Q8: under the initial alignment a loss of the head VO's tracking leaves
    an alignment nothing can correct, so the session ends: no pose from then on, through a
    ``reset`` that keeps the session, until a new session. Ongoing localisation goes on."""
    loc = Localiser(loc_map, LocaliserConfig(), robot=robot)
    source = MapLocalisedPose(loc, robot, AlignmentConfig(mode=mode), every_n_steps=5, odometry=_vo(robot))
    trace = _drive(env, source, 20)
    assert trace[-1][0] is not None and source.session_ended is None
    lost = source.stats.vo_lost
    pose = source.pose(_blind(env.observe()))
    assert source.stats.vo_lost == lost + 1  # the blind frame lost the VO's tracking
    if mode == "ongoing":
        assert source.session_ended is None
        return
    assert pose is None and "tracking" in source.session_ended
    assert source.pose(_next(env)) is None  # tracking is back, the alignment is not
    source.keep_session = True
    source.reset(_next(env))
    assert source.session_ended is not None and source.pose(_next(env)) is None
    source.keep_session = False  # a new session: a new alignment
    source.reset(_next(env))
    assert source.session_ended is None
