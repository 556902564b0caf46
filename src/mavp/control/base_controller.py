"""Feedforward + pose-error feedback base controller (paper Sec. III, the Q5 ablation).

The policy predicts map-frame base-pose targets (x m, y m, yaw rad), one per control step of
`dt` seconds. Each step the controller turns the active target into a body-frame velocity
command (vx m/s, vy m/s, wz rad/s) for an omnidirectional base:

    feedforward = R(-yaw) (next_target - target) / dt        (yaw difference wrapped)
    feedback    = R(-yaw) [kp_xy e_xy + ki_xy sum(e_xy dt)],  kp_yaw e_yaw + ki_yaw sum(e_yaw dt)
    command     = limits(feedforward [+ feedback])

with e = target - pose (yaw wrapped). The integral part removes the steady-state offset that a
constant velocity bias of the base leaves under proportional feedback alone (b / kp: 0.6 cm for
a 1.2 cm/s bias at kp 2); it accumulates only while the error is inside ``integral_zone_*`` (near
a target, not during large moves) and its contribution is capped at ``max_integral_*``.

where yaw is the current estimated heading. "ff" follows changes of the targets only, so it
keeps any offset between target and base; "ff+fb" also corrects that offset. The limits cap
the speed (keeping the xy direction), the yaw rate, and the change from the previous command
(acceleration), in that order; every returned command satisfies all of them.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mavp.geometry import se2_difference, world_to_body_velocity

MODES = ("ff", "ff+fb")


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _positive(name: str, value: float, unit: str) -> None:
    if not (_is_real(value) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0 ({unit}), got {value!r}")


def _non_negative(name: str, value: float, unit: str) -> None:
    if not (_is_real(value) and math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be a finite number >= 0 ({unit}), got {value!r}")


@dataclass(frozen=True)
class BaseControllerConfig:
    """Gains and limits of the base controller. Units: metres, radians, seconds.

    mode: "ff" (feedforward only) or "ff+fb" (feedforward + pose-error feedback).
    dt: control period, s (10 Hz: 0.1). kp_xy, kp_yaw: feedback gains, 1/s.
    max_speed_xy (m/s), max_yaw_rate (rad/s): caps on the command.
    max_accel_xy (m/s^2), max_yaw_accel (rad/s^2): caps on the change between commands.
    lookahead_steps: how many steps ahead of the current one the active target of a chunk is.
    deadband_xy_m, deadband_yaw_rad: feedback ignores this much error (shrinks it, no jump).
    ki_xy (1/s^2), ki_yaw (1/s^2): integral gains of the feedback ("ff+fb" only; 0 disables).
    integral_zone_m, integral_zone_rad: the integral accumulates only while |error| is below.
    max_integral_xy (m/s), max_integral_yaw (rad/s): caps on the integral's contribution.
    """

    mode: str = "ff+fb"
    dt: float = 0.1
    kp_xy: float = 2.0
    kp_yaw: float = 2.0
    max_speed_xy: float = 0.5
    max_yaw_rate: float = 1.0
    max_accel_xy: float = 1.0
    max_yaw_accel: float = 2.0
    lookahead_steps: int = 0
    deadband_xy_m: float = 0.0
    deadband_yaw_rad: float = 0.0
    ki_xy: float = 0.5
    ki_yaw: float = 0.5
    integral_zone_m: float = 0.05
    integral_zone_rad: float = float(np.radians(5.0))
    max_integral_xy: float = 0.05
    max_integral_yaw: float = 0.05

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(
                f"mode must be 'ff' (feedforward only) or 'ff+fb' (with pose-error feedback), "
                f"got {self.mode!r}"
            )
        _positive("dt", self.dt, "seconds per control step, 0.1 at 10 Hz")
        _non_negative("kp_xy", self.kp_xy, "1/s")
        _non_negative("kp_yaw", self.kp_yaw, "1/s")
        # With one step of actuation latency the loop x' = x + dt kp e(k-1) oscillates or
        # diverges once kp dt reaches 1; a gain that high is never what was meant.
        for name, gain in (("kp_xy", self.kp_xy), ("kp_yaw", self.kp_yaw)):
            if gain * self.dt >= 1.0:
                raise ValueError(
                    f"{name} * dt = {gain * self.dt:.3g} must be < 1 for a stable loop; "
                    f"lower {name} below {1.0 / self.dt:.3g} 1/s or shorten dt"
                )
        _positive("max_speed_xy", self.max_speed_xy, "m/s")
        _positive("max_yaw_rate", self.max_yaw_rate, "rad/s")
        _positive("max_accel_xy", self.max_accel_xy, "m/s^2")
        _positive("max_yaw_accel", self.max_yaw_accel, "rad/s^2")
        if isinstance(self.lookahead_steps, bool) or not isinstance(self.lookahead_steps, int):
            raise ValueError(
                f"lookahead_steps must be an int >= 0 (steps), got {self.lookahead_steps!r}"
            )
        if self.lookahead_steps < 0:
            raise ValueError(
                f"lookahead_steps must be >= 0 (0 tracks the current step's target), "
                f"got {self.lookahead_steps}"
            )
        _non_negative("deadband_xy_m", self.deadband_xy_m, "m; 0 disables it")
        _non_negative("deadband_yaw_rad", self.deadband_yaw_rad, "rad; 0 disables it")
        _non_negative("ki_xy", self.ki_xy, "1/s^2; 0 disables the integral")
        _non_negative("ki_yaw", self.ki_yaw, "1/s^2; 0 disables the integral")
        _non_negative("integral_zone_m", self.integral_zone_m, "m")
        _non_negative("integral_zone_rad", self.integral_zone_rad, "rad")
        _non_negative("max_integral_xy", self.max_integral_xy, "m/s")
        _non_negative("max_integral_yaw", self.max_integral_yaw, "rad/s")


def _pose(value, name: str) -> np.ndarray:
    pose = np.asarray(value, dtype=np.float64)
    if pose.shape != (3,):
        raise ValueError(f"{name} must be a pose (x, y, yaw) of shape (3,), got {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ValueError(
            f"{name} = {pose} contains NaN or inf; stop the base instead of commanding from it"
        )
    return pose


def feedforward_velocity(target, next_target, yaw: float, dt: float) -> np.ndarray:
    """Body-frame (vx, vy, wz) (3,) that moves from target to next_target (3,) in dt s.

    The world-frame change (yaw difference wrapped, so it goes the short way across +-pi)
    over dt, rotated into the body frame of a base heading `yaw` (rad).
    """
    v_world = se2_difference(_pose(next_target, "next_target"), _pose(target, "target")) / dt
    return world_to_body_velocity(v_world, yaw)


def feedback_velocity(
    target,
    pose,
    kp_xy: float,
    kp_yaw: float,
    deadband_xy_m: float = 0.0,
    deadband_yaw_rad: float = 0.0,
) -> np.ndarray:
    """Body-frame (vx, vy, wz) (3,) = gains x (target - pose), both poses (3,) in the map frame.

    The position error is rotated into the body frame of `pose`, the yaw error wrapped. Errors
    are shrunk by the deadbands (|e| -> max(|e| - deadband, 0)), so the command has no jump.
    """
    target, pose = _pose(target, "target"), _pose(pose, "pose")
    error = se2_difference(target, pose)
    dist = float(np.hypot(error[0], error[1]))
    xy = error[:2] * (max(dist - deadband_xy_m, 0.0) / dist if dist > 0.0 else 0.0)
    yaw_err = float(np.sign(error[2]) * max(abs(error[2]) - deadband_yaw_rad, 0.0))
    world = np.array([kp_xy * xy[0], kp_xy * xy[1], kp_yaw * yaw_err])
    return world_to_body_velocity(world, pose[2])


def limit_velocity(desired, previous, config: BaseControllerConfig) -> np.ndarray:
    """Apply the speed, yaw-rate and acceleration caps to a body-frame command (3,).

    Speed first (xy scaled as a vector, keeping its direction), then the step from `previous`
    (xy step scaled as a vector to max_accel_xy * dt, yaw step clipped to max_yaw_accel * dt).
    The result lies between previous and the capped command, so it respects both limits when
    previous did.
    """
    v = np.array(desired, dtype=np.float64)
    prev = np.asarray(previous, dtype=np.float64)
    v[:2] = _cap_norm(v[:2], config.max_speed_xy)
    v[2] = np.clip(v[2], -config.max_yaw_rate, config.max_yaw_rate)
    step = v - prev
    step[:2] = _cap_norm(step[:2], config.max_accel_xy * config.dt)
    step[2] = np.clip(step[2], -config.max_yaw_accel * config.dt, config.max_yaw_accel * config.dt)
    out = prev + step
    # Only binds when `previous` itself broke the speed caps (an initial velocity from outside).
    out[:2] = _cap_norm(out[:2], config.max_speed_xy)
    out[2] = np.clip(out[2], -config.max_yaw_rate, config.max_yaw_rate)
    return out


def _cap_norm(vec: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(vec))
    return vec * (limit / norm) if norm > limit else vec


def select_targets(chunk, step: int, lookahead_steps: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(target, next_target), each (3,), from a chunk of map-frame targets (H, 3).

    `step` counts control steps since the chunk was predicted (0 = the first). The active
    target is chunk[step + lookahead_steps], the next one the entry after it; both hold at the
    last entry, so past the end of a chunk the feedforward is zero and feedback holds the pose.
    """
    chunk = np.asarray(chunk, dtype=np.float64)
    if chunk.ndim != 2 or chunk.shape[1] != 3 or chunk.shape[0] == 0:
        raise ValueError(f"chunk must have shape (H, 3) with H >= 1, got {chunk.shape}")
    if step < 0 or lookahead_steps < 0:
        raise ValueError(f"step and lookahead_steps must be >= 0, got {step}, {lookahead_steps}")
    last = chunk.shape[0] - 1
    i = min(step + lookahead_steps, last)
    return chunk[i].copy(), chunk[min(i + 1, last)].copy()


