"""Disassemble and Deliver (paper Table I, B): remove the peg, move to the box, place all
parts inside.

Layout: table A in front of the start area holds a block with a peg standing in it; an open box
sits on table B, about 1.2 m to the side, reached with a 90 degree turn. The right arm pulls
the peg, the left arm picks the block; both are carried to the box and dropped inside.
Placement tolerance: grasp radius 2.5 cm around the peg's head and around the block's free half
(a +-3 cm stretch along its long axis: a gripper holds a long block wherever it closes on it);
the box leaves about +-4 cm around each drop point.
"""

from __future__ import annotations

import math

import numpy as np

from mavp.sim.tasks.base import Step, Task, inside_box, work_pose
from mavp.sim.tasks.common import park_jitter

TABLE_A = (1.05, 0.0)
TABLE_B = (0.30, 1.78)
TABLE_H = 0.72
BLOCK_HALF = (0.04, 0.07, 0.03)
PEG_R, PEG_HALF = 0.012, 0.055
PEG_IN_BLOCK = (0.0, -0.035)  # peg axis in the block frame
PEG_SEAT_DEPTH = 0.04
BLOCK_GRIP_HALF = 0.03  # the block can be gripped anywhere within +-3 cm of its grasp point along its long axis
BOX_CENTER = (TABLE_B[0], TABLE_B[1] - 0.15, TABLE_H + 0.01)
BOX_INNER = (0.14, 0.10)
BOX_H = 0.08
STANDOFF = 0.48  # base centre to the work point (the box)
HOVER = 0.07  # m above a grasp point before the final descent
SETTLE_S = 0.3  # s the hand rests at a grasp point before the gripper closes


