"""The base controller closing the loop in the simulator, under the base error model (gain,
bias, noise, slip, latency, acceleration limits of ``sim_params.yaml``), with the true base pose
as the estimate: a step target is reached to within 1 cm and 0.5 deg, a ramp is tracked with
bounded lag, and no command breaks the controller's limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavp.control.base_controller import BaseController, BaseControllerConfig
from mavp.geometry import se2_compose, wrap_angle
from mavp.robot.interface import Command
from mavp.sim.env import SimEnv

TASK = "disassemble_and_deliver"


@pytest.fixture(scope="module")
def env():
    e = SimEnv(TASK, render=False)
    yield e
    e.close()


def _hold_posture(env) -> tuple[np.ndarray, np.ndarray]:
    home = env.task.home_posture()
    return np.asarray(home["torso"], float), np.asarray(home["arm"], float)


def _drive(env, controller: BaseController, targets) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Track a sequence of (3,) map-frame targets, one per control step; returns poses, commands."""
    torso, arm = _hold_posture(env)
    poses, commands = [], []
    targets = [np.asarray(t, float) for t in targets]
    for k, target in enumerate(targets):
        nxt = targets[k + 1] if k + 1 < len(targets) else None
        pose = env.base_pose()
        v = controller.command(target, nxt, pose)
        commands.append(v)
        env.apply(Command(v, torso, arm, np.zeros(2)))
        poses.append(env.base_pose())
    return poses, commands


def _within_limits(commands, cfg: BaseControllerConfig) -> None:
    prev = np.zeros(3)
    for v in commands:
        assert math.hypot(v[0], v[1]) <= cfg.max_speed_xy + 1e-9
        assert abs(v[2]) <= cfg.max_yaw_rate + 1e-9
        assert math.hypot(v[0] - prev[0], v[1] - prev[1]) <= cfg.max_accel_xy * cfg.dt + 1e-9
        assert abs(v[2] - prev[2]) <= cfg.max_yaw_accel * cfg.dt + 1e-9
        prev = v


def test_step_target_reached_under_base_error(env):
    env.reset(seed=3)
    cfg = BaseControllerConfig(mode="ff+fb", dt=env.dt)
    ctrl = BaseController(cfg)
    start = env.base_pose()
    target = se2_compose(start, np.array([0.30, -0.15, math.radians(20)]))
    poses, commands = _drive(env, ctrl, [target] * int(8.0 / env.dt))
    final = np.mean(poses[-10:], axis=0)
    assert math.hypot(*(final[:2] - target[:2])) <= 0.01
    assert abs(math.degrees(wrap_angle(final[2] - target[2]))) <= 0.5
    _within_limits(commands, cfg)


def test_ff_alone_keeps_an_offset_that_feedback_removes(env):
    """Feedforward alone integrates the execution error of the base model; feedback removes it."""
    errors = {}
    for mode in ("ff", "ff+fb"):
        env.reset(seed=4)
        start = env.base_pose()
        # a 1 m straight ramp at 0.2 m/s, then hold
        n = int(5.0 / env.dt)
        ramp = [se2_compose(start, np.array([0.2 * env.dt * k, 0.0, 0.0])) for k in range(n)]
        targets = ramp + [ramp[-1]] * int(3.0 / env.dt)
        cfg = BaseControllerConfig(mode=mode, dt=env.dt)
        poses, commands = _drive(env, BaseController(cfg), targets)
        errors[mode] = math.hypot(*(poses[-1][:2] - targets[-1][:2]))
        _within_limits(commands, cfg)
        if mode == "ff+fb":
            lag = [math.hypot(*(p[:2] - t[:2])) for p, t in zip(poses[:n], targets[:n], strict=True)]
            assert max(lag) < 0.08  # bounded tracking error on the ramp
    assert errors["ff+fb"] <= 0.01
    assert errors["ff"] > 2 * errors["ff+fb"]
