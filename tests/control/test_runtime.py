"""The runtime loop's chunk execution, target hysteresis, deadband and pose-noise injection,
against hand computations. The policy here is a fixed table of chunks (what the loop sees of
any policy), so every number can be checked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.control.runtime import POSE_NOISE_LEVELS, PolicyRunner, RuntimeConfig
from mavp.policy.variants import get_variant
from mavp.robot.interface import Observation, PoseSource


class ChunkTable:
    """Returns the chunk given at construction; records the pose inputs it was given."""

    def __init__(self, variant: str, base: np.ndarray):
        self.spec = get_variant(variant)
        self.base = np.asarray(base, float)
        self.inputs: list = []

    def reset(self):
        self.inputs.clear()

    def predict(self, obs):
        self.inputs.append(None if obs["base_pose"] is None else np.array(obs["base_pose"]))
        h = len(self.base)
        return {"base": self.base.copy(), "torso": np.zeros((h, 2)), "arm": np.zeros((h, 14)),
                "gripper": np.full((h, 2), 1.2)}


class FixedPose(PoseSource):
    def __init__(self, pose):
        self.p = np.asarray(pose, float)

    def pose(self, obs):
        return self.p.copy()


def _obs(t=0.0):
    return Observation(time=t, images={}, state=np.zeros(18), odom_pose=np.zeros(3))


def test_chunk_is_executed_then_replanned():
    base = np.array([[0.1, 0.0, 0.0]] * 6)
    pol = ChunkTable("velocity", base)
    runner = PolicyRunner(pol, FixedPose([0, 0, 0]), RuntimeConfig(replan_every=3), np.random.default_rng(0))
    runner.reset(_obs())
    for _ in range(7):
        cmd, _ = runner.act(_obs())
    assert len(runner.latencies_ms) == 3  # queried at steps 0, 3, 6
    np.testing.assert_allclose(cmd.base_velocity, [0.1, 0.0, 0.0])
    np.testing.assert_allclose(cmd.gripper, [1.0, 1.0])  # clipped to [0, 1]


def test_velocity_deadband_zeroes_tiny_commands():
    pol = ChunkTable("velocity", np.array([[0.004, -0.003, 0.01]] * 4))
    runner = PolicyRunner(pol, FixedPose([0, 0, 0]), RuntimeConfig(), np.random.default_rng(0))
    runner.reset(_obs())
    cmd, _ = runner.act(_obs())
    np.testing.assert_allclose(cmd.base_velocity, 0.0)


def test_velocity_variants_keep_the_controller_speed_caps():
    from mavp.control.base_controller import BaseControllerConfig

    pol = ChunkTable("velocity", np.array([[0.6, 0.8, -2.0]] * 4))  # 1 m/s, -2 rad/s predicted
    cfg = RuntimeConfig(controller=BaseControllerConfig(max_speed_xy=0.25, max_yaw_rate=0.5))
    runner = PolicyRunner(pol, FixedPose([0, 0, 0]), cfg, np.random.default_rng(0))
    runner.reset(_obs())
    cmd, _ = runner.act(_obs())
    np.testing.assert_allclose(cmd.base_velocity, [0.15, 0.2, -0.5])  # direction kept, speed capped


def test_target_hysteresis_holds_a_parked_base():
    # targets creep by 2 mm per step from the current pose: within the 1 cm deadband
    base = np.array([[0.002 * (k + 1), 0.0, 0.0] for k in range(4)])
    pol = ChunkTable("map-pose", base)
    runner = PolicyRunner(pol, FixedPose([0, 0, 0]), RuntimeConfig(replan_every=4), np.random.default_rng(0))
    runner.reset(_obs())
    first, log = runner.act(_obs())
    np.testing.assert_allclose(log.target, base[0])  # the first target is taken as it is
    for _ in range(3):
        _, log = runner.act(_obs())
        np.testing.assert_allclose(log.target, base[0])  # later small changes are ignored


def test_target_hysteresis_follows_real_motion():
    base = np.array([[0.03 * (k + 1), 0.0, 0.0] for k in range(4)])
    pol = ChunkTable("map-pose", base)
    runner = PolicyRunner(pol, FixedPose([0, 0, 0]), RuntimeConfig(replan_every=4), np.random.default_rng(0))
    runner.reset(_obs())
    for k in range(4):
        _, log = runner.act(_obs())
        np.testing.assert_allclose(log.target, base[k])


def test_park_hold_keeps_a_parked_base_against_slow_creep_and_lets_it_drive_off():
    # the target stands for 3 steps, then creeps 6 mm a step for 6 steps (3.6 cm in all: past
    # the 1 cm deadband, inside a 4 cm hold), then drives off 10 cm a step
    xs = [0.0] * 3 + [0.006 * (k + 1) for k in range(6)] + [0.036 + 0.1 * (k + 1) for k in range(3)]
    base = np.array([[x, 0.0, 0.0] for x in xs])

    def targets(cfg):
        runner = PolicyRunner(ChunkTable("map-pose", base), FixedPose([0, 0, 0]), cfg, np.random.default_rng(0))
        runner.reset(_obs())
        return [runner.act(_obs())[1].target[0] for _ in xs]

    plain = targets(RuntimeConfig(replan_every=len(xs)))
    assert plain[8] == pytest.approx(0.036)                   # without the hold it creeps along
    held = targets(RuntimeConfig(replan_every=len(xs), park_hold_m=0.04, park_hold_steps=2))
    assert held[:9] == pytest.approx([0.0] * 9)               # parked: the creep is held off
    assert held[9:] == pytest.approx(xs[9:])                  # a real drive releases it at once
    with pytest.raises(ValueError, match="park_hold_m"):
        RuntimeConfig(park_hold_m=-0.01)


@pytest.mark.parametrize("level", ["low", "high"])
def test_pose_noise_reaches_only_the_policy_input(level):
    pose = np.array([1.0, 2.0, np.pi - 0.001])
    pol = ChunkTable("map-pose", np.array([[1.0, 2.0, np.pi - 0.001]] * 2))
    runner = PolicyRunner(pol, FixedPose(pose), RuntimeConfig(replan_every=1, pose_noise=level),
                          np.random.default_rng(0))
    runner.reset(_obs())
    logs = [runner.act(_obs())[1] for _ in range(200)]
    seen = np.array(pol.inputs)
    s_xy, s_yaw = POSE_NOISE_LEVELS[level]
    assert abs(np.std(seen[:, 0] - pose[0]) - s_xy) < 0.25 * s_xy
    dyaw = np.angle(np.exp(1j * (seen[:, 2] - pose[2])))
    assert abs(np.std(dyaw) - s_yaw) < 0.25 * s_yaw
    assert (seen[:, 2] <= np.pi).all() and (seen[:, 2] > -np.pi).all()
    for log in logs:  # the controller kept the clean estimate
        np.testing.assert_allclose(log.pose, pose)


def test_held_pose_noise_is_one_offset_per_rollout():
    pose = np.array([1.0, 2.0, 0.5])
    pol = ChunkTable("map-pose", np.array([[1.0, 2.0, 0.5]] * 2))
    runner = PolicyRunner(pol, FixedPose(pose), RuntimeConfig(replan_every=1, pose_noise="high",
                                                              pose_noise_model="held"), np.random.default_rng(0))
    offsets = []
    for _ in range(300):
        runner.reset(_obs())  # a new rollout: a new offset
        for _ in range(5):
            runner.act(_obs())
        seen = np.array(pol.inputs) - pose
        np.testing.assert_allclose(seen, np.broadcast_to(seen[0], seen.shape))  # held within the rollout
        offsets.append(seen[0])
    offsets = np.array(offsets)
    s_xy, s_yaw = POSE_NOISE_LEVELS["high"]
    assert abs(np.std(offsets[:, 0]) - s_xy) < 0.15 * s_xy and abs(np.std(offsets[:, 2]) - s_yaw) < 0.15 * s_yaw
    assert len(np.unique(offsets[:, 0])) == 300
    with pytest.raises(ValueError, match="pose_noise_model"):
        RuntimeConfig(pose_noise="low", pose_noise_model="sometimes")


def test_an_explicit_pose_noise_sigma_replaces_the_level():
    pose = np.array([1.0, 2.0, 0.5])
    sigma = (0.03, 0.003, 0.02)  # x, y and yaw each their own
    pol = ChunkTable("map-pose", np.array([[1.0, 2.0, 0.5]] * 2))
    runner = PolicyRunner(pol, FixedPose(pose), RuntimeConfig(replan_every=1, pose_noise_sigma=list(sigma)),
                          np.random.default_rng(0))
    runner.reset(_obs())
    for _ in range(400):
        runner.act(_obs())
    std = np.std(np.array(pol.inputs) - pose, axis=0)
    np.testing.assert_allclose(std, sigma, rtol=0.15)
    with pytest.raises(ValueError, match="not both"):
        RuntimeConfig(pose_noise="low", pose_noise_sigma=sigma)
    with pytest.raises(ValueError, match="three finite values"):
        RuntimeConfig(pose_noise_sigma=(0.01, float("nan"), 0.0))
    with pytest.raises(ValueError, match="three finite values"):
        RuntimeConfig(pose_noise_sigma=(0.01, 0.01))


def test_stale_odometry_stops_the_base_and_holds_the_arms():
    base = np.array([[0.1, 0.0, 0.0]] * 10)
    pol = ChunkTable("velocity", base)
    runner = PolicyRunner(pol, FixedPose([0, 0, 0]), RuntimeConfig(replan_every=10, odom_timeout_s=0.5),
                          np.random.default_rng(0))
    runner.reset(_obs())
    cmd, log = runner.act(Observation(time=0.0, images={}, state=np.zeros(18), odom_pose=np.zeros(3), odom_time=0.0))
    assert log.watchdog is None and cmd.base_velocity[0] == pytest.approx(0.1)
    stale = Observation(time=0.9, images={}, state=np.ones(18), odom_pose=np.zeros(3), odom_time=0.2)
    cmd, log = runner.act(stale)
    assert "odometry" in log.watchdog
    np.testing.assert_array_equal(cmd.base_velocity, 0.0)
    np.testing.assert_allclose(cmd.gripper, [1.0, 1.0])  # the last command, not the measured state
    fresh = Observation(time=1.0, images={}, state=np.zeros(18), odom_pose=np.zeros(3), odom_time=1.0)
    cmd, log = runner.act(fresh)  # recovers by itself and replans
    assert log.watchdog is None and cmd.base_velocity[0] == pytest.approx(0.1)
    assert runner.watchdog_stops == 1 and len(runner.latencies_ms) == 2


class NoPose(PoseSource):
    def __init__(self, value):
        self.value = value

    def pose(self, obs):
        return self.value


@pytest.mark.parametrize("value", [None, np.array([0.0, np.nan, 0.0])])
def test_missing_or_nan_pose_stops_a_pose_variant(value):
    pol = ChunkTable("map-pose", np.array([[0.5, 0.0, 0.0]] * 4))
    runner = PolicyRunner(pol, NoPose(value), RuntimeConfig(), np.random.default_rng(0))
    runner.reset(_obs())
    state = np.arange(18, dtype=float) / 100
    cmd, log = runner.act(Observation(time=0.0, images={}, state=state, odom_pose=np.zeros(3)))
    assert log.watchdog and "pose" in log.watchdog
    np.testing.assert_array_equal(cmd.base_velocity, 0.0)
    np.testing.assert_allclose(cmd.arm, state[:14])  # nothing commanded yet: hold the measured state
    assert pol.inputs == []  # the policy was never fed a bad pose


def test_velocity_variant_needs_no_pose():
    pol = ChunkTable("velocity", np.array([[0.1, 0.0, 0.0]] * 4))
    runner = PolicyRunner(pol, NoPose(None), RuntimeConfig(), np.random.default_rng(0))
    runner.reset(_obs())
    cmd, log = runner.act(_obs())
    assert log.watchdog is None and cmd.base_velocity[0] == pytest.approx(0.1)


class HistoryTable(ChunkTable):
    """A chunk table that also records the frames it was shown without predicting."""

    n_obs_steps = 2

    def __init__(self, *a):
        super().__init__(*a)
        self.observed = 0

    def observe(self, obs):
        self.observed += 1


def test_a_policy_with_history_sees_every_frame():
    pol = HistoryTable("velocity", np.array([[0.1, 0.0, 0.0]] * 4))
    runner = PolicyRunner(pol, FixedPose([0, 0, 0]), RuntimeConfig(replan_every=4), np.random.default_rng(0))
    runner.reset(_obs())
    for _ in range(8):
        runner.act(_obs())
    assert len(runner.latencies_ms) == 2 and pol.observed == 6  # predicted at 0 and 4, observed the rest


class EnsembledTargets:
    """A temporally ensembled policy: one target per step(), moving 2 cm per step along x."""

    def __init__(self):
        self.spec = get_variant("map-pose")
        self.k = 0

    def reset(self):
        self.k = 0

    def step(self, obs):
        self.k += 1
        return {"base": np.array([0.02 * self.k, 0.0, 0.0]), "torso": np.zeros(2), "arm": np.zeros(14),
                "gripper": np.zeros(2)}


def test_feedforward_follows_ensembled_targets():
    from mavp.control.base_controller import BaseControllerConfig

    cfg = RuntimeConfig(replan_every=1, temporal_ensemble=True, controller=BaseControllerConfig(mode="ff"))
    runner = PolicyRunner(EnsembledTargets(), FixedPose([0, 0, 0]), cfg, np.random.default_rng(0))
    runner.reset(_obs())
    speeds = [runner.act(_obs())[0].base_velocity[0] for _ in range(6)]
    assert speeds[0] == 0.0  # nothing to differentiate yet
    assert speeds[-1] == pytest.approx(0.2, abs=1e-6)  # 2 cm per 0.1 s step, reached within the accel limit


def test_pose_sources_have_the_protocols_members():
    """The runtime, eval and serve call these on any source instead of probing for them."""
    from mavp.control.runtime import GroundTruthPose, OdometryPose

    for source in (GroundTruthPose(), OdometryPose(), FixedPose([0, 0, 0])):
        assert source.cameras == () and source.keep_session is False and source.take_stats() is None
    assert (GroundTruthPose().frame, OdometryPose().frame) == ("map", "odom")