class DisassembleAndDeliver(Task):
    name = "disassemble_and_deliver"
    description = "Remove the peg, move to the box, and place all parts inside."
    steps = (
        Step("remove_peg", "peg pulled out of the block (>= 4 cm) and held", 0.025, 3.0),
        Step("move_to_box", "base parked at the box holding both parts", 0.10, 10.0),
        Step("place_parts", "peg and block resting inside the box", 0.04, 4.0),
    )
    nominal_start = (-0.30, -0.25, 0.0)
    max_duration_s = 45.0
    initially_active_welds = ("peg_fit",)

    block_nominal = (0.86, 0.02)

    def build_scene(self, b) -> None:
        b.table("table_a", TABLE_A, (0.6, 0.9), TABLE_H)
        b.table("table_b", TABLE_B, (0.9, 0.6), TABLE_H)
        b.open_box("box", BOX_CENTER, BOX_INNER, BOX_H, rgb=(60, 110, 170))
        block_mat = b.material("block_mat", (200, 60, 50), 0.5, shapes=10)
        peg_mat = b.material("peg_mat", (230, 200, 40), 0.4, shapes=6)
        bx, by = self.block_nominal
        b.free_object("block", (bx, by, TABLE_H + BLOCK_HALF[2]),
                      [dict(type="box", size=BLOCK_HALF, material=block_mat)],
                      grasp_offset=(0.0, 0.04, BLOCK_HALF[2] - 0.01), mass=0.3,
                      grasp_extent=(0.0, BLOCK_GRIP_HALF, 0.0))
        b.free_object("peg", (bx + PEG_IN_BLOCK[0], by + PEG_IN_BLOCK[1], self._peg_seated_z()),
                      [dict(type="cylinder", size=(PEG_R, PEG_HALF), material=peg_mat),
                       dict(type="sphere", size=(0.018,), pos=(0, 0, PEG_HALF), material=peg_mat)],
                      grasp_offset=(0.0, 0.0, PEG_HALF - 0.015), mass=0.05)
        b.exclude("peg", "block")
        b.weld("peg_fit", "block", "peg", active=True)
        b.clutter([
            ("shelf_1", (2.6, -1.8), (0.6, 0.2, 0.9), 0.0), ("crate_1", (-1.4, -1.6), (0.3, 0.3, 0.3), 0.3),
            ("cabinet_1", (-1.7, 1.2), (0.25, 0.5, 0.6), 0.0), ("shelf_2", (1.6, 3.25), (0.7, 0.2, 1.0), 0.0),
            ("crate_2", (3.9, 1.0), (0.3, 0.4, 0.45), 0.2), ("crate_3", (2.3, 0.9), (0.2, 0.2, 0.25), 0.5),
            ("cabinet_2", (4.1, -1.0), (0.3, 0.5, 0.7), 0.0), ("crate_4", (-0.8, 2.9), (0.35, 0.25, 0.35), -0.3),
        ])

    @staticmethod
    def _peg_seated_z() -> float:
        return TABLE_H + 2 * BLOCK_HALF[2] - PEG_SEAT_DEPTH + PEG_HALF

    def reset(self, env, rng) -> dict:
        off = rng.uniform(-0.01, 0.01, 2)
        bx, by = self.block_nominal[0] + off[0], self.block_nominal[1] + off[1]
        env.set_free_body("block", (bx, by, TABLE_H + BLOCK_HALF[2]))
        env.set_free_body("peg", (bx + PEG_IN_BLOCK[0], by + PEG_IN_BLOCK[1], self._peg_seated_z()))
        return {"block_offset": off.tolist()}

    def on_grasp(self, env, side, obj) -> None:
        if obj == "peg" and env.weld_active("peg_fit"):
            env.deactivate_weld("peg_fit")

    # ---------------------------------------------------------------- success
    def step_done(self, env, k: int) -> bool:
        if k == 0:
            held = "peg" in env.held.values()
            lift = env.body_pos("peg")[2] - env.body_pos("block")[2]
            seated = self._peg_seated_z() - (TABLE_H + BLOCK_HALF[2])
            return held and lift > seated + 0.04
        if k == 1:
            pose = env.base_pose()
            park = self.box_pose()
            d = float(np.hypot(*(pose[:2] - park[:2])))
            dyaw = abs(math.remainder(pose[2] - park[2], math.tau))
            return d < 0.10 and dyaw < math.radians(10) and set(env.held.values()) >= {"peg", "block"}
        if k == 2:
            ok = True
            for obj in ("peg", "block"):
                p = env.body_pos(obj)
                ok &= obj not in env.held.values()
                ok &= inside_box(p, BOX_CENTER, BOX_INNER, (BOX_CENTER[2], BOX_CENTER[2] + BOX_H + 0.06))
            return bool(ok)
        raise IndexError(k)

    # ---------------------------------------------------------------- demonstration
    @staticmethod
    def table_pose() -> np.ndarray:
        return work_pose((TABLE_A[0] - 0.25, 0.0), 0.0, 0.39)

    @staticmethod
    def box_pose() -> np.ndarray:
        return work_pose((BOX_CENTER[0], BOX_CENTER[1]), math.pi / 2, STANDOFF)

    def demonstration(self, env, op):
        yield from op.random_pause(0.2, 0.8)
        yield from op.drive_to(self.table_pose() + park_jitter(op), via_offset_sigma=0.08)
        yield from op.random_pause(0.1, 0.6)
        yaw = op.hand_yaw()
        # Each grasp: hover low above the grasp point, descend, settle for a fixed moment and
        # only then close. The settle makes "hand at the bottom and still" what precedes
        # closing, so a policy learns to close on that, not on elapsed time.
        peg = env.grasp_point("peg")
        yield from op.move_hand("right", peg + [0, 0, HOVER], yaw, 1.4)
        yield from op.move_hand("right", peg, yaw, 0.9)
        yield from op.pause(SETTLE_S)
        yield from op.gripper("right", 1.0, 0.5)
        yield from op.move_hand("right", peg + [0, 0, 0.13], yaw, 0.9)
        blk = env.grasp_point("block")
        yield from op.move_hand("left", blk + [0, 0, HOVER], yaw, 1.2)
        yield from op.move_hand("left", blk, yaw, 0.9)
        yield from op.pause(SETTLE_S)
        yield from op.gripper("left", 1.0, 0.5)
        yield from op.move_hands({"left": (blk + [0, 0, 0.12], yaw), "right": (env.pinch_pos("right"), yaw)}, 0.8)
        yield from op.random_pause(0.0, 0.5)
        park = self.box_pose() + park_jitter(op)
        yield from op.drive_to(park, via_offset_sigma=0.10)
        yield from op.random_pause(0.1, 0.6)
        yaw = op.hand_yaw()
        bx, by, bz = BOX_CENTER
        # facing +y, the robot's left is world -x
        drop_left = np.array([bx - 0.065, by, bz + 0.05 + 0.06])
        drop_right = np.array([bx + 0.065, by, bz + 0.05 + 0.10])
        above = np.array([0.0, 0.0, 0.06])
        yield from op.move_hands({"left": (drop_left + above, yaw), "right": (drop_right + above, yaw)}, 1.3)
        yield from op.move_hands({"left": (drop_left, yaw), "right": (drop_right, yaw)}, 0.7)
        yield from op.grippers(0.0, 0.5)
        lift = np.array([0.0, 0.0, 0.10])
        yield from op.move_hands({"left": (drop_left + lift, yaw), "right": (drop_right + lift, yaw)}, 0.7)
        yield from op.arms_home(1.0)
