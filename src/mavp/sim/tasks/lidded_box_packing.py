"""Lidded Box Packing (paper Table I, C): approach and open the box, place an object inside,
and close the lid.

Layout: the object (a can) stands on a table ahead-left of the start area; the lidded box
sits on a low bench about 1.6 m away, facing +y, reached with a 90 degree turn to the right.
The right hand picks the can; at the bench the left hand swings the lid open about its back
hinge (past vertical, where it rests against its stop), the right hand drops the can in, and
the left hand swings the lid shut.
The lid is a real hinge; while held, its angle follows the hand (``HingeFollower``) instead of
a grasp weld. Placement tolerance: grasp radius 2.5 cm at the can and the lid handle; the box
leaves about +-4.5 cm (depth) and +-9 cm (width) around the drop point.
"""

from __future__ import annotations

import math

import numpy as np

from mavp.sim.tasks.base import Step, Task
from mavp.sim.tasks.common import (
    HingeFollower,
    base_pose_for,
    held_and_lifted,
    in_body_box,
    park_jitter,
    place,
    slow_grasp,
    turn_lid,
)

TABLE = (1.15, 0.55)
TABLE_H = 0.72
BENCH = (0.65, -1.55)
BENCH_SIZE = (0.8, 0.5)
BENCH_H = 0.62
BOX_INNER = (0.07, 0.12)  # half depth (towards the robot), half width
BOX_H = 0.10
BOX_WALL = 0.01
# the centre of the box floor, 1 cm behind the bench front edge
BOX_CENTER = (BENCH[0], BENCH[1] + BENCH_SIZE[1] / 2 - BOX_INNER[0] - BOX_WALL - 0.01,
              BENCH_H + BOX_WALL)
BOX_YAW = math.pi / 2  # the box's front (and the lid handle) faces +y
CAN_R, CAN_HALF = 0.024, 0.035
OPEN_LIMIT_DEG = 95.0


