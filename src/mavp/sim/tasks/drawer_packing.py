"""Drawer Packing (paper Table I, A): pick up the eraser, open the drawer, put the eraser and
two toys inside, and close the drawer.

Layout: the eraser lies on a table ahead of the start area; a drawer cabinet stands about
1.9 m away, its front facing -y, reached with a 90 degree turn; the two toys sit on the
cabinet's top either side of the drawer. The right hand picks the eraser; at the cabinet the
left hand pulls the drawer open by its knob, the right hand drops the eraser and the right
toy in, the left hand the left toy, and the left hand pushes the drawer shut.
Placement tolerance: grasp radius 2.5 cm at the eraser, the toys and the knob; the open
drawer leaves about +-6 cm around each drop point.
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
    pick,
    place,
    robot_point,
    slide_drawer,
)

TABLE = (1.05, -0.35)
TABLE_H = 0.72
CABINET = (0.25, 1.80)
CABINET_YAW = -math.pi / 2  # the drawer opens towards -y
CABINET_SIZE = (0.40, 0.76, 0.70)  # depth, width, height
ERASER_HALF = (0.03, 0.014, 0.011)
TOY_R = 0.024
OPEN_Q = 0.20  # m, how far the demonstrator opens the drawer
ITEMS = ("eraser", "toy_a", "toy_b")
TOY_A_SETTLE_S = 0.8  # s the left hand rests at toy_a before closing (common.SLOW_SETTLE_S elsewhere)
CLOSE_SETTLE_S = 0.6  # s the left hand holds the pushed-shut drawer's knob before letting go
CLOSE_PRESS_M = 0.015  # m the left hand pushes the knob past shut (the slide's stop holds the drawer)


class DrawerPacking(Task):
    name = "drawer_packing"
    description = ("Pick up the eraser, open the drawer, put the eraser and two toys inside, "
                   "and close the drawer.")
    steps = (
        Step("pick_eraser", "eraser held and lifted >= 3 cm off the table", 0.025, 3.0),
        Step("open_drawer", "drawer pulled >= 15 cm open by its knob", 0.025, 3.0),
        Step("pack_items", "eraser and both toys released inside the drawer", 0.04, 4.0),
        Step("close_drawer", "drawer within 1 cm of closed, the three items inside", 0.025, 3.0),
    )
    nominal_start = (-0.40, -0.30, 0.0)
    max_duration_s = 60.0
    # 1: the eraser's and both toys' picks and the drawer knob's grasps are slow
    #    (common.slow_grasp: hover 7 cm over the point, descend over 0.9 s, rest 0.3 s, close
    #    over 0.5 s), as lidded_box_packing's became; before: hover 5-9 cm, descend over
    #    0.5-0.6 s, no rest, close over 0.4 s (results.md, "Slow grasps on the other tasks")
    # 2: the park at the eraser's table spreads by common.PICK_PARK_SIGMA (was 0.4 cm, as at
    #    the cabinet): the policies parked 1-2 cm off and their hands did not make up for it
    #    (results.md, "Where the base creeps")
    # 3: the left hand rests TOY_A_SETTLE_S at toy_a before closing (was SLOW_SETTLE_S): the
    #    policies' left hand closed 2.5-2.7 cm above it (results.md, "Where the base creeps")
    # 4: the left hand holds the knob of the pushed-shut drawer CLOSE_SETTLE_S before it lets
    #    go (was at once): the policies let go 1.3-3.3 cm before the drawer was shut
    #    (results.md, "Where the base creeps")
    # 5: the left hand pushes the knob CLOSE_PRESS_M past shut, against the slide's stop (was to
    #    shut): DP's and FM's left hands let go 1.4-2.4 cm before shut (results.md, "DP and FM
    #    need twice ACT's steps")
    revision = 5

    eraser_nominal = (0.84, -0.42)
    toy_nominal = {"toy_a": -0.22, "toy_b": 0.32}  # cabinet-frame y of each toy (the top's front)

    def build_scene(self, b) -> None:
        b.table("table", TABLE, (0.6, 0.8), TABLE_H)
        self.drawer = b.drawer_cabinet("cabinet", CABINET, CABINET_YAW, CABINET_SIZE, travel=0.22,
                                       rgb=(120, 135, 115), front_rgb=(190, 80, 60))
        ex, ey = self.eraser_nominal
        eraser_mat = b.material("eraser_mat", (230, 120, 150), 0.4, shapes=6)
        b.free_object("eraser", (ex, ey, TABLE_H + ERASER_HALF[2]),
                      [dict(type="box", size=ERASER_HALF, material=eraser_mat)],
                      grasp_offset=(0.0, 0.0, ERASER_HALF[2] - 0.004), mass=0.03)
        toy_a_mat = b.material("toy_a_mat", (240, 200, 30), 0.5, shapes=8)
        toy_b_mat = b.material("toy_b_mat", (40, 160, 90), 0.5, shapes=8)
        for name, geoms in (
            ("toy_a", [dict(type="cylinder", size=(TOY_R, 0.02), material=toy_a_mat),
                       dict(type="sphere", size=(0.017,), pos=(0, 0, 0.03), material=toy_a_mat)]),
            ("toy_b", [dict(type="box", size=(0.022, 0.022, 0.02), material=toy_b_mat),
                       dict(type="box", size=(0.01, 0.01, 0.012), pos=(0, 0, 0.03),
                            material=toy_b_mat)]),
        ):
            b.free_object(name, self._toy_pos(name, 0.0), geoms, grasp_offset=(0.0, 0.0, 0.03),
                          mass=0.04)
        b.clutter([
            ("shelf_1", (2.9, -1.9), (0.6, 0.2, 0.9), 0.0),
            ("crate_1", (-1.5, -1.7), (0.3, 0.3, 0.3), 0.4),
            ("cabinet_x", (-1.6, 1.4), (0.25, 0.5, 0.6), 0.0),
            ("shelf_2", (1.5, 3.25), (0.7, 0.2, 1.0), 0.0),
            ("crate_2", (3.8, 0.9), (0.3, 0.4, 0.45), 0.2),
            ("crate_3", (2.2, 1.3), (0.2, 0.2, 0.25), 0.5),
            ("locker", (4.1, -1.2), (0.3, 0.5, 0.8), 0.0),
            ("crate_4", (-0.9, 3.0), (0.35, 0.25, 0.35), -0.3),
        ])

    def _toy_pos(self, toy: str, dx: float, dy: float = 0.0) -> tuple[float, float, float]:
        # cabinet frame: +x out of the front, toys 4 cm behind the front edge; world = rotated
        lx, ly = CABINET_SIZE[0] / 2 - 0.04 + dx, self.toy_nominal[toy] + dy
        c, s = math.cos(CABINET_YAW), math.sin(CABINET_YAW)
        return (CABINET[0] + c * lx - s * ly, CABINET[1] + s * lx + c * ly, CABINET_SIZE[2] + 0.02)

    def reset(self, env, rng) -> dict:
        off = rng.uniform(-0.01, 0.01, 6)
        ex, ey = self.eraser_nominal
        env.set_free_body("eraser", (ex + off[0], ey + off[1], TABLE_H + ERASER_HALF[2]))
        env.set_free_body("toy_a", self._toy_pos("toy_a", off[2], off[3]))
        env.set_free_body("toy_b", self._toy_pos("toy_b", off[4], off[5]))
        return {"object_offsets": off.tolist()}

    # ---------------------------------------------------------------- success
    def _inside(self, env, obj: str) -> bool:
        d = self.drawer
        half = (d.inner_half[0], d.inner_half[1], d.inner_half[2] + 0.03)
        inside = in_body_box(env, env.body_pos(obj), d.name, d.inner_center, half)
        return inside and obj not in env.held.values()

    def step_done(self, env, k: int) -> bool:
        if k == 0:
            return held_and_lifted(env, "eraser", TABLE_H + ERASER_HALF[2], 0.03)
        if k == 1:
            return env.joint_qpos(self.drawer.joint) >= 0.15
        if k == 2:
            return all(self._inside(env, o) for o in ITEMS)
        if k == 3:
            closed = env.joint_qpos(self.drawer.joint) <= 0.01
            return closed and all(self._inside(env, o) for o in ITEMS)
        raise IndexError(k)

    # ---------------------------------------------------------------- demonstration
    def table_pose(self) -> np.ndarray:
        return base_pose_for(self.eraser_nominal, 0.0, 0.50, left=-0.14)

    def cabinet_pose(self) -> np.ndarray:
        return drawer_front_pose(CABINET, CABINET_YAW, CABINET_SIZE[0], left=0.05)

    def demonstration(self, env, op):
        yield from op.random_pause(0.2, 0.8)
        yield from op.drive_to(self.table_pose() + park_jitter(op, PICK_PARK_SIGMA), via_offset_sigma=0.08)
        yield from op.random_pause(0.1, 0.5)
        yield from pick(op, env, "right", "eraser", op.hand_yaw())
        yield from op.random_pause(0.0, 0.4)
        yield from op.drive_to(self.cabinet_pose() + park_jitter(op), via_offset_sigma=0.10)
        yield from op.random_pause(0.1, 0.5)
        yaw = op.hand_yaw()
        yield from slide_drawer(op, env, "left", self.drawer, OPEN_Q, yaw, "cabinet")
        pose = env.base_pose()
        floor = env.body_pos(self.drawer.name)[2] + 0.01
        drop = lambda left, h: robot_point(pose, 0.37, left, floor + h + 0.025)  # noqa: E731
        yield from place(op, "right", drop(-0.09, ERASER_HALF[2] * 2 - 0.004), yaw)
        yield from pick(op, env, "right", "toy_b", yaw)
        yield from place(op, "right", drop(0.0, 0.05), yaw)
        yield from op.arms_home(0.8, sides=("right",))
        yield from pick(op, env, "left", "toy_a", yaw, settle_s=TOY_A_SETTLE_S)
        yield from place(op, "left", drop(0.10, 0.05), yaw)
        yield from slide_drawer(op, env, "left", self.drawer, -CLOSE_PRESS_M, yaw, "cabinet",
                                settle_s=CLOSE_SETTLE_S)
        yield from op.arms_home(1.0)
