"""Bag Packing (paper Table I, E): take a bag from the rack, put the table objects inside, and
hang the bag back on the rack.

Layout: a floor-standing rack near the north wall holds a tote bag by its handle on a hook
arm 1.0 m up; a table with two objects stands about 1 m to the east, reached with a 90 degree
turn. The right hand lifts the bag off the hook and the base backs away; at the table the bag
is set down, both hands drop one object each into it, and the right hand carries the bag back
and lowers its handle onto the hook.
Hanging is a weld between bag and rack: active at the start, released when the bag is
grasped, and engaged again when the bag is let go with its handle within 3 cm of the hook
point (the weld then pulls it onto the hook); let go anywhere else, the bag falls.
Placement tolerance: grasp radius 2.5 cm at the handle and the objects; 3 cm at the hook;
the bag leaves about +-3 cm around each drop point.
"""

from __future__ import annotations

import math

import numpy as np

from mavp.sim.tasks.base import Step, Task
from mavp.sim.tasks.common import (
    base_pose_for,
    held_and_lifted,
    in_body_box,
    park_jitter,
    pick_pair,
    robot_point,
    slow_grasp,
)

RACK = (0.90, 1.75)
RACK_YAW = -math.pi / 2  # the hook arm points towards -y
HOOK_H = 1.0
TABLE = (2.32, 0.40)
TABLE_H = 0.72
BAG_INNER, BAG_H, BAG_WALL, HANDLE_H = (0.12, 0.075), 0.13, 0.008, 0.10
HANG_RADIUS = 0.03  # m, a bag let go with its handle this close to the hook hangs
LIFT = 0.05  # m, the handle above the hook while carried: clears the arm's tip
OBJ_HALF = 0.02
OBJECTS = ("sponge", "tape")


