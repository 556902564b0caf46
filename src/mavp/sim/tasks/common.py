"""Pieces shared by the task modules: receptacle geometry, jointed handles that follow the
hand, and the teleoperator's pick, place and drawer motions.

Positions are world-frame metres unless a name says otherwise; ``yaw`` is the gripper yaw
(rad) of a straight-down top grasp.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import mujoco
import numpy as np

SIDES = ("left", "right")


# ---------------------------------------------------------------------- geometry
def base_pose_for(target_xy, yaw: float, ahead: float, left: float = 0.0) -> np.ndarray:
    """The base pose (x, y, yaw) that has ``target_xy`` ``ahead`` m in front of its centre and
    ``left`` m to its left."""
    c, s = math.cos(yaw), math.sin(yaw)
    x, y = target_xy
    return np.array([x - ahead * c + left * s, y - ahead * s - left * c, yaw])


def drawer_front_pose(cabinet_xy, cabinet_yaw: float, depth: float, left: float,
                      ahead: float = 0.50) -> np.ndarray:
    """The base pose facing a ``drawer_cabinet`` (``depth`` m deep, front along its yaw) with
    the closed drawer's knob ``ahead`` m in front and ``left`` m to the left: the knob hand's
    side, so that the other hand keeps clear."""
    c, s = math.cos(cabinet_yaw), math.sin(cabinet_yaw)
    out = depth / 2 + 0.04  # the knob stands about 4 cm proud of the cabinet front
    knob = (cabinet_xy[0] + out * c, cabinet_xy[1] + out * s)
    return base_pose_for(knob, cabinet_yaw + math.pi, ahead, left)


def robot_point(pose, ahead: float, left: float, z: float) -> np.ndarray:
    """The world point ``ahead`` m in front of and ``left`` m left of a base pose, at height z."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + ahead * c - left * s, pose[1] + ahead * s + left * c, z])


def body_point(env, body: str, local) -> np.ndarray:
    """A point given in a body's frame, in the world frame."""
    return env.body_pos(body) + env.body_xmat(body) @ np.asarray(local, float)


def in_body_box(env, p, body: str, center, half) -> bool:
    """Whether world point ``p`` lies in the box ``center +- half`` of a body's frame."""
    local = env.body_xmat(body).T @ (np.asarray(p, float) - env.body_pos(body)) - np.asarray(center)
    return bool(np.all(np.abs(local) <= np.asarray(half)))


def held_and_lifted(env, obj: str, floor_z: float, lift_m: float) -> bool:
    """``obj`` is in a gripper and its body origin is ``lift_m`` above ``floor_z``."""
    return obj in env.held.values() and env.body_pos(obj)[2] > floor_z + lift_m


def set_joint(env, joint: str, q: float) -> None:
    """Set a 1-dof joint's position (m or rad) and zero its velocity."""
    m = env.model
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)
    env.data.qpos[m.jnt_qposadr[jid]] = q
    env.data.qvel[m.jnt_dofadr[jid]] = 0.0


# ---------------------------------------------------------------------- hinged handles
class HingeFollower:
    """While a gripper holds a lid's handle (``LidInfo``), the hinge angle follows the hand: the
    angle that puts the handle nearest the pinch point. This replaces the grasp weld, which
    would also fix the lid's orientation to the hand's (a top grasp keeps the hand pointing
    down while the lid turns about its hinge, local -y of the box)."""

    def __init__(self, lid):
        self.obj, self.joint, self.axis_body = lid.name, lid.joint, lid.box
        self.limit = lid.open_limit
        self.hinge_local = np.asarray(lid.hinge, float)
        # the handle's angle about the hinge when shut (box frame: x to the front, z up)
        self.phase = math.atan2(lid.handle[2], lid.handle[0])

    def on_grasp(self, env, side: str, obj: str) -> None:
        if obj == self.obj:
            env.deactivate_weld(f"grasp_{side}_{obj}")

    def before_physics(self, env) -> None:
        for side in SIDES:
            if env.held[side] == self.obj:
                R = env.body_xmat(self.axis_body)
                r = R.T @ (env.pinch_pos(side) - env.body_pos(self.axis_body)) - self.hinge_local
                q = math.atan2(r[2], r[0]) - self.phase
                set_joint(env, self.joint, float(np.clip(q, 0.0, self.limit)))


# ---------------------------------------------------------------------- teleoperator motions
# A grasp a policy of the quick profile's size learns: hover low above the point, descend
# slowly, rest, then close, so that "hand at the point and still" is what precedes closing. A
# 0.6 s descent followed at once by a 0.4 s close was not learnt (lidded_box_packing revisions 1
# and 2, docs/results/results.md).
SLOW_HOVER, SLOW_HOVER_S, SLOW_DESCENT_S, SLOW_SETTLE_S, SLOW_CLOSE_S = 0.07, 1.4, 0.9, 0.3, 0.5
# m, spread (sigma, x and y) of the demonstrator's park before a pick that the policies missed
# with the base 1-4 cm off (drawer_packing, dual_drawer_return): the hand reaches from parks this
# far apart, so the demos show the reach that makes up for a base that is off. The other parks
# spread by PARK_SIGMA.
PICK_PARK_SIGMA, PARK_SIGMA = 0.015, 0.004


def park_jitter(op, sigma: float = PARK_SIGMA) -> np.ndarray:
    """(dx, dy, 0): a random offset of a demonstrated park from its nominal pose."""
    return np.r_[op.rng.normal(0, sigma, 2), 0.0]


