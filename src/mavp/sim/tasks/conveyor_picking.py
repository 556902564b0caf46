"""Conveyor Picking (paper Table I, D): track and grasp an object on a moving conveyor.

Layout: a 2.4 m belt conveyor runs along +x near the north side of the room; the robot drives
from the open floor to face it (+y), with the belt centre 0.52 m ahead. A parcel rides the belt
from the robot's left to its right at ``conveyor.speed_m_s`` (0.05 m/s), among decorative
items; the belt's slats move with it. These are the scene's moving content, in the dynamic
geom group, that mapping has to mask. The right hand waits over the belt, follows the parcel
as it comes, descends onto it while following, grasps and lifts it; the robot then turns to a
bin on a table about 1.3 m away and drops the parcel in.
Conveyor mechanics are kinematic: slats, items and the parcel (while on the belt and not held)
are posed from the belt speed every physics step; the parcel stops at a bumper at the far end.
Placement tolerance: grasp radius 2.5 cm on the moving parcel; the bin leaves +-3 cm around it.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from mavp.sim.tasks.base import Step, Task
from mavp.sim.tasks.common import (
    SLOW_CLOSE_S,
    SLOW_SETTLE_S,
    base_pose_for,
    in_body_box,
    move_hand_along,
    park_jitter,
    place,
    robot_point,
)

BELT_CENTER = (0.90, 1.90)
BELT_LEN, BELT_W, BELT_H = 2.4, 0.34, 0.72
BIN_TABLE = (2.35, 0.45)
TABLE_H = 0.72
BIN_CENTER = (BIN_TABLE[0] - 0.12, BIN_TABLE[1], TABLE_H + 0.01)
BIN_INNER = (0.06, 0.06)  # 3 cm clearance around the parcel
BIN_H = 0.08
PARCEL_HALF = (0.03, 0.03, 0.025)
PARCEL_START_X = -0.70  # belt frame, the nominal start of the parcel (phase varies +-0.1 m)
ITEM_SPACING = 0.62  # m along the belt between the parcel and the decorative items


class ConveyorPicking(Task):
    name = "conveyor_picking"
    description = "Track and grasp an object on a moving conveyor, then drop it in the bin."
    steps = (
        Step("grasp_object", "parcel held and lifted >= 5 cm off the moving belt", 0.025, 3.0),
        Step("deliver", "parcel let go into the bin, resting on its floor", 0.03, 3.0),
    )
    nominal_start = (0.30, -0.60, 0.0)
    max_duration_s = 50.0
    # 1: the hand rides on the parcel's grasp point for 0.3 s before it closes, and closes over
    #    0.5 s (common.slow_grasp's rest and close; before: closed as soon as it was down, over
    #    0.4 s), as the other tasks' grasps became (results.md, "Slow grasps on the other tasks")
    revision = 1

    def __init__(self):
        self.speed = 0.05
        self._slat_phase = 0.0
        self._sub = (-1.0, 0)  # (control time, physics substep) for the slat clock

    def build_scene(self, b) -> None:
        self.belt = b.conveyor("conveyor", BELT_CENTER, 0.0, BELT_LEN, BELT_W, BELT_H)
        b.table("bin_table", BIN_TABLE, (0.6, 0.8), TABLE_H)
        b.open_box("bin", BIN_CENTER, BIN_INNER, BIN_H, rgb=(70, 140, 90))
        pmat = b.material("parcel_mat", (190, 150, 90), 0.7, shapes=12)
        b.free_object("parcel", self._belt_point(PARCEL_START_X, 0.0, PARCEL_HALF[2]),
                      [dict(type="box", size=PARCEL_HALF, material=pmat)],
                      grasp_offset=(0.0, 0.0, PARCEL_HALF[2] - 0.008), mass=0.1)
        self.items = []
        for k, (size, rgb) in enumerate((((0.035, 0.05, 0.03), (60, 120, 200)),
                                         ((0.03, 0.03, 0.045), (200, 80, 60)),
                                         ((0.045, 0.035, 0.02), (230, 200, 60)))):
            b.mocap_box(f"belt_item{k}", self._belt_point(0.0, 0.0, size[2]), size, rgb)
            self.items.append((f"belt_item{k}", size[2]))
        b.clutter([
            ("shelf_1", (3.3, -2.2), (0.7, 0.2, 0.9), 0.0),
            ("crate_1", (-1.4, -1.6), (0.3, 0.3, 0.3), 0.3),
            ("cabinet_1", (-1.7, 0.8), (0.25, 0.5, 0.6), 0.0),
            ("shelf_2", (2.9, 3.25), (0.6, 0.2, 1.0), 0.0),
            ("crate_2", (4.0, 1.6), (0.3, 0.4, 0.45), 0.2),
            ("crate_3", (1.3, -1.3), (0.2, 0.2, 0.25), 0.5),
            ("cabinet_2", (4.1, -0.8), (0.3, 0.5, 0.7), 0.0),
            ("crate_4", (-1.2, 2.8), (0.35, 0.25, 0.35), -0.3),
        ])

    @staticmethod
    def _belt_point(x: float, y: float, z: float) -> tuple[float, float, float]:
        """A point above the belt: belt frame x, y; z above the belt surface."""
        return (BELT_CENTER[0] + x, BELT_CENTER[1] + y, BELT_H + z)

    def reset(self, env, rng) -> dict:
        self.speed = float(env.params["conveyor"]["speed_m_s"])
        phase = float(rng.uniform(-0.1, 0.1))
        dy = float(rng.uniform(-0.01, 0.01))
        self._slat_phase = float(rng.uniform(0.0, self.belt.pitch))
        # every mocap body on the belt: its id, its pose at belt x = 0, its belt x at t = 0
        names = (*self.belt.slats, *(n for n, _ in self.items))
        self._mocap_ids = np.array([env.model.body_mocapid[env.body_ids[n]] for n in names])
        heights = [-0.004] * len(self.belt.slats) + [hz for _, hz in self.items]
        self._mocap_base = np.array([self._belt_point(0.0, 0.0, hz) for hz in heights])
        slat_x = (np.arange(len(self.belt.slats)) + 0.5) * self.belt.pitch + self._slat_phase
        item_x = [PARCEL_START_X + phase + ITEM_SPACING * (k + 1) * (-1) ** k
                  for k in range(len(self.items))]
        self._x0 = np.concatenate([slat_x - BELT_LEN / 2, item_x])
        self._sub = (-1.0, 0)
        jid = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, "parcel_free")
        self._parcel_adr = (env.model.jnt_qposadr[jid], env.model.jnt_dofadr[jid])
        env.set_free_body("parcel", self._belt_point(PARCEL_START_X + phase, dy, PARCEL_HALF[2]))
        self._move_belt(env, 0.0)
        return {"conveyor_phase_m": phase, "parcel_offset_y": dy, "slat_phase_m": self._slat_phase}

    # ---------------------------------------------------------------- the moving belt
    def _on_belt(self, env, p) -> bool:
        dx, dy = p[0] - BELT_CENTER[0], p[1] - BELT_CENTER[1]
        over = abs(dx) <= BELT_LEN / 2 and abs(dy) <= BELT_W / 2
        return over and p[2] < BELT_H + PARCEL_HALF[2] + 0.01 and "parcel" not in env.held.values()

    def _move_belt(self, env, t: float) -> None:
        L, travel = BELT_LEN, self.speed * t
        x = (self._x0 + travel + L / 2) % L - L / 2
        env.data.mocap_pos[self._mocap_ids] = self._mocap_base + np.outer(x, [1.0, 0.0, 0.0])

    def before_physics(self, env, h: float) -> None:
        # the slat clock: control time plus the substeps taken since (restores with a snapshot)
        t0, k = self._sub
        k = k + 1 if t0 == env.time else 0
        self._sub = (env.time, k)
        self._move_belt(env, env.time + k * h)
        # the parcel rides the belt: upright at belt height, moving at belt speed (read from
        # qpos, which set_free_body changes; xpos lags a physics step)
        qa, da = self._parcel_adr
        q = env.data.qpos
        if self._on_belt(env, q[qa:qa + 3]):
            end = BELT_CENTER[0] + BELT_LEN / 2 - 0.06  # the bumper
            q[qa] = min(q[qa], end)
            q[qa + 2] = BELT_H + PARCEL_HALF[2]
            q[qa + 3:qa + 7] = (1.0, 0.0, 0.0, 0.0)
            env.data.qvel[da:da + 6] = (self.speed if q[qa] < end else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    # ---------------------------------------------------------------- success
    def step_done(self, env, k: int) -> bool:
        if k == 0:
            lifted = env.body_pos("parcel")[2] > BELT_H + PARCEL_HALF[2] + 0.05
            return lifted and "parcel" in env.held.values()
        if k == 1:
            # resting on the bin's floor (not caught on its rim)
            on_floor = (0.0, 0.0, PARCEL_HALF[2]), (*BIN_INNER, 0.01)
            inside = in_body_box(env, env.body_pos("parcel"), "bin", *on_floor)
            return inside and "parcel" not in env.held.values()
        raise IndexError(k)

    # ---------------------------------------------------------------- demonstration
    def belt_pose(self) -> np.ndarray:
        return base_pose_for((BELT_CENTER[0], BELT_CENTER[1]), math.pi / 2, 0.52)

    def bin_pose(self) -> np.ndarray:
        return base_pose_for(BIN_CENTER[:2], 0.0, 0.48, left=0.08)

    def _follow(self, op, env, lead_s: float, dz, blend_from=None, nominal_s: float = 0.8):
        """Track the parcel's grasp point (``lead_s`` ahead) plus ``dz(s)``, optionally blending
        in from a fixed start point."""
        v = np.array([self.speed, 0.0, 0.0])

        def path(s: float) -> np.ndarray:
            target = env.grasp_point("parcel") + v * lead_s + [0.0, 0.0, dz(s)]
            return target if blend_from is None else (1 - s) * blend_from + s * target

        yield from move_hand_along(op, "right", path, op.hand_yaw(), nominal_s)

    def demonstration(self, env, op):
        yield from op.random_pause(0.2, 0.8)
        yield from op.drive_to(self.belt_pose() + park_jitter(op), via_offset_sigma=0.08)
        yield from op.random_pause(0.1, 0.4)
        pose, yaw = env.base_pose(), op.hand_yaw()
        grasp_z = BELT_H + 2 * PARCEL_HALF[2] - 0.008
        wait = robot_point(pose, 0.52, 0.10, grasp_z + 0.10)
        yield from op.move_hand("right", wait, yaw, 1.0)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        start_at = 0.10 + op.rng.uniform(0.02, 0.06)  # m left of the base centre
        for _ in range(int(30 / op.dt)):  # wait for the parcel to come within reach
            p = env.grasp_point("parcel")
            if -(p[0] - pose[0]) * s + (p[1] - pose[1]) * c < start_at:
                break
            yield op.command()
        lead = 0.15
        yield from self._follow(op, env, lead, lambda s: 0.10, blend_from=env.pinch_pos("right"))
        yield from self._follow(op, env, lead, lambda s: 0.10 * (1 - s), nominal_s=0.9)
        # as common.slow_grasp: ride on the grasp point for a moment, then close (still riding)
        yield from self._follow(op, env, lead, lambda s: 0.0, nominal_s=SLOW_SETTLE_S)
        op.grip[1] = 1.0
        yield from self._follow(op, env, lead, lambda s: 0.0, nominal_s=SLOW_CLOSE_S)
        start = env.pinch_pos("right")
        yield from op.move_hand("right", start + [0.02, 0.0, 0.14], yaw, 0.8)
        yield from op.random_pause(0.0, 0.4)
        yield from op.drive_to(self.bin_pose() + park_jitter(op), via_offset_sigma=0.08)
        yield from op.random_pause(0.1, 0.4)
        # let go with the parcel just above the rim
        grasp_h = 2 * PARCEL_HALF[2] - 0.008
        drop = np.array([BIN_CENTER[0], BIN_CENTER[1], BIN_CENTER[2] + BIN_H + 0.01 + grasp_h])
        yield from place(op, "right", drop, op.hand_yaw(), above=0.06)
        yield from op.arms_home(1.0)
