from collections import deque

import numpy as np
import pytest

from mavp.control.base_controller import (
    BaseController,
    BaseControllerConfig,
    feedback_velocity,
    feedforward_velocity,
    limit_velocity,
    select_targets,
)
from mavp.geometry import body_to_world_velocity, se2_difference, wrap_angle

DT = 0.1


class KinematicBase:
    """Omnidirectional base: executes gain * command + bias (body frame) one step late."""

    def __init__(self, pose, gain=(1.0, 1.0, 1.0), bias=(0.0, 0.0, 0.0), substeps=20):
        self.pose = np.array(pose, dtype=float)
        self.unwrapped_yaw = float(self.pose[2])
        self.gain = np.asarray(gain, dtype=float)
        self.bias = np.asarray(bias, dtype=float)
        self.substeps = substeps
        self.queue = deque([np.zeros(3)])  # one step of latency

    def step(self, command):
        self.queue.append(np.asarray(command, dtype=float))
        v_body = self.gain * self.queue.popleft() + self.bias
        h = DT / self.substeps
        for _ in range(self.substeps):
            self.pose[:2] += h * body_to_world_velocity(v_body[:2], self.pose[2])
            self.pose[2] = wrap_angle(self.pose[2] + h * v_body[2])
            self.unwrapped_yaw += h * v_body[2]


def run(controller, targets, base):
    """Track targets (K + 1, 3); returns poses (K + 1, 3), commands (K, 3), unwrapped yaw."""
    controller.reset()
    poses, commands, yaws = [base.pose.copy()], [], [base.unwrapped_yaw]
    for k in range(len(targets) - 1):
        cmd = controller.command(targets[k], targets[k + 1], base.pose.copy())
        base.step(cmd)
        commands.append(cmd)
        poses.append(base.pose.copy())
        yaws.append(base.unwrapped_yaw)
    return np.array(poses), np.array(commands), np.array(yaws)


def errors(targets, poses):
    """Position error (m) and absolute yaw error (rad) per step."""
    d = se2_difference(targets, poses)
    return np.hypot(d[:, 0], d[:, 1]), np.abs(d[:, 2])


def ramp(start, velocity, steps):
    t = np.arange(steps + 1)[:, None] * DT
    out = np.asarray(start) + t * np.asarray(velocity)
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def test_step_target_reached_with_feedback_despite_gain_error_bias_and_latency():
    base = KinematicBase([0.0, 0.0, 0.0], gain=(0.9, 1.1, 0.95), bias=(0.01, -0.008, 0.005))
    targets = np.tile([1.0, -0.5, 0.8], (151, 1))
    poses, _, _ = run(BaseController(BaseControllerConfig(mode="ff+fb")), targets, base)
    pos_err, yaw_err = errors(targets, poses)
    assert pos_err[-20:].max() <= 0.01
    assert np.rad2deg(yaw_err[-20:].max()) <= 0.5


def test_ramp_tracked_with_bounded_error_across_pi():
    # Yaw starts at 3.0 rad and turns at 0.1 rad/s, crossing +-pi within the run.
    targets = ramp([0.0, 0.0, 3.0], [0.2, 0.05, 0.1], 100)
    fb_poses, _, fb_yaw = run(
        BaseController(BaseControllerConfig(mode="ff+fb")),
        targets,
        KinematicBase(targets[0], gain=(0.9, 1.05, 0.9)),
    )
    pos_err, yaw_err = errors(targets, fb_poses)
    assert pos_err[20:].max() < 0.03
    assert np.rad2deg(yaw_err[20:].max()) < 1.0
    assert fb_yaw[-1] > np.pi  # it really went across +-pi, the short way
    ff_poses, _, _ = run(
        BaseController(BaseControllerConfig(mode="ff")),
        targets,
        KinematicBase(targets[0], gain=(0.9, 1.05, 0.9)),
    )
    ff_err, _ = errors(targets, ff_poses)
    # Feedforward alone integrates the gain error into a growing offset.
    assert ff_err[-1] > 3 * pos_err[20:].max()
    assert ff_err[-1] > ff_err[50]


