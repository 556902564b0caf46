"""Each task's success checks fail when the physical condition does not hold: an object
outside its receptacle, a drawer left open, a lid not shut, a bag not hung, an object still on
the belt. Cases use the teleoperator primitives (with the base placed at its work pose) or
set the state directly."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.robot.interface import Command
from mavp.sim.demonstrator import Teleoperator
from mavp.sim.env import SimEnv
from mavp.sim.tasks.common import (
    body_point,
    pick,
    pick_pair,
    place,
    robot_point,
    set_joint,
    slide_drawer,
    turn_lid,
)


@pytest.fixture(scope="module")
def envs():
    made: dict[str, SimEnv] = {}

    def get(name: str) -> SimEnv:
        if name not in made:
            made[name] = SimEnv(name, render=False)
        return made[name]

    yield get
    for e in made.values():
        e.close()


def play(env, commands) -> None:
    for cmd in commands:
        env.apply(cmd)


def idle(env, n: int = 10) -> None:
    home = env.task.home_posture()
    for _ in range(n):
        env.apply(Command(np.zeros(3), home["torso"], home["arm"], np.zeros(2)))


def start_at(env, seed: int, pose) -> Teleoperator:
    """Reset, then put the base at ``pose`` (the demonstrator's work pose) and hold still."""
    env.reset(seed)
    env.set_base_pose(pose)
    idle(env, 3)
    return Teleoperator(env, np.random.default_rng(seed))


def put(env, obj: str, body: str, local) -> None:
    env.set_free_body(obj, body_point(env, body, local))


# ---------------------------------------------------------------------- drawer packing
def test_drawer_packing_pick_needs_the_hand_at_the_eraser(envs):
    env = envs("drawer_packing")
    op = start_at(env, 0, env.task.table_pose())
    eraser = env.grasp_point("eraser")
    play(env, pick(op, env, "right", "eraser", op.hand_yaw(), point=eraser + [0.0, 0.06, 0.0]))
    assert env.held["right"] is None and not env.task.step_done(env, 0)
    play(env, op.gripper("right", 0.0))
    play(env, pick(op, env, "right", "eraser", op.hand_yaw()))
    assert env.task.step_done(env, 0)


def test_drawer_packing_drawer_checks(envs):
    env = envs("drawer_packing")
    task = env.task
    drawer = task.drawer
    op = start_at(env, 1, task.cabinet_pose())
    yaw = op.hand_yaw()
    play(env, slide_drawer(op, env, "left", drawer, 0.10, yaw, "cabinet"))
    assert 0.08 < env.joint_qpos(drawer.joint) < 0.12
    idle(env, 10)
    assert not task.step_done(env, 1), "a drawer 10 cm open is not open"
    assert 0.08 < env.joint_qpos(drawer.joint) < 0.12, "a released drawer stays where it is"
    play(env, slide_drawer(op, env, "left", drawer, 0.20, yaw, "cabinet"))
    assert task.step_done(env, 1)
    # two items in the open drawer, the third released on the cabinet top: not packed
    for k, obj in enumerate(("eraser", "toy_a")):
        put(env, obj, drawer.name, (-0.11 + 0.06 * k, 0.0, 0.05))
    idle(env, 10)
    assert not task.step_done(env, 2)
    put(env, "toy_b", drawer.name, (-0.11 + 0.12, 0.0, 0.05))
    idle(env, 10)
    assert task.step_done(env, 2), "three items inside the open drawer are packed"
    assert not task.step_done(env, 3), "the drawer is still open"
    play(env, slide_drawer(op, env, "left", drawer, 0.05, yaw, "cabinet"))
    idle(env, 5)
    assert not task.step_done(env, 3), "a drawer 5 cm open is not closed"
    play(env, slide_drawer(op, env, "left", drawer, 0.0, yaw, "cabinet"))
    idle(env, 5)
    assert task.step_done(env, 3), "the items rode in and the drawer is shut"
    # an item taken out again (held above the cabinet): not inside any more
    env.set_free_body("toy_b", body_point(env, "cabinet", (0.1, 0.3, 0.75)))
    idle(env, 10)
    assert not task.step_done(env, 2) and not task.step_done(env, 3)


def test_drawer_packing_item_dropped_outside_is_not_packed(envs):
    env = envs("drawer_packing")
    task = env.task
    op = start_at(env, 2, task.cabinet_pose())
    yaw = op.hand_yaw()
    set_joint(env, task.drawer.joint, 0.20)
    idle(env, 3)
    play(env, pick(op, env, "right", "toy_b", yaw))
    # released 7 cm beyond the open drawer's side wall: falls beside it, not into it
    pose = env.base_pose()
    floor = env.body_pos(task.drawer.name)[2]
    play(env, place(op, "right", robot_point(pose, 0.37, -0.27, floor + 0.08), yaw))
    idle(env, 10)
    assert env.body_pos("toy_b")[2] < floor and not task._inside(env, "toy_b")
    # the other toy, released over the drawer, falls in
    play(env, op.arms_home(0.6))
    play(env, pick(op, env, "left", "toy_a", yaw))
    play(env, place(op, "left", robot_point(pose, 0.37, 0.05, floor + 0.08), yaw))
    idle(env, 10)
    assert task._inside(env, "toy_a")


# ---------------------------------------------------------------------- lidded box packing
def test_lidded_box_lid_checks(envs):
    env = envs("lidded_box_packing")
    task = env.task
    lid = task.lid
    op = start_at(env, 0, task.bench_pose())
    yaw = op.hand_yaw()
    # swung to 50 deg and let go: short of vertical, the lid falls shut again
    play(env, turn_lid(op, env, "left", lid, np.radians(50), yaw))
    assert not task.step_done(env, 1)
    idle(env, 15)
    assert env.joint_qpos(lid.joint) < np.radians(3)
    # swung past vertical it rests open against its stop
    play(env, turn_lid(op, env, "left", lid, lid.open_limit + 0.05, yaw))
    idle(env, 15)
    assert env.joint_qpos(lid.joint) > np.radians(85) and task.step_done(env, 1)
    # the can released on the bench beside the box is not inside
    put(env, "can", "box", (0.0, 0.25, 0.04))
    idle(env, 10)
    assert not task.step_done(env, 2)
    put(env, "can", "box", (0.0, 0.0, 0.04))
    idle(env, 10)
    assert task.step_done(env, 2)
    assert not task.step_done(env, 3), "the lid is still open"
    play(env, turn_lid(op, env, "left", lid, -0.05, yaw))
    idle(env, 10)
    assert task.step_done(env, 3)
    put(env, "can", "box", (0.0, 0.25, 0.04))  # the can back on the bench: the shut box is empty
    idle(env, 10)
    assert not task.step_done(env, 3)


# ---------------------------------------------------------------------- dual-drawer return
def test_dual_drawer_return_needs_the_right_drawer_closed(envs):
    env = envs("dual_drawer_return")
    task = env.task
    env.reset(0)
    assert not task.returned(env, "red") and not task.returned(env, "blue")
    for colour in ("red", "blue"):
        set_joint(env, task.drawers[colour].joint, 0.0)
    # each object in the other colour's (closed) drawer: neither is returned
    put(env, "red_block", task.drawers["blue"].name, (0.0, 0.0, 0.04))
    put(env, "blue_can", task.drawers["red"].name, (0.0, 0.0, 0.04))
    idle(env, 10)
    assert not task.step_done(env, 1) and not task.step_done(env, 2)
    put(env, "red_block", task.drawers["red"].name, (0.0, 0.0, 0.04))
    put(env, "blue_can", task.drawers["blue"].name, (0.0, 0.0, 0.04))
    idle(env, 10)
    assert task.step_done(env, 1) and task.step_done(env, 2)
    # the blue drawer pulled 5 cm open again: not closed
    set_joint(env, task.drawers["blue"].joint, 0.05)
    idle(env, 5)
    assert task.step_done(env, 1) and not task.step_done(env, 2)


def test_dual_drawer_return_wrong_object_in_a_drawer(envs):
    env = envs("dual_drawer_return")
    task = env.task
    op = start_at(env, 3, task.table_pose())
    play(env, pick_pair(op, env, {"left": "red_block", "right": "blue_can"}, op.hand_yaw()))
    assert task.step_done(env, 0)
    play(env, op.drive_to(task.cabinet_pose("red")))
    yaw, pose = op.hand_yaw(), env.base_pose()
    floor = env.body_pos(task.drawers["red"].name)[2] + 0.01
    # the blue object dropped into the red drawer, which is then pushed shut
    play(env, place(op, "right", robot_point(pose, 0.37, 0.0, floor + 0.06), yaw))
    play(env, slide_drawer(op, env, "right", task.drawers["red"], 0.0, yaw, "cab_red"))
    idle(env, 5)
    assert env.joint_qpos(task.drawers["red"].joint) <= 0.01
    assert task.inside(env, "blue_can", "red")
    assert not task.returned(env, "red") and not task.returned(env, "blue")


# ---------------------------------------------------------------------- conveyor picking
def test_conveyor_moves_the_parcel_and_the_slats(envs):
    env = envs("conveyor_picking")
    task = env.task
    env.reset(0)
    p0, s0 = env.body_pos("parcel"), env.body_pos(task.belt.slats[0])
    idle(env, 20)
    moved = env.body_pos("parcel") - p0
    assert abs(moved[0] - 2.0 * env.params["conveyor"]["speed_m_s"]) < 0.005
    assert abs(moved[1]) < 1e-3 and abs(moved[2]) < 1e-3
    assert np.linalg.norm(env.body_pos(task.belt.slats[0]) - s0) > 0.05
    # at the far end the parcel stops at the bumper, still on the belt: nothing done
    end = task.belt.center[0] + task.belt.length / 2
    p = env.body_pos("parcel")
    env.set_free_body("parcel", (end - 0.08, p[1], p[2]))
    idle(env, 20)
    assert end - 0.07 < env.body_pos("parcel")[0] < end - 0.05
    assert not env.steps_done.any()


def test_conveyor_grasp_needs_tracking_and_a_lift(envs):
    env = envs("conveyor_picking")
    task = env.task
    op = start_at(env, 1, task.belt_pose())
    yaw = op.hand_yaw()
    while env.grasp_point("parcel")[0] < env.base_pose()[0] - 0.02:
        idle(env, 1)
    # a hand that goes to where the parcel was, without following it, closes on nothing
    target = env.grasp_point("parcel")
    play(env, op.move_hand("right", target + [0, 0, 0.08], yaw, 0.8))
    play(env, op.move_hand("right", target, yaw, 0.6))
    play(env, op.gripper("right", 1.0, 0.4))
    assert np.linalg.norm(env.grasp_point("parcel") - target) > 0.05
    assert env.held["right"] is None
    play(env, op.gripper("right", 0.0, 0.3))
    # following it (as the demonstrator does) grasps it; held at belt level it is not lifted
    play(env, task._follow(op, env, 0.15, lambda s: 0.0, blend_from=env.pinch_pos("right")))
    play(env, op.gripper("right", 1.0, 0.4))
    assert env.held["right"] == "parcel" and not task.step_done(env, 0)
    play(env, op.move_hand("right", env.pinch_pos("right") + [0, 0, 0.12], yaw, 0.8))
    assert task.step_done(env, 0)


def test_conveyor_parcel_outside_the_bin_is_not_delivered(envs):
    env = envs("conveyor_picking")
    task = env.task
    env.reset(2)
    put(env, "parcel", "bin", (0.0, 0.22, 0.03))  # on the table beside the bin
    idle(env, 10)
    assert not task.step_done(env, 1)
    put(env, "parcel", "bin", (0.0, 0.0, 0.03))
    idle(env, 10)
    assert task.step_done(env, 1)


# ---------------------------------------------------------------------- bag packing
def _take_bag(env, op):
    yaw = op.hand_yaw(np.pi / 2)
    handle = env.grasp_point("bag")
    play(env, op.move_hand("right", handle + [0, 0, 0.06], yaw, 1.0))
    play(env, op.move_hand("right", handle, yaw, 0.6))
    play(env, op.gripper("right", 1.0, 0.4))
    assert env.held["right"] == "bag" and not env.weld_active("bag_hung")
    assert not env.task.step_done(env, 0), "grasped but still on the hook"
    play(env, op.move_hand("right", handle + [0, 0, 0.05], yaw, 0.6))
    assert env.task.step_done(env, 0)
    return yaw


@pytest.mark.parametrize("offset, hangs", [((0.0, 0.06, 0.0), False), ((0.015, 0.0, 0.01), True)])
def test_bag_hangs_only_when_let_go_at_the_hook(envs, offset, hangs):
    env = envs("bag_packing")
    task = env.task
    op = start_at(env, 0, task.rack_pose())
    assert task.hung(env) and not task.step_done(env, 2), "the bag starts on the hook, empty"
    yaw = _take_bag(env, op)
    # back onto the hook, let go with the handle off the hook point by ``offset``
    play(env, op.move_hand("right", task.hook + np.array(offset), yaw, 0.8))
    play(env, op.gripper("right", 0.0, 0.4))
    play(env, op.move_hand("right", env.pinch_pos("right") + [0, 0, 0.06], yaw, 0.5))
    idle(env, 15)
    assert task.hung(env) == hangs
    if not hangs:
        assert env.body_pos("bag")[2] < 0.2, "a bag let go beside the hook falls"


def test_bag_packing_objects_must_be_inside_the_bag(envs):
    env = envs("bag_packing")
    task = env.task
    env.reset(1)
    env.deactivate_weld("bag_hung")
    bag = np.array([2.14, 0.40, 0.72])
    env.set_free_body("bag", bag)
    idle(env, 5)
    put(env, "sponge", "bag", (0.06, -0.03, 0.04))
    env.set_free_body("tape", bag + [0.0, -0.2, 0.03])  # on the table beside the bag
    idle(env, 10)
    assert task.in_bag(env, "sponge") and not task.in_bag(env, "tape")
    assert not task.step_done(env, 1)
    put(env, "tape", "bag", (-0.06, -0.03, 0.04))
    idle(env, 10)
    assert task.step_done(env, 1)
    assert not task.step_done(env, 2), "packed, but the bag is on the table, not on the hook"
