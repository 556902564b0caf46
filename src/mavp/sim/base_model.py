"""How the simulated base executes velocity commands, and how its odometry drifts.

A real omnidirectional base does not execute the commanded body-frame velocity exactly: wheel
radii and floor contact give a gain error and a bias, there is noise, occasional slip, latency
and an acceleration limit. Integrating commanded velocities therefore drifts, which is what
makes unanchored velocity control fail (paper Sec. I). Odometry integrates the executed motion
with its own small scale error and heading drift, in an episode-local ``odom`` frame.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from mavp.geometry import se2_compose, wrap_angle


class BaseExecution:
    """Per-episode base error model. ``step(command)`` takes the commanded body-frame velocity
    (vx, vy, wz) in m/s and rad/s and returns the executed one."""

    def __init__(self, params: dict, rng: np.random.Generator, dt: float):
        self.p = params
        self.dt = dt
        self.rng = rng
        self.gain = 1.0 + rng.normal(0.0, params["gain_sigma"], 3)
        self.bias = np.array([rng.normal(0.0, params["bias_xy_sigma"]),
                              rng.normal(0.0, params["bias_xy_sigma"]),
                              rng.normal(0.0, params["bias_yaw_sigma"])])
        self.queue: deque[np.ndarray] = deque([np.zeros(3)] * int(params["latency_steps"]))
        self.velocity = np.zeros(3)
        self.slip_left = 0
        self.slip_factor = 1.0

    def step(self, command: np.ndarray) -> np.ndarray:
        p = self.p
        command = np.asarray(command, dtype=float)
        self.queue.append(command.copy())
        cmd = self.queue.popleft()
        moving = bool(np.any(np.abs(cmd) > 1e-4))
        v = self.gain * cmd
        if moving or not p.get("bias_only_when_moving", True):
            v = v + self.bias
            v = v + self.rng.normal(0.0, 1.0, 3) * np.array(
                [p["noise_xy_sigma"], p["noise_xy_sigma"], p["noise_yaw_sigma"]])
        if self.slip_left == 0 and moving and self.rng.random() < p["slip_prob"]:
            lo, hi = p["slip_steps"]
            self.slip_left = int(self.rng.integers(lo, hi + 1))
            self.slip_factor = float(self.rng.uniform(*p["slip_factor"]))
        if self.slip_left > 0:
            v = v * self.slip_factor
            self.slip_left -= 1
        # acceleration and speed limits of the drive
        dv = v - self.velocity
        max_dv = np.array([p["max_accel_xy"], p["max_accel_xy"], p["max_accel_yaw"]]) * self.dt
        dv = np.clip(dv, -max_dv, max_dv)
        v = self.velocity + dv
        speed = float(np.hypot(v[0], v[1]))
        if speed > p["max_speed_xy"]:
            v[:2] *= p["max_speed_xy"] / speed
        v[2] = float(np.clip(v[2], -p["max_speed_yaw"], p["max_speed_yaw"]))
        self.velocity = v
        return v.copy()


class OdometryModel:
    """Integrates the executed body-frame motion into an ``odom`` frame that starts at
    identity, with per-episode scale errors, a slow heading drift and a random walk."""

    def __init__(self, params: dict, rng: np.random.Generator, dt: float):
        self.p = params
        self.rng = rng
        self.dt = dt
        self.scale = 1.0 + rng.normal(0.0, params["scale_sigma"])
        self.yaw_scale = 1.0 + rng.normal(0.0, params["yaw_scale_sigma"])
        self.yaw_drift = rng.normal(0.0, params["yaw_drift_sigma"])
        self.pose = np.zeros(3)  # odom_from_base (x, y, yaw)

    def reset(self) -> None:
        self.pose = np.zeros(3)

    def step(self, executed_body_velocity: np.ndarray) -> np.ndarray:
        v = np.asarray(executed_body_velocity, dtype=float)
        p = self.p
        moving = bool(np.any(np.abs(v) > 1e-4))
        d = np.array([v[0] * self.scale, v[1] * self.scale, v[2] * self.yaw_scale]) * self.dt
        if moving:
            d[2] += self.yaw_drift * self.dt
            d += self.rng.normal(0.0, 1.0, 3) * np.array(
                [p["noise_xy_sigma"], p["noise_xy_sigma"], p["noise_yaw_sigma"]])
        self.pose = se2_compose(self.pose, d)
        self.pose[2] = wrap_angle(self.pose[2])
        return self.pose.copy()
