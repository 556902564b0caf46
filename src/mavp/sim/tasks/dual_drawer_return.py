"""Dual-Drawer Return (paper Table I, F): return the two objects outside the drawers to their
corresponding drawers.

Layout: a red and a blue object lie on a table ahead of the start area; two drawer cabinets,
one with a red and one with a blue drawer front, stand at two other places in the room with
their drawers pulled out 20 cm. The hands pick both objects at the table; at the red cabinet
(a 90 degree turn to the left) the left hand drops the red object in and pushes the drawer
shut; at the blue cabinet (about 1 m on, a turn back to the right) the right hand does the same
with the blue one. An object in the other colour's drawer does not count.
Placement tolerance: grasp radius 2.5 cm at the objects and the knobs; each open drawer leaves
about +-6 cm around the drop point.
"""

from __future__ import annotations

import math

import numpy as np

from mavp.sim.tasks.base import Step, Task
from mavp.sim.tasks.common import (
    PICK_PARK_SIGMA,
    base_pose_for,
    drawer_front_pose,
    held_and_lifted,
    in_body_box,
    park_jitter,
    pick_pair,
    place,
    robot_point,
    set_joint,
    slide_drawer,
)

TABLE = (1.25, -0.9)
TABLE_H = 0.72
CABINETS = {"red": ((0.20, 1.10), -math.pi / 2), "blue": ((2.00, 0.50), math.pi)}  # centre, yaw
CABINET_SIZE = (0.40, 0.64, 0.70)
HAND = {"red": "left", "blue": "right"}
KNOB_LEFT = {"left": 0.05, "right": -0.05}  # m, the knob beside the base centre, on the hand's side
START_OPEN = 0.20  # m, how far both drawers are pulled out at the start
OBJ_HALF = 0.022
CLOSE_SETTLE_S = 0.6  # s a hand holds the knob of a pushed-shut drawer before letting go