def test_feedforward_alone_keeps_an_initial_offset_feedback_removes_it():
    targets = ramp([0.0, 0.0, 0.3], [0.15, 0.0, 0.05], 120)
    start = targets[0] + np.array([0.0, 0.2, 0.1])
    ff_poses, _, _ = run(
        BaseController(BaseControllerConfig(mode="ff")), targets, KinematicBase(start)
    )
    fb_poses, _, _ = run(
        BaseController(BaseControllerConfig(mode="ff+fb")), targets, KinematicBase(start)
    )
    ff_err, ff_yaw = errors(targets, ff_poses)
    fb_err, fb_yaw = errors(targets, fb_poses)
    assert ff_err[-1] > 0.15 and ff_yaw[-1] > 0.08
    assert fb_err[-1] < 0.01 and fb_yaw[-1] < np.deg2rad(0.5)


def test_yaw_target_across_pi_takes_the_short_way():
    base = KinematicBase([0.0, 0.0, 3.0])
    targets = np.tile([0.0, 0.0, -3.0], (60, 1))  # 0.283 rad away going up through pi
    poses, commands, yaw = run(BaseController(), targets, base)
    goal = 3.0 + (2 * np.pi - 6.0)  # -3.0 reached through +pi
    reach = int(np.argmax(goal - yaw < np.deg2rad(1.0)))
    assert reach > 0
    assert np.all(commands[:reach, 2] >= -1e-12)  # turns up through pi, never the long way
    assert np.all(np.diff(yaw[:reach]) >= -1e-12)
    assert yaw.max() < goal + np.deg2rad(0.3)  # the integral overshoots by a fraction of a degree at most
    _, yaw_err = errors(targets, poses)
    assert yaw_err[-1] < np.deg2rad(0.5)


def test_feedforward_yaw_across_pi_and_body_frame():
    ff = feedforward_velocity(
        [0.0, 0.0, np.deg2rad(179.0)], [0.0, 0.0, np.deg2rad(-179.0)], 0.0, DT
    )
    np.testing.assert_allclose(ff, [0.0, 0.0, np.deg2rad(2.0) / DT], atol=1e-12)
    # Target moving along world +y seen from a base facing +y: straight ahead.
    ff = feedforward_velocity([1.0, 1.0, 0.0], [1.0, 1.05, 0.0], np.pi / 2, DT)
    np.testing.assert_allclose(ff, [0.5, 0.0, 0.0], atol=1e-12)
    fb = feedback_velocity([1.0, 2.0, 0.0], [1.0, 1.0, np.pi / 2], kp_xy=2.0, kp_yaw=1.5)
    np.testing.assert_allclose(fb, [2.0, 0.0, -1.5 * np.pi / 2], atol=1e-12)


def test_deadband_shrinks_feedback_error():
    fb = feedback_velocity([0.004, 0.0, 0.001], [0.0, 0.0, 0.0], 2.0, 2.0, 0.005, 0.002)
    np.testing.assert_allclose(fb, 0.0)
    fb = feedback_velocity([0.03, 0.04, -0.01], [0.0, 0.0, 0.0], 2.0, 2.0, 0.01, 0.004)
    np.testing.assert_allclose(fb, [2.0 * 0.024, 2.0 * 0.032, -2.0 * 0.006], atol=1e-12)


@pytest.mark.parametrize("mode", ["ff", "ff+fb"])
def test_limits_never_exceeded(mode):
    cfg = BaseControllerConfig(
        mode=mode, max_speed_xy=0.4, max_yaw_rate=0.8, max_accel_xy=0.6, max_yaw_accel=1.5
    )
    rng = np.random.default_rng(40)
    # Jumpy targets and noisy pose estimates, far beyond what the limits allow.
    targets = np.column_stack(
        [rng.normal(scale=2.0, size=(301, 2)), rng.uniform(-np.pi, np.pi, 301)]
    )
    base = KinematicBase([0.0, 0.0, 0.0], gain=(1.1, 0.9, 1.05), bias=(0.02, 0.0, -0.01))
    ctrl = BaseController(cfg)
    ctrl.reset()
    previous = np.zeros(3)
    for k in range(300):
        noisy = base.pose + rng.normal(scale=[0.01, 0.01, 0.005])
        cmd = ctrl.command(targets[k], targets[k + 1], noisy)
        base.step(cmd)
        tol = 1e-12
        assert np.hypot(cmd[0], cmd[1]) <= cfg.max_speed_xy + tol
        assert abs(cmd[2]) <= cfg.max_yaw_rate + tol
        assert np.hypot(*(cmd[:2] - previous[:2])) <= cfg.max_accel_xy * cfg.dt + tol
        assert abs(cmd[2] - previous[2]) <= cfg.max_yaw_accel * cfg.dt + tol
        previous = cmd