class LiddedBoxPacking(Task):
    name = "lidded_box_packing"
    description = "Approach and open the box, place an object inside, and close the lid."
    steps = (
        Step("pick_object", "can held and lifted >= 3 cm off the table", 0.025, 3.0),
        Step("open_lid", "lid swung >= 80 deg open by its handle", 0.025, 3.0),
        Step("place_object", "can released inside the box", 0.045, 4.0),
        Step("close_lid", "lid shut (<= 3 deg) over the can, released", 0.025, 3.0),
    )
    nominal_start = (-0.45, -0.20, 0.0)
    max_duration_s = 50.0
    # 1: the can is picked like disassemble_and_deliver's peg (common.slow_grasp: hover 7 cm
    #    over it, descend over 0.9 s, rest 0.3 s, close over 0.5 s; before: 9 cm, 0.6 s, no
    #    rest, 0.4 s)
    # 2: the lid's handle is grasped the same way (common.turn_lid)
    # (measured: docs/results/results.md, "Velocity keeps its start heading; ... LBP's grasps")
    # 3: the base arrives at the table driving straight ahead for its last 15 cm, its heading
    #    set (it came in diagonally; the policies stopped past the park along that motion with
    #    their heading 1-1.6 deg off; results.md, "LBP revision 3")
    revision = 3
    table_approach_m = 0.15

    can_nominal = (0.92, 0.46)

    def build_scene(self, b) -> None:
        b.table("table", TABLE, (0.6, 0.8), TABLE_H)
        b.table("bench", BENCH, BENCH_SIZE, BENCH_H)
        self.lid = b.lidded_box("box", BOX_CENTER, BOX_INNER, BOX_H, BOX_WALL, yaw=BOX_YAW,
                                open_limit_deg=OPEN_LIMIT_DEG)
        self.hinge = HingeFollower(self.lid)
        can_mat = b.material("can_mat", (200, 40, 40), 0.6, shapes=10)
        cx, cy = self.can_nominal
        b.free_object("can", (cx, cy, TABLE_H + CAN_HALF),
                      [dict(type="cylinder", size=(CAN_R, CAN_HALF), material=can_mat)],
                      grasp_offset=(0.0, 0.0, CAN_HALF - 0.012), mass=0.08)
        b.clutter([
            ("shelf_1", (3.0, 3.2), (0.7, 0.2, 0.9), 0.0),
            ("crate_1", (-1.5, 1.6), (0.3, 0.3, 0.3), 0.3),
            ("cabinet_1", (-1.7, -1.2), (0.25, 0.5, 0.6), 0.0),
            ("shelf_2", (1.8, -2.25), (0.7, 0.2, 1.0), 0.0),
            ("crate_2", (3.9, -0.6), (0.3, 0.4, 0.45), 0.2),
            ("crate_3", (2.3, 0.3), (0.2, 0.2, 0.25), 0.5),
            ("cabinet_2", (4.1, 1.4), (0.3, 0.5, 0.7), 0.0),
            ("crate_4", (-0.6, -2.1), (0.35, 0.25, 0.35), -0.3),
        ])

    def reset(self, env, rng) -> dict:
        off = rng.uniform(-0.01, 0.01, 2)
        cx, cy = self.can_nominal
        env.set_free_body("can", (cx + off[0], cy + off[1], TABLE_H + CAN_HALF))
        return {"can_offset": off.tolist()}

    def before_physics(self, env, h: float) -> None:
        self.hinge.before_physics(env)

    def on_grasp(self, env, side, obj) -> None:
        self.hinge.on_grasp(env, side, obj)

    # ---------------------------------------------------------------- success
    def _can_inside(self, env) -> bool:
        lid = self.lid
        inside = in_body_box(env, env.body_pos("can"), lid.box, lid.inner_center, lid.inner_half)
        return inside and "can" not in env.held.values()

    def step_done(self, env, k: int) -> bool:
        angle = env.joint_qpos(self.lid.joint)
        if k == 0:
            return held_and_lifted(env, "can", TABLE_H + CAN_HALF, 0.03)
        if k == 1:
            return angle >= math.radians(80)
        if k == 2:
            return self._can_inside(env)
        if k == 3:
            shut = angle <= math.radians(3.0) and self.lid.name not in env.held.values()
            return shut and self._can_inside(env)
        raise IndexError(k)

    # ---------------------------------------------------------------- demonstration
    def table_pose(self) -> np.ndarray:
        return base_pose_for(self.can_nominal, 0.0, 0.50, left=-0.14)

    def bench_pose(self) -> np.ndarray:
        # facing the box (-y): its centre 0.44 m ahead and 8 cm to the left
        return base_pose_for(BOX_CENTER[:2], -math.pi / 2, 0.44, left=0.08)

    def demonstration(self, env, op):
        yield from op.random_pause(0.2, 0.8)
        yield from op.drive_to(self.table_pose() + park_jitter(op), via_offset_sigma=0.08,
                               approach_m=self.table_approach_m)
        yield from op.random_pause(0.1, 0.5)
        yaw = op.hand_yaw()
        can = env.grasp_point("can")
        yield from slow_grasp(op, "right", can, yaw)
        yield from op.move_hand("right", can + [0, 0, 0.12], yaw, 0.9)
        yield from op.random_pause(0.0, 0.4)
        yield from op.drive_to(self.bench_pose() + park_jitter(op), via_offset_sigma=0.10)
        yield from op.random_pause(0.1, 0.5)
        yaw = op.hand_yaw()
        yield from turn_lid(op, env, "left", self.lid, self.lid.open_limit + 0.05, yaw, 1.8)
        yield from op.arms_home(0.8, sides=("left",))
        drop = env.body_pos("box") + [0.0, 0.0, 2 * CAN_HALF - 0.012 + 0.04]
        yield from place(op, "right", drop, yaw, above=0.05)
        yield from op.arms_home(0.8, sides=("right",))
        yield from turn_lid(op, env, "left", self.lid, -0.05, yaw, 1.8)
        yield from op.arms_home(1.0)