class BagPacking(Task):
    name = "bag_packing"
    description = ("Take a bag from the rack, put the table objects inside, and hang the bag "
                   "back on the rack.")
    steps = (
        Step("take_bag", "bag held and lifted >= 3 cm off the hook", 0.025, 3.0),
        Step("pack_objects", "both table objects released inside the bag", 0.03, 3.0),
        Step("hang_bag", "bag let go, handle <= 3 cm from the hook, objects inside", 0.03, 3.0),
    )
    nominal_start = (0.0, 0.0, 0.0)
    max_duration_s = 60.0
    # 1: the bag handle's two grasps and the sponge and tape pick are slow
    #    (common.slow_grasp: hover 7 cm over the point, descend over 0.9 s, rest 0.3 s, close
    #    over 0.5 s), as lidded_box_packing's became; before: hover 5-9 cm, descend over
    #    0.5-0.6 s, no rest, close over 0.4 s (results.md, "Slow grasps on the other tasks")
    # 2: when it takes the bag, the hand holds its closed grip on the handle for 0.5 s and lifts
    #    over 0.9 s (was at once, over 0.6 s): the policies' ensembled gripper closed after the
    #    hand had begun to lift (results.md, "Slow grasps on the other tasks")
    revision = 2
    initially_active_welds = ("bag_hung",)

    object_nominal = {"sponge": (2.14, 0.64), "tape": (2.14, 0.14)}

    def build_scene(self, b) -> None:
        self.hook = np.array(b.rack("rack", RACK, RACK_YAW, HOOK_H))
        b.table("table", TABLE, (0.6, 0.9), TABLE_H)
        b.bag("bag", self._hung_bag_pos(), 0.0, BAG_INNER, BAG_H, HANDLE_H, BAG_WALL)
        b.weld("bag_hung", "rack", "bag", active=True)
        sponge = b.material("sponge_mat", (230, 210, 60), 0.8, shapes=20)
        tape = b.material("tape_mat", (90, 170, 210), 0.5, shapes=6)
        geoms = {"sponge": dict(type="box", size=(0.028, OBJ_HALF, OBJ_HALF), material=sponge),
                 "tape": dict(type="cylinder", size=(0.024, OBJ_HALF), material=tape)}
        for name, geom in geoms.items():
            x, y = self.object_nominal[name]
            b.free_object(name, (x, y, TABLE_H + OBJ_HALF), [geom],
                          grasp_offset=(0.0, 0.0, OBJ_HALF - 0.008), mass=0.04)
        b.clutter([
            ("shelf_1", (2.8, 3.2), (0.7, 0.2, 0.9), 0.0),
            ("crate_1", (-1.5, 2.0), (0.3, 0.3, 0.3), 0.3),
            ("cabinet_1", (-1.7, -0.9), (0.25, 0.5, 0.6), 0.0),
            ("shelf_2", (1.3, -2.25), (0.7, 0.2, 1.0), 0.0),
            ("crate_2", (4.0, -1.0), (0.3, 0.4, 0.45), 0.2),
            ("crate_3", (3.6, 1.9), (0.2, 0.2, 0.25), 0.5),
            ("cabinet_2", (4.1, 0.5), (0.3, 0.5, 0.7), 0.0),
            ("crate_4", (-0.7, -2.0), (0.35, 0.25, 0.35), -0.3),
        ])

    def _hung_bag_pos(self) -> tuple[float, float, float]:
        return (self.hook[0], self.hook[1], HOOK_H - BAG_H - HANDLE_H)

    def reset(self, env, rng) -> dict:
        off = rng.uniform(-0.01, 0.01, 4)
        env.set_free_body("bag", self._hung_bag_pos())  # the initial weld holds it (env settles it)
        for k, name in enumerate(OBJECTS):
            x, y = self.object_nominal[name]
            env.set_free_body(name, (x + off[2 * k], y + off[2 * k + 1], TABLE_H + OBJ_HALF))
        return {"object_offsets": off.tolist()}

    def on_grasp(self, env, side, obj) -> None:
        if obj == "bag":
            env.deactivate_weld("bag_hung")

    def on_release(self, env, side, obj) -> None:
        # the weld keeps the relative pose the env settled at reset (the bag hung on the hook),
        # so re-enabling it pulls the bag back onto the hook
        if obj == "bag" and np.linalg.norm(env.grasp_point("bag") - self.hook) <= HANG_RADIUS:
            env.data.eq_active[env.eq_ids["bag_hung"]] = 1

    def release_target(self, env, obj: str):
        # the bag goes back on the hook once it is packed (set down at the table before that)
        return ("hook", self.hook) if obj == "bag" and env.steps_done[1] else None

    # ---------------------------------------------------------------- success
    def in_bag(self, env, obj: str) -> bool:
        center = (0.0, 0.0, BAG_WALL + BAG_H / 2)
        half = (*BAG_INNER, BAG_H / 2 + 0.02)
        inside = in_body_box(env, env.body_pos(obj), "bag", center, half)
        return inside and obj not in env.held.values()

    def hung(self, env) -> bool:
        at_hook = np.linalg.norm(env.grasp_point("bag") - self.hook) <= 0.01
        return env.weld_active("bag_hung") and at_hook and "bag" not in env.held.values()

    def step_done(self, env, k: int) -> bool:
        if k == 0:
            lifted = held_and_lifted(env, "bag", self._hung_bag_pos()[2], 0.03)
            return lifted and not env.weld_active("bag_hung")
        if k == 1:
            return all(self.in_bag(env, o) for o in OBJECTS)
        if k == 2:
            return self.hung(env) and all(self.in_bag(env, o) for o in OBJECTS)
        raise IndexError(k)

    # ---------------------------------------------------------------- demonstration
    def rack_pose(self, back: float = 0.0) -> np.ndarray:
        # facing the rack (+y), the hook 0.52 m ahead and 10 cm to the right (the right hand)
        return base_pose_for(self.hook[:2], math.pi / 2, 0.52 + back, left=-0.10)

    def table_pose(self) -> np.ndarray:
        mid = np.mean(list(self.object_nominal.values()), axis=0)
        return base_pose_for(mid, 0.0, 0.50)

    def demonstration(self, env, op):
        yield from op.random_pause(0.2, 0.8)
        yield from op.drive_to(self.rack_pose() + park_jitter(op), via_offset_sigma=0.08)
        yield from op.random_pause(0.1, 0.4)
        bag_yaw = op.hand_yaw(math.pi / 2)  # fingers across the handle bar
        handle = env.grasp_point("bag")
        yield from slow_grasp(op, "right", handle, bag_yaw)
        yield from op.pause(0.5)  # hold the closed grip on the handle before lifting
        yield from op.move_hand("right", handle + [0, 0, LIFT], bag_yaw, 0.9)
        yield from op.drive_to(self.rack_pose(back=0.18), tol_m=0.02)  # off the hook arm
        yield from op.drive_to(self.table_pose() + park_jitter(op), via_offset_sigma=0.06)
        yield from op.random_pause(0.1, 0.4)
        pose, bag_yaw, yaw = env.base_pose(), op.hand_yaw(math.pi / 2), op.hand_yaw()
        bag_at = robot_point(pose, 0.50, -0.02, TABLE_H + BAG_H + HANDLE_H + 0.006)
        yield from op.move_hand("right", bag_at + [0, 0, 0.03], bag_yaw, 1.0)
        yield from op.move_hand("right", bag_at, bag_yaw, 0.5)
        yield from op.gripper("right", 0.0, 0.3)
        yield from op.move_hand("right", bag_at + [0, 0, 0.06], bag_yaw, 0.5)
        yield from pick_pair(op, env, {"left": "sponge", "right": "tape"}, yaw, lift=0.22)
        # one drop point each side of the handle bar, 3 cm nearer the robot than the bar
        c, s = math.cos(pose[2]), math.sin(pose[2])
        dz = BAG_WALL + 2 * OBJ_HALF - 0.008 + 0.025  # objects let go 2.5 cm above the floor
        mid = env.body_pos("bag") + [-0.03 * c, -0.03 * s, dz]
        drops = {side: mid + dl * np.array([-s, c, 0.0])
                 for side, dl in (("left", 0.06), ("right", -0.06))}
        yield from op.move_hands({s: (p + [0, 0, 0.14], yaw) for s, p in drops.items()}, 1.0)
        yield from op.move_hands({s: (p, yaw) for s, p in drops.items()}, 0.7)
        yield from op.grippers(0.0, 0.35)
        yield from op.move_hands({s: (p + [0, 0, 0.14], yaw) for s, p in drops.items()}, 0.6)
        yield from op.arms_home(0.7, sides=("left",))
        handle = env.grasp_point("bag")
        yield from slow_grasp(op, "right", handle, bag_yaw)
        # carry it the way it was taken: handle 0.52 m ahead, 10 cm right, above the hook
        carry = robot_point(pose, 0.52, -0.10, HOOK_H + LIFT)
        yield from op.move_hand("right", carry, bag_yaw, 1.0)
        yield from op.drive_to(self.rack_pose(back=0.18) + park_jitter(op), via_offset_sigma=0.06)
        yield from op.drive_to(self.rack_pose(), tol_m=0.004)
        yield from op.random_pause(0.1, 0.3)
        yield from op.move_hand("right", self.hook, op.hand_yaw(math.pi / 2), 0.8)
        yield from op.gripper("right", 0.0, 0.35)
        yield from op.move_hand("right", self.hook + [0, 0, 0.06], op.hand_yaw(math.pi / 2), 0.5)
        yield from op.arms_home(1.0)