def slow_grasp(op, side: str, point, yaw: float, settle_s: float = SLOW_SETTLE_S) -> Iterator:
    """Hover ``SLOW_HOVER`` above ``point``, descend, rest ``settle_s`` and close (see above)."""
    yield from slow_grasps(op, {side: point}, yaw, settle_s)


def slow_grasps(op, points: dict, yaw: float, settle_s: float = SLOW_SETTLE_S) -> Iterator:
    """``slow_grasp`` with several hands at once (``points``: side -> world point)."""
    pts = {side: np.asarray(p, float) for side, p in points.items()}
    yield from op.move_hands({s: (p + [0, 0, SLOW_HOVER], yaw) for s, p in pts.items()}, SLOW_HOVER_S)
    yield from op.move_hands({s: (p, yaw) for s, p in pts.items()}, SLOW_DESCENT_S)
    yield from op.pause(settle_s)
    for side in pts:
        op.grip[SIDES.index(side)] = 1.0
    yield from op.pause(SLOW_CLOSE_S)


def pick(op, env, side: str, obj: str, yaw: float, lift: float = 0.12, point=None,
         settle_s: float = SLOW_SETTLE_S) -> Iterator:
    """Grasp the object's grasp point (``slow_grasp``) and lift."""
    g = env.grasp_point(obj) if point is None else np.asarray(point, float)
    yield from slow_grasp(op, side, g, yaw, settle_s)
    yield from op.move_hand(side, g + [0, 0, lift], yaw, 0.9)


def pick_pair(op, env, objects: dict[str, str], yaw: float, lift: float = 0.12) -> Iterator:
    """Both hands at once (``objects``: side -> object), as ``slow_grasps``, then lift."""
    g = {side: env.grasp_point(obj) for side, obj in objects.items()}
    yield from slow_grasps(op, g, yaw)
    yield from op.move_hands({s: (p + [0, 0, lift], yaw) for s, p in g.items()}, 0.9)


def place(op, side: str, point, yaw: float, above: float = 0.07, retreat: float = 0.10,
          hover_s: float = 1.0) -> Iterator:
    """Carry the held object over ``point`` (the pinch point at release), lower, open, retreat."""
    point = np.asarray(point, float)
    yield from op.move_hand(side, point + [0, 0, above], yaw, hover_s)
    yield from op.move_hand(side, point, yaw, 0.5)
    yield from op.gripper(side, 0.0, 0.35)
    yield from op.move_hand(side, point + [0, 0, retreat], yaw, 0.6)


def slide_drawer(op, env, side: str, drawer, to_q: float, yaw: float, cabinet: str,
                 settle_s: float = 0.0) -> Iterator:
    """Grasp the drawer's knob (``slow_grasp``), move it along the slide to ``to_q`` (m; a
    ``to_q`` past the slide's range presses the drawer against its stop), rest ``settle_s``
    there, let go and lift."""
    knob = env.grasp_point(drawer.name)
    axis = env.body_xmat(cabinet)[:, 0]
    yield from slow_grasp(op, side, knob, yaw)
    dq = to_q - env.joint_qpos(drawer.joint)
    end = knob + axis * dq
    yield from op.move_hand(side, end, yaw, 0.5 + 3.5 * abs(dq))
    yield from op.pause(settle_s)
    yield from op.gripper(side, 0.0, 0.35)
    yield from op.move_hand(side, end + [0, 0, 0.09], yaw, 0.6)


def move_hand_along(op, side: str, path, yaw: float, nominal_s: float) -> Iterator:
    """Move a hand's pinch point along ``path(s)`` (world point for s in [0, 1], min-jerk in
    s), e.g. a handle's arc about a hinge; IK each step like ``Teleoperator.move_hands``."""
    from mavp.sim.demonstrator import min_jerk
    from mavp.sim.ik import down_rotation

    n = op.duration(nominal_s)
    sl = slice(0, 7) if side == "left" else slice(7, 14)
    for k in range(1, n + 1):
        q, err = op.ik.solve(side, path(min_jerk(k / n)), down_rotation(yaw), op.arm[sl],
                             q_rest=op.rest[sl])
        op.arm[sl] = q
        if k == n:
            op.max_ik_error = max(op.max_ik_error, err)
        yield op.command()


def turn_lid(op, env, side: str, lid, to_angle: float, yaw: float,
             nominal_s: float = 1.6) -> Iterator:
    """Grasp a hinged lid's handle (``slow_grasp``), swing it about the hinge to ``to_angle``
    (rad), let go."""
    handle = env.grasp_point(lid.name)
    yield from slow_grasp(op, side, handle, yaw)
    hinge = env.body_pos(lid.name)  # the lid's frame sits on the hinge axis
    a = env.body_xmat(lid.box) @ np.array([0.0, -1.0, 0.0])
    r0 = handle - hinge
    dq = to_angle - env.joint_qpos(lid.joint)

    def arc(s: float) -> np.ndarray:  # Rodrigues: r0 turned by s * dq about the hinge axis
        t = s * dq
        r = r0 * math.cos(t) + np.cross(a, r0) * math.sin(t) + a * (a @ r0) * (1 - math.cos(t))
        return hinge + r

    yield from move_hand_along(op, side, arc, yaw, nominal_s)
    yield from op.gripper(side, 0.0, 0.35)
    yield from op.move_hand(side, arc(1.0) + [0, 0, 0.07], yaw, 0.6)
