"""Scripted "teleoperation": primitives that drive the base and arms like a person would.

A teleoperator sees the scene, so the demonstrator may read the simulator's true state; it
commands the base with velocities (like the paper's teleoperation) with varied speed profiles,
pauses, slightly different paths and small corrections. Task scripts compose the primitives
below as generators that yield one ``Command`` per control step.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from mavp.geometry import se2_difference, world_to_body_velocity, wrap_angle
from mavp.robot.interface import Command
from mavp.sim.ik import ArmIK, down_rotation

SIDES = ("left", "right")


def min_jerk(tau: float) -> float:
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


class Teleoperator:
    """Holds the current arm/torso/gripper targets and yields commands."""

    def __init__(self, env, rng: np.random.Generator):
        self.env = env
        self.rng = rng
        self.dt = env.dt
        home = env.task.home_posture()
        self.arm = np.array(home["arm"], float)
        self.torso = np.array(home["torso"], float)
        self.grip = np.zeros(2)
        self.ik = ArmIK(env)
        self.rest = np.array(home["arm"], float)
        self.speed = float(rng.uniform(0.8, 1.2))  # this operator's overall pace
        self.max_ik_error = 0.0

    def command(self, base_velocity=(0.0, 0.0, 0.0)) -> Command:
        return Command(np.asarray(base_velocity, float), self.torso.copy(), self.arm.copy(), self.grip.copy())

    def duration(self, nominal_s: float) -> int:
        """Control steps for a motion of nominal duration, varied like a person's pace."""
        return max(2, int(round(nominal_s / self.speed * self.rng.uniform(0.85, 1.2) / self.dt)))

    # ------------------------------------------------------------------ idle
    def pause(self, seconds: float) -> Iterator[Command]:
        for _ in range(max(0, int(round(seconds / self.dt)))):
            yield self.command()

    def random_pause(self, lo: float = 0.0, hi: float = 0.8) -> Iterator[Command]:
        yield from self.pause(float(self.rng.uniform(lo, hi)))

    # ------------------------------------------------------------------ base
    def drive_to(self, target, via_offset_sigma: float = 0.0, tol_m: float = 0.005,
                 tol_rad: float = math.radians(0.4), timeout_s: float = 30.0,
                 approach_m: float = 0.0) -> Iterator[Command]:
        """Drive the base to a world pose (x, y, yaw) under visual feedback (true pose).

        ``approach_m`` > 0: the base first passes (without stopping) a point that far behind the
        target along the target's heading, so that it arrives driving straight ahead, as a person
        lines a base up before creeping in; the detour of ``via_offset_sigma`` lies before it."""
        target = np.asarray(target, float)
        if approach_m > 0:
            heading = np.array([math.cos(target[2]), math.sin(target[2])])
            lined_up = np.r_[target[:2] - approach_m * heading, target[2]]
            yield from self._via(lined_up, via_offset_sigma, timeout_s)
            yield from self._drive(lined_up, tol_m=0.02, tol_rad=math.radians(3), timeout_s=timeout_s, stop=False)
        else:
            yield from self._via(target, via_offset_sigma, timeout_s)
        yield from self._drive(target, tol_m, tol_rad, timeout_s, stop=True)

    def _via(self, target: np.ndarray, via_offset_sigma: float, timeout_s: float) -> Iterator[Command]:
        """Through a point halfway to ``target``, pushed sideways by N(0, via_offset_sigma) m."""
        if via_offset_sigma > 0:
            start = self.env.base_pose()
            mid = 0.5 * (start + target)
            d = target[:2] - start[:2]
            n = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-9)
            mid[:2] += n * self.rng.normal(0.0, via_offset_sigma)
            mid[2] = start[2] + 0.5 * wrap_angle(target[2] - start[2])
            yield from self._drive(mid, tol_m=0.08, tol_rad=math.radians(8), timeout_s=timeout_s, stop=False)

    def _drive(self, target, tol_m, tol_rad, timeout_s, stop: bool) -> Iterator[Command]:
        vmax = float(self.rng.uniform(0.22, 0.38)) * self.speed
        wmax = float(self.rng.uniform(0.5, 0.8)) * self.speed
        acc = 0.5
        settled = 0
        integral = np.zeros(3)  # a person pushes harder when the base does not get there
        for _ in range(int(timeout_s / self.dt)):
            pose = self.env.base_pose()
            err = se2_difference(target, pose)  # world-frame dx, dy and wrapped dyaw
            dist = float(np.hypot(err[0], err[1]))
            if dist < tol_m and abs(err[2]) < tol_rad:
                settled += 1
                if settled >= (2 if stop else 1):
                    break
                yield self.command()
                continue
            settled = 0
            if dist < 0.1:
                integral += err * self.dt
            speed = min(vmax, math.sqrt(2 * acc * 0.6 * dist), 1.6 * dist + 0.015)
            v_world = err[:2] / (dist + 1e-9) * speed if dist > tol_m * 0.5 else np.zeros(2)
            v_world = v_world + 1.0 * integral[:2]
            w = float(np.clip(1.8 * err[2] + 1.0 * integral[2], -wmax, wmax))
            if abs(err[2]) > tol_rad * 0.5 and abs(w) < 0.03:
                w = math.copysign(0.03, err[2])
            v_body = world_to_body_velocity(v_world, pose[2])
            jitter = 1.0 + self.rng.normal(0.0, 0.03)
            yield self.command((v_body[0] * jitter, v_body[1] * jitter, w))
        if stop:
            yield self.command()

    # ------------------------------------------------------------------ arms
    def move_hands(self, targets: dict, nominal_s: float) -> Iterator[Command]:
        """Move each named hand's pinch point in a min-jerk straight line to (pos, yaw) in the
        world frame; IK each step (so the motion adapts to where the base actually is)."""
        n = self.duration(nominal_s)
        starts = {side: self.env.pinch_pos(side) for side in targets}
        for k in range(1, n + 1):
            s = min_jerk(k / n)
            for side, (pos, yaw) in targets.items():
                p = (1 - s) * starts[side] + s * np.asarray(pos, float)
                sl = slice(0, 7) if side == "left" else slice(7, 14)
                q, err = self.ik.solve(side, p, down_rotation(yaw), self.arm[sl], q_rest=self.rest[sl])
                self.arm[sl] = q
                if k == n:
                    self.max_ik_error = max(self.max_ik_error, err)
            yield self.command()

    def move_hand(self, side: str, pos, yaw: float, nominal_s: float) -> Iterator[Command]:
        yield from self.move_hands({side: (pos, yaw)}, nominal_s)

    def arms_home(self, nominal_s: float = 1.2, sides=SIDES) -> Iterator[Command]:
        n = self.duration(nominal_s)
        start = self.arm.copy()
        for k in range(1, n + 1):
            s = min_jerk(k / n)
            for side in sides:
                sl = slice(0, 7) if side == "left" else slice(7, 14)
                self.arm[sl] = (1 - s) * start[sl] + s * self.rest[sl]
            yield self.command()

    def gripper(self, side: str, value: float, nominal_s: float = 0.4) -> Iterator[Command]:
        self.grip[0 if side == "left" else 1] = value
        yield from self.pause(nominal_s)

    def grippers(self, value: float, nominal_s: float = 0.4) -> Iterator[Command]:
        self.grip[:] = value
        yield from self.pause(nominal_s)

    def hand_yaw(self, base_yaw_offset: float = 0.0) -> float:
        """Gripper yaw aligned with the base heading (plus an offset)."""
        return float(self.env.base_pose()[2] + base_yaw_offset)


def run_demonstration(env, seed: int, record=None, max_steps: int | None = None):
    """Reset ``env`` with ``seed`` and play the task's scripted demonstration. ``record`` is
    called as record(observation, command) before each command is applied. Returns
    (success, steps)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    obs = env.reset(seed)
    op = Teleoperator(env, rng)
    limit = max_steps or int(env.task.max_duration_s * env.control_hz)
    steps = 0
    for cmd in env.task.demonstration(env, op):
        if record is not None:
            record(obs, cmd)
        env.apply(cmd)
        obs = env.observe() if record is not None else None
        steps += 1
        if steps >= limit:
            break
    # hold still for a moment so the final state settles (and is recorded)
    for cmd in op.pause(0.5):
        if record is not None:
            record(obs, cmd)
        env.apply(cmd)
        obs = env.observe() if record is not None else None
        steps += 1
    return env.success, steps