def test_speed_clamp_keeps_direction_and_reset_velocity_is_respected():
    cfg = BaseControllerConfig(max_speed_xy=0.5, max_accel_xy=100.0, max_yaw_accel=100.0)
    out = limit_velocity([3.0, 4.0, 0.0], np.zeros(3), cfg)
    np.testing.assert_allclose(out, [0.3, 0.4, 0.0])
    ctrl = BaseController(BaseControllerConfig())
    ctrl.reset(initial_velocity=[0.3, 0.0, 0.0])
    cmd = ctrl.command([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    # Braking from 0.3 m/s is limited to max_accel_xy * dt = 0.1 m/s per step.
    np.testing.assert_allclose(cmd, [0.2, 0.0, 0.0], atol=1e-12)
    assert ctrl.last_terms is not None
    np.testing.assert_allclose(ctrl.last_terms.command, cmd)
    # An initial velocity beyond the speed cap still yields a command within it.
    ctrl.reset(initial_velocity=[2.0, 0.0, 3.0])
    cmd = ctrl.command([0.0, 0.0, 0.0], None, [0.0, 0.0, 0.0])
    assert np.hypot(cmd[0], cmd[1]) <= 0.5 + 1e-12 and abs(cmd[2]) <= 1.0 + 1e-12


def test_select_targets_and_chunk_command():
    chunk = np.column_stack([np.arange(5) * 0.01, np.zeros(5), np.zeros(5)])
    t, n = select_targets(chunk, 0)
    np.testing.assert_allclose([t[0], n[0]], [0.0, 0.01])
    t, n = select_targets(chunk, 1, lookahead_steps=2)
    np.testing.assert_allclose([t[0], n[0]], [0.03, 0.04])
    t, n = select_targets(chunk, 9)
    np.testing.assert_allclose([t[0], n[0]], [0.04, 0.04])
    with pytest.raises(ValueError, match="shape"):
        select_targets(np.zeros((4, 2)), 0)
    a = BaseController(BaseControllerConfig(lookahead_steps=1))
    b = BaseController(BaseControllerConfig(lookahead_steps=1))
    pose = np.array([0.005, -0.002, 0.01])
    np.testing.assert_allclose(
        a.command_from_chunk(chunk, 2, pose), b.command(chunk[3], chunk[4], pose)
    )


def test_nan_inputs_raise():
    ctrl = BaseController()
    with pytest.raises(ValueError, match="NaN"):
        ctrl.command([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        ctrl.command([0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="initial_velocity"):
        ctrl.reset(initial_velocity=[np.inf, 0.0, 0.0])


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("mode", "fb", "'ff' .* 'ff\\+fb'"),
        ("dt", 0.0, "dt must be"),
        ("dt", float("nan"), "dt must be"),
        ("kp_xy", -1.0, "kp_xy must be"),
        ("kp_yaw", 12.0, "kp_yaw \\* dt"),
        ("max_speed_xy", 0.0, "max_speed_xy"),
        ("max_yaw_rate", -0.5, "max_yaw_rate"),
        ("max_accel_xy", float("inf"), "max_accel_xy"),
        ("max_yaw_accel", "2", "max_yaw_accel"),
        ("lookahead_steps", -1, "lookahead_steps"),
        ("lookahead_steps", 1.5, "lookahead_steps must be an int"),
        ("deadband_xy_m", -0.01, "deadband_xy_m"),
        ("deadband_yaw_rad", float("nan"), "deadband_yaw_rad"),
    ],
)
def test_bad_config_raises(field, value, match):
    with pytest.raises(ValueError, match=match):
        BaseControllerConfig(**{field: value})


def test_config_is_frozen():
    cfg = BaseControllerConfig()
    with pytest.raises(AttributeError):
        cfg.kp_xy = 3.0  # type: ignore[misc]