class CommandTerms(NamedTuple):
    """The parts of the last command, body frame (vx, vy, wz) each (3,), for logging."""

    feedforward: np.ndarray
    feedback: np.ndarray  # zeros in "ff" mode
    desired: np.ndarray  # feedforward + feedback before the limits
    command: np.ndarray


class BaseController:
    """Stateful controller: remembers the previous command for the acceleration limits.

    Call reset() at the start of each episode, then command(...) once per control step.
    """

    def __init__(self, config: BaseControllerConfig | None = None) -> None:
        self.config = config if config is not None else BaseControllerConfig()
        self._previous = np.zeros(3)
        self._integral = np.zeros(3)  # world-frame sum of error * dt (m s, m s, rad s)
        self.last_terms: CommandTerms | None = None

    def reset(self, initial_velocity=None) -> None:
        """Forget the previous command; the next one starts from initial_velocity (3,) or rest."""
        if initial_velocity is None:
            self._previous = np.zeros(3)
        else:
            v = np.asarray(initial_velocity, dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(
                    f"initial_velocity must be a finite body-frame (vx, vy, wz) of shape (3,), "
                    f"got {initial_velocity!r}"
                )
            self._previous = v.copy()
        self._integral = np.zeros(3)
        self.last_terms = None

    @property
    def previous_command(self) -> np.ndarray:
        """The last command returned (or the reset velocity), body frame (3,)."""
        return self._previous.copy()

    def command(self, target, next_target, pose) -> np.ndarray:
        """Body-frame (vx m/s, vy m/s, wz rad/s) (3,) for this control step.

        target: the active map-frame target (x, y, yaw) (3,) for this step; next_target: the
        following one (3,), or None for a held target; pose: the current estimated map-frame
        base pose (3,). Raises ValueError on NaN input.
        """
        cfg = self.config
        pose = _pose(pose, "pose")
        target = _pose(target, "target")
        next_target = target if next_target is None else _pose(next_target, "next_target")
        ff = feedforward_velocity(target, next_target, pose[2], cfg.dt)
        if cfg.mode == "ff+fb":
            fb = feedback_velocity(
                target, pose, cfg.kp_xy, cfg.kp_yaw, cfg.deadband_xy_m, cfg.deadband_yaw_rad
            ) + self._integral_term(target, pose)
        else:
            fb = np.zeros(3)
        desired = ff + fb
        cmd = limit_velocity(desired, self._previous, cfg)
        self._previous = cmd
        self.last_terms = CommandTerms(ff, fb, desired, cmd.copy())
        return cmd.copy()

    def _integral_term(self, target: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Body-frame integral feedback (3,); updates the accumulated error."""
        cfg = self.config
        if cfg.ki_xy == 0.0 and cfg.ki_yaw == 0.0:
            return np.zeros(3)
        err = se2_difference(target, pose)
        if float(np.hypot(err[0], err[1])) < cfg.integral_zone_m:
            self._integral[:2] += err[:2] * cfg.dt
        if abs(float(err[2])) < cfg.integral_zone_rad:
            self._integral[2] += err[2] * cfg.dt
        # anti-windup: keep the accumulated error where its contribution stays within the caps
        if cfg.ki_xy > 0:
            self._integral[:2] = _cap_norm(self._integral[:2], cfg.max_integral_xy / cfg.ki_xy)
        if cfg.ki_yaw > 0:
            lim = cfg.max_integral_yaw / cfg.ki_yaw
            self._integral[2] = float(np.clip(self._integral[2], -lim, lim))
        world = np.array([cfg.ki_xy * self._integral[0], cfg.ki_xy * self._integral[1], cfg.ki_yaw * self._integral[2]])
        return world_to_body_velocity(world, pose[2])

    def command_from_chunk(self, chunk, step: int, pose) -> np.ndarray:
        """command() with target and next target picked from a chunk (H, 3) by select_targets."""
        target, next_target = select_targets(chunk, step, self.config.lookahead_steps)
        return self.command(target, next_target, pose)