class DualDrawerReturn(Task):
    name = "dual_drawer_return"
    description = "Return the two objects outside the drawers to their corresponding drawers."
    steps = (
        Step("pick_objects", "both objects held and lifted >= 3 cm off the table", 0.025, 3.0),
        Step("return_red", "red object in the red drawer, closed to within 1 cm", 0.025, 3.0),
        Step("return_blue", "blue object in the blue drawer, closed to within 1 cm", 0.025, 3.0),
    )
    nominal_start = (-0.10, -0.55, 0.0)
    max_duration_s = 55.0
    # 1: both objects' pick and the drawer knobs' grasps are slow
    #    (common.slow_grasp: hover 7 cm over the point, descend over 0.9 s, rest 0.3 s, close
    #    over 0.5 s), as lidded_box_packing's became; before: hover 5-9 cm, descend over
    #    0.5-0.6 s, no rest, close over 0.4 s (results.md, "Slow grasps on the other tasks")
    # 2: the park before the picks spreads by common.PICK_PARK_SIGMA (was 0.4 cm, as at the
    #    cabinets), and a hand holds the knob of the drawer it pushed shut CLOSE_SETTLE_S before
    #    letting go (was at once), as drawer_packing's revisions 2 and 4 (results.md, "Where the
    #    base creeps")
    revision = 2

    object_nominal = {"red": (1.02, -0.76), "blue": (1.02, -1.04)}

    def build_scene(self, b) -> None:
        b.table("table", TABLE, (0.6, 0.8), TABLE_H)
        fronts = {"red": (200, 50, 45), "blue": (45, 80, 200)}
        self.drawers = {
            colour: b.drawer_cabinet(f"cab_{colour}", xy, yaw, CABINET_SIZE, travel=0.22,
                                     rgb=(125 + 10 * k, 120, 105), front_rgb=fronts[colour])
            for k, (colour, (xy, yaw)) in enumerate(CABINETS.items())
        }
        red = b.material("red_obj_mat", (210, 40, 40), 0.4, shapes=6)
        blue = b.material("blue_obj_mat", (40, 70, 210), 0.4, shapes=6)
        b.free_object("red_block", (*self.object_nominal["red"], TABLE_H + OBJ_HALF),
                      [dict(type="box", size=(OBJ_HALF, OBJ_HALF, OBJ_HALF), material=red)],
                      grasp_offset=(0.0, 0.0, OBJ_HALF - 0.008), mass=0.05)
        b.free_object("blue_can", (*self.object_nominal["blue"], TABLE_H + OBJ_HALF),
                      [dict(type="cylinder", size=(OBJ_HALF, OBJ_HALF), material=blue)],
                      grasp_offset=(0.0, 0.0, OBJ_HALF - 0.008), mass=0.05)
        b.clutter([
            ("shelf_1", (3.0, -2.2), (0.7, 0.2, 0.9), 0.0),
            ("crate_1", (-1.5, -1.8), (0.3, 0.3, 0.3), 0.2),
            ("locker_1", (-1.7, 0.9), (0.25, 0.5, 0.8), 0.0),
            ("shelf_2", (1.0, 3.25), (0.8, 0.2, 1.0), 0.0),
            ("crate_2", (3.9, 1.6), (0.3, 0.4, 0.45), 0.3),
            ("crate_3", (2.6, -0.5), (0.2, 0.25, 0.25), 0.4),
            ("locker_2", (4.1, -0.9), (0.3, 0.5, 0.7), 0.0),
            ("crate_4", (-0.9, 2.7), (0.35, 0.25, 0.35), -0.3),
        ])

    @staticmethod
    def object_of(colour: str) -> str:
        return {"red": "red_block", "blue": "blue_can"}[colour]

    def reset(self, env, rng) -> dict:
        off = rng.uniform(-0.01, 0.01, 4)
        for k, colour in enumerate(("red", "blue")):
            x, y = self.object_nominal[colour]
            pos = (x + off[2 * k], y + off[2 * k + 1], TABLE_H + OBJ_HALF)
            env.set_free_body(self.object_of(colour), pos)
            set_joint(env, self.drawers[colour].joint, START_OPEN)
        return {"object_offsets": off.tolist()}

    # ---------------------------------------------------------------- success
    def inside(self, env, obj: str, colour: str) -> bool:
        d = self.drawers[colour]
        half = (d.inner_half[0], d.inner_half[1], d.inner_half[2] + 0.03)
        inside = in_body_box(env, env.body_pos(obj), d.name, d.inner_center, half)
        return inside and obj not in env.held.values()

    def returned(self, env, colour: str) -> bool:
        closed = env.joint_qpos(self.drawers[colour].joint) <= 0.01
        return closed and self.inside(env, self.object_of(colour), colour)

    def step_done(self, env, k: int) -> bool:
        if k == 0:
            z0 = TABLE_H + OBJ_HALF
            return all(held_and_lifted(env, self.object_of(c), z0, 0.03) for c in HAND)
        if k in (1, 2):
            return self.returned(env, ("red", "blue")[k - 1])
        raise IndexError(k)

    # ---------------------------------------------------------------- demonstration
    def table_pose(self) -> np.ndarray:
        mid = np.mean([self.object_nominal[c] for c in HAND], axis=0)
        return base_pose_for(mid, 0.0, 0.50)

    def cabinet_pose(self, colour: str) -> np.ndarray:
        xy, yaw = CABINETS[colour]
        return drawer_front_pose(xy, yaw, CABINET_SIZE[0], left=KNOB_LEFT[HAND[colour]])

    def demonstration(self, env, op):
        yield from op.random_pause(0.2, 0.8)
        yield from op.drive_to(self.table_pose() + park_jitter(op, PICK_PARK_SIGMA), via_offset_sigma=0.08)
        yield from op.random_pause(0.1, 0.5)
        yield from pick_pair(op, env, {HAND[c]: self.object_of(c) for c in HAND}, op.hand_yaw())
        for colour in ("red", "blue"):
            side, drawer = HAND[colour], self.drawers[colour]
            yield from op.random_pause(0.0, 0.4)
            yield from op.drive_to(self.cabinet_pose(colour) + park_jitter(op), via_offset_sigma=0.08)
            yield from op.random_pause(0.1, 0.4)
            yaw, pose = op.hand_yaw(), env.base_pose()
            floor = env.body_pos(drawer.name)[2] + 0.01
            drop = robot_point(pose, 0.37, KNOB_LEFT[side], floor + 2 * OBJ_HALF + 0.017)
            yield from place(op, side, drop, yaw)
            yield from slide_drawer(op, env, side, drawer, 0.0, yaw, f"cab_{colour}", settle_s=CLOSE_SETTLE_S)
            yield from op.arms_home(0.8, sides=(side,))
