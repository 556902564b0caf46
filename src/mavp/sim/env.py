"""The MuJoCo simulation of the mobile manipulator in a task scene.

``SimEnv`` implements the ``Robot`` interface: ``observe()`` renders the cameras and reads the
joint states and odometry; ``apply(command)`` advances one control period. The base is driven
kinematically by the executed velocity of the base error model (``base_model.py``); arms, torso
and fingers are position-servoed joints. Grasping is a weld that engages when a closing gripper
surrounds an object's grasp point (within ``grasp.radius_m``) and releases when it opens.
"""

from __future__ import annotations

import math
import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402

from mavp.data import features as F  # noqa: E402
from mavp.geometry import world_to_body_velocity, wrap_angle  # noqa: E402
from mavp.robot.interface import Command, Observation  # noqa: E402
from mavp.sim.base_model import BaseExecution, OdometryModel  # noqa: E402
from mavp.sim.cameras import CameraRig  # noqa: E402
from mavp.sim.description import FINGER_TRAVEL, RobotDescription  # noqa: E402
from mavp.sim.params import load_sim_params  # noqa: E402
from mavp.sim.scene import SceneBuilder, grasp_welds  # noqa: E402

SIDES = ("left", "right")


class SimEnv:
    """One task scene. ``reset(seed)`` starts an episode; ``apply`` steps it.

    ``render``: whether ``observe`` renders images (False for fast non-visual tests)."""

    def __init__(self, task, params: dict | None = None, render: bool = True,
                 cameras: tuple[str, ...] = F.CAMERAS):
        from mavp.sim.tasks import get_task

        self.task = get_task(task) if isinstance(task, str) else task
        self.params = params if params is not None else load_sim_params()
        self.robot = RobotDescription()
        cam = self.params["cameras"]
        self.camera_specs = self.robot.cameras(tuple(cam["head_size"]), tuple(cam["wrist_size"]))
        builder = SceneBuilder(texture_seed=self.params["textures"]["seed"],
                               texture_size=self.params["textures"]["size"])
        builder.room()
        self.task.build_scene(builder)
        builder.robot(self.robot, self.camera_specs)
        grasp_welds(builder, [n for n, o in builder.objects.items()])
        self.objects = builder.objects
        self.model = builder.compile()
        self.model.opt.timestep = self.params["timing"]["physics_dt"]
        self.data = mujoco.MjData(self.model)
        self.control_hz = float(self.params["timing"]["control_hz"])
        self.dt = 1.0 / self.control_hz
        self.substeps = max(1, round(self.dt / self.model.opt.timestep))
        m = self.model
        jadr = lambda n: m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]  # noqa: E731
        dadr = lambda n: m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]  # noqa: E731
        self.base_qadr = np.array([jadr("base_x"), jadr("base_y"), jadr("base_yaw")])
        self.base_dadr = np.array([dadr("base_x"), dadr("base_y"), dadr("base_yaw")])
        self.torso_qadr = np.array([jadr("torso_lift"), jadr("torso_yaw")])
        self.arm_qadr = {s: np.array([jadr(f"{s}_j{i}") for i in range(1, 8)]) for s in SIDES}
        self.arm_dadr = {s: np.array([dadr(f"{s}_j{i}") for i in range(1, 8)]) for s in SIDES}
        self.finger_qadr = {s: np.array([jadr(f"{s}_finger_a_joint"), jadr(f"{s}_finger_b_joint")]) for s in SIDES}
        act = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n)  # noqa: E731
        self.torso_act = np.array([act("torso_lift"), act("torso_yaw")])
        self.arm_act = np.array([act(f"{s}_j{i}") for s in SIDES for i in range(1, 8)])
        self.finger_act = {s: np.array([act(f"{s}_finger_a"), act(f"{s}_finger_b")]) for s in SIDES}
        self.pinch_site = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{s}_pinch") for s in SIDES}
        self.hand_body = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{s}_link7") for s in SIDES}
        self.eq_ids = {m.equality(i).name: i for i in range(m.neq)}
        self.body_ids = {m.body(i).name: i for i in range(m.nbody)}
        self._classify_geoms()
        self.render_enabled = render
        self.camera_names = tuple(cameras)
        self.rig = CameraRig(self.model, self.camera_specs, self.params["cameras"]) if render else None
        self._rng = np.random.default_rng(0)
        self.time = 0.0
        self.held: dict[str, str | None] = {s: None for s in SIDES}
        self._grip_cmd = np.zeros(2)
        self._close_window = {s: 0 for s in SIDES}
        self.closes: list[dict] = []  # every gripper close of the episode (``_close_event``)
        self.releases: list[dict] = []  # every object let go (``_release_event``)
        self.steps_done = np.zeros(len(self.task.steps), bool)
        self.episode_params: dict = {}

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, start_pose: np.ndarray | None = None) -> Observation:
        """Start an episode from a seeded random start. Everything random in the episode
        (start pose, base errors, odometry drift, object offsets, light) comes from ``seed``."""
        rng = np.random.default_rng(seed)
        self._rng = rng
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for name, eq in self.eq_ids.items():
            d.eq_active[eq] = 1 if name in self.task.initially_active_welds else 0
        s = self.params["start"]
        nominal = np.asarray(self.task.nominal_start, float)
        if start_pose is None:
            start_pose = nominal + np.array([rng.uniform(-1, 1) * s["spread_xy"], rng.uniform(-1, 1) * s["spread_xy"],
                                             math.radians(rng.uniform(-1, 1) * s["spread_yaw_deg"])])
        start_pose = np.asarray(start_pose, float)
        d.qpos[self.base_qadr] = start_pose
        home = self.task.home_posture()
        d.qpos[self.torso_qadr] = home["torso"]
        for k, side in enumerate(SIDES):
            d.qpos[self.arm_qadr[side]] = home["arm"][7 * k:7 * k + 7]
        d.ctrl[self.torso_act] = home["torso"]
        d.ctrl[self.arm_act] = home["arm"]
        for side in SIDES:
            d.ctrl[self.finger_act[side]] = 0.0
        self.episode_params = self.task.reset(self, rng)
        mujoco.mj_forward(m, d)
        self._settle_welds()
        self.base = BaseExecution(self.params["base"], rng, self.dt)
        self.odometry = OdometryModel(self.params["odometry"], rng, self.dt)
        if self.rig is not None:
            self.rig.new_episode(rng)
        self.time = 0.0
        self.held = {s: None for s in SIDES}
        for name in self.task.initially_active_welds:
            if name.startswith("grasp_"):
                _, side, obj = name.split("_", 2)
                self.held[side] = obj
        self._grip_cmd = np.zeros(2)
        self._close_window = {s: 0 for s in SIDES}
        self.closes = []
        self.releases = []
        self._executed = np.zeros(3)
        self.steps_done = np.zeros(len(self.task.steps), bool)
        self._update_steps()
        return self.observe()

    def reset_scene(self, seed: int | None = None) -> Observation:
        """The next trial of a session (the paper's Q8): a person puts the task's objects back
        (placed anew from ``seed``), while the robot is not touched — the base stays where it
        drove to, the arms and torso where they are, and the odometry and the clock run on.
        The base error model and the light are drawn anew from ``seed``, as in ``reset``."""
        if not hasattr(self, "odometry"):
            raise RuntimeError("reset_scene continues a session: call reset() first")
        d = self.data
        keep = {"base": self.base_pose(), "torso": d.qpos[self.torso_qadr].copy(),
                "arm": {s: d.qpos[self.arm_qadr[s]].copy() for s in SIDES},
                "ctrl_torso": d.ctrl[self.torso_act].copy(), "ctrl_arm": d.ctrl[self.arm_act].copy()}
        odometry, clock = self.odometry, self.time
        self.reset(seed, start_pose=keep["base"])
        d.qpos[self.torso_qadr] = keep["torso"]
        for side in SIDES:
            d.qpos[self.arm_qadr[side]] = keep["arm"][side]
        d.ctrl[self.torso_act] = keep["ctrl_torso"]
        d.ctrl[self.arm_act] = keep["ctrl_arm"]
        mujoco.mj_forward(self.model, d)
        self.odometry, self.time = odometry, clock
        self._update_steps()
        return self.observe()

    # ------------------------------------------------------------------ stepping
    def apply(self, command: Command) -> None:
        m, d = self.model, self.data
        executed = self.base.step(command.base_velocity)
        self._executed = executed
        lift_lo, lift_hi = m.jnt_range[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "torso_lift")]
        d.ctrl[self.torso_act] = [np.clip(command.torso[0], lift_lo, lift_hi), command.torso[1]]
        d.ctrl[self.arm_act] = command.arm
        for k, side in enumerate(SIDES):
            d.ctrl[self.finger_act[side]] = FINGER_TRAVEL * float(np.clip(command.gripper[k], 0.0, 1.0))
        self._update_grasps(command.gripper)
        h = m.opt.timestep
        vx, vy, wz = (float(v) for v in executed[:3])
        if not math.isfinite(vx + vy + wz):
            raise ValueError(f"the executed base velocity is not finite: {executed}")
        qx, qy, qyaw = (int(i) for i in self.base_qadr)
        v_joint = np.empty(3)
        for _ in range(self.substeps):
            # The base is kinematic: integrate the executed velocity here, hand MuJoCo the
            # matching joint velocity (for the arms' dynamics), and undo its own integration
            # of the base joints so the base moves exactly once. (Scalar math: this loop runs
            # 50 times per control step, and numpy's per-call overhead was most of its cost.)
            x, y, yaw = float(d.qpos[qx]), float(d.qpos[qy]), float(d.qpos[qyaw])
            c, s = math.cos(yaw), math.sin(yaw)
            v_joint[0], v_joint[1], v_joint[2] = c * vx - s * vy, s * vx + c * vy, wz
            new_yaw = yaw + wz * h
            if not -math.pi < new_yaw <= math.pi:
                new_yaw = wrap_angle(new_yaw)
            base_q = (x + v_joint[0] * h, y + v_joint[1] * h, new_yaw)
            d.qvel[self.base_dadr] = v_joint
            self.task.before_physics(self, h)
            mujoco.mj_step(m, d)
            d.qpos[self.base_qadr] = base_q
            d.qvel[self.base_dadr] = v_joint
        self.odometry.step(executed)
        self.time += self.dt
        self.task.after_control_step(self)
        self._update_steps()

    def observe(self) -> Observation:
        images = {}
        if self.rig is not None:
            speed = float(np.hypot(*self._executed[:2])) if hasattr(self, "_executed") else 0.0
            yaw_rate = float(abs(self._executed[2])) if hasattr(self, "_executed") else 0.0
            images = self.rig.render(self.data, self.camera_names, speed, yaw_rate)
        return Observation(
            time=self.time, images=images, state=self.state(), odom_pose=self.odometry.pose.copy()
            if hasattr(self, "odometry") else np.zeros(3),
            privileged={F.GT_BASE_POSE: self.base_pose(), F.GT_STEPS_DONE: self.steps_done.copy(),
                        F.GT_SIM_QPOS: self.data.qpos.copy()})

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> dict:
        """Everything needed to continue the episode from here (tests, replays)."""
        import copy

        d, m = self.data, self.model
        return {"qpos": d.qpos.copy(), "qvel": d.qvel.copy(), "ctrl": d.ctrl.copy(), "act": d.act.copy(),
                "eq_active": d.eq_active.copy(), "eq_data": m.eq_data.copy(), "time": self.time,
                "held": dict(self.held), "grip_cmd": self._grip_cmd.copy(), "close_window": dict(self._close_window),
                "closes": [dict(c) for c in self.closes], "releases": [dict(r) for r in self.releases],
                "steps_done": self.steps_done.copy(),
                "executed": self._executed.copy(),
                "base": copy.deepcopy(self.base), "odometry": copy.deepcopy(self.odometry)}

    def restore(self, snap: dict) -> None:
        import copy

        d, m = self.data, self.model
        d.qpos[:], d.qvel[:], d.ctrl[:], d.act[:] = snap["qpos"], snap["qvel"], snap["ctrl"], snap["act"]
        d.eq_active[:] = snap["eq_active"]
        m.eq_data[:] = snap["eq_data"]
        self.time = snap["time"]
        self.held = dict(snap["held"])
        self._grip_cmd = snap["grip_cmd"].copy()
        self._close_window = dict(snap["close_window"])
        self.closes = [dict(c) for c in snap["closes"]]
        self.releases = [dict(r) for r in snap["releases"]]
        self.steps_done = snap["steps_done"].copy()
        self._executed = snap["executed"].copy()
        self.base = copy.deepcopy(snap["base"])
        self.odometry = copy.deepcopy(snap["odometry"])
        mujoco.mj_forward(m, d)

    # ------------------------------------------------------------------ state
    def state(self) -> np.ndarray:
        d = self.data
        arms = np.concatenate([d.qpos[self.arm_qadr[s]] for s in SIDES])
        grip = np.array([d.qpos[self.finger_qadr[s]].mean() / FINGER_TRAVEL for s in SIDES])
        return np.concatenate([arms, grip, d.qpos[self.torso_qadr]]).astype(np.float32)

    def base_pose(self) -> np.ndarray:
        return self.data.qpos[self.base_qadr].copy()

    def set_base_pose(self, pose) -> None:
        self.data.qpos[self.base_qadr] = pose
        mujoco.mj_forward(self.model, self.data)

    def pinch_pos(self, side: str) -> np.ndarray:
        return self.data.site_xpos[self.pinch_site[side]].copy()

    def body_pos(self, name: str) -> np.ndarray:
        return self.data.xpos[self.body_ids[name]].copy()

    def body_xmat(self, name: str) -> np.ndarray:
        return self.data.xmat[self.body_ids[name]].reshape(3, 3).copy()

    def grasp_point(self, obj: str) -> np.ndarray:
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f"{obj}_grasp")
        return self.data.site_xpos[sid].copy()

    def set_free_body(self, name: str, pos, quat_wxyz=(1.0, 0.0, 0.0, 0.0)) -> None:
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}_free")
        adr = self.model.jnt_qposadr[jid]
        self.data.qpos[adr:adr + 3] = pos
        self.data.qpos[adr + 3:adr + 7] = quat_wxyz
        self.data.qvel[self.model.jnt_dofadr[jid]:self.model.jnt_dofadr[jid] + 6] = 0.0

    def joint_qpos(self, name: str) -> float:
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        return float(self.data.qpos[self.model.jnt_qposadr[jid]])

    # ------------------------------------------------------------------ welds
    def activate_weld(self, name: str) -> None:
        """Engage weld ``name`` at the current relative pose of its two bodies."""
        m, d = self.model, self.data
        eq = self.eq_ids[name]
        b1, b2 = m.eq_obj1id[eq], m.eq_obj2id[eq]
        # relpose: body2's pose in body1's frame (MuJoCo weld data layout: anchor 3, relpose 7, torquescale 1)
        R1, p1 = d.xmat[b1].reshape(3, 3), d.xpos[b1]
        R2, p2 = d.xmat[b2].reshape(3, 3), d.xpos[b2]
        rel_R = R1.T @ R2
        rel_p = R1.T @ (p2 - p1)
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, rel_R.reshape(-1))
        m.eq_data[eq, 0:3] = 0.0
        m.eq_data[eq, 3:6] = rel_p
        m.eq_data[eq, 6:10] = q
        m.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1

    def deactivate_weld(self, name: str) -> None:
        self.data.eq_active[self.eq_ids[name]] = 0

    def weld_active(self, name: str) -> bool:
        return bool(self.data.eq_active[self.eq_ids[name]])

    def _settle_welds(self) -> None:
        for name, eq in self.eq_ids.items():
            if self.data.eq_active[eq]:
                self.activate_weld(name)

    def _update_grasps(self, gripper_cmd) -> None:
        g = self.params["grasp"]
        for k, side in enumerate(SIDES):
            closing = gripper_cmd[k] > g["close_threshold"]
            was_closing = self._grip_cmd[k] > g["close_threshold"]
            if closing and not was_closing:
                self._close_window[side] = 4  # a grasp can engage while the fingers close
                self.closes.append(self._close_event(side))
            if not closing:
                self._close_window[side] = 0
                if self.held[side] is not None:
                    self.releases.append(self._release_event(side, self.held[side]))
                    self.deactivate_weld(f"grasp_{side}_{self.held[side]}")
                    self.task.on_release(self, side, self.held[side])
                    self.held[side] = None
            elif self.held[side] is None and self._close_window[side] > 0:
                self._close_window[side] -= 1
                obj = self.graspable_near(side)
                if obj is not None:
                    self.activate_weld(f"grasp_{side}_{obj}")
                    self.held[side] = obj
                    self.task.on_grasp(self, side, obj)
                    last = next(c for c in reversed(self.closes) if c["side"] == side)
                    last["held"] = obj
        self._grip_cmd = np.asarray(gripper_cmd, float).copy()

    def _close_event(self, side: str) -> dict:
        """A gripper starts to close: when, and where the hand is against the nearest object it
        could hold (``held`` is filled in if the grasp engages). ``offset_cm``: the pinch point
        minus the object's grasp point, forward / left / up in the base's frame; what a missed
        grasp shows (``mavp eval``'s rollouts.json, ``closes``)."""
        near, dist = self._nearest_graspable(side)
        event = {"t": round(self.time, 3), "side": side, "object": near, "held": None, "distance_cm": None,
                 "offset_cm": None}
        if near is not None:
            event["distance_cm"] = round(100 * dist, 2)
            event["offset_cm"] = self._base_frame_cm(self.pinch_pos(side) - self.grasp_point(near))
        return event

    def _release_event(self, side: str, obj: str) -> dict:
        """A gripper lets ``obj`` go: when, where its grasp point is (world, m), and, where the
        task names a point it should be let go at (``Task.release_target``), that point and the
        offset from it, forward / left / up cm in the base's frame: what a missed place shows."""
        at = self.grasp_point(obj)
        event = {"t": round(self.time, 3), "side": side, "object": obj,
                 "position_m": [round(float(v), 4) for v in at], "target": None, "target_cm": None,
                 "offset_cm": None}
        target = self.task.release_target(self, obj)
        if target is not None:
            name, point = target
            d = at - np.asarray(point, float)
            event["target"], event["target_cm"] = name, round(100 * float(np.linalg.norm(d)), 2)
            event["offset_cm"] = self._base_frame_cm(d)
        return event

    def _base_frame_cm(self, offset_world) -> list[float]:
        """A world-frame offset (x, y, z m) as forward / left / up cm in the base's frame (x, y
        rotate by -yaw; z passes through), rounded for the event records."""
        return [round(100 * float(v), 2) for v in world_to_body_velocity(offset_world, self.base_pose()[2])]

    def grasp_distance(self, side: str, obj: str) -> float:
        """Distance (m) from the pinch point to the object's grasp region: its grasp point, or
        for a box-shaped grasp site the box of the site's half-sizes around it (body axes)."""
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f"{obj}_grasp")
        d = self.pinch_pos(side) - self.data.site_xpos[sid]
        if self.model.site_type[sid] != mujoco.mjtGeom.mjGEOM_BOX:
            return float(np.linalg.norm(d))
        local = self.data.site_xmat[sid].reshape(3, 3).T @ d
        return float(np.linalg.norm(np.maximum(np.abs(local) - self.model.site_size[sid], 0.0)))

    def _nearest_graspable(self, side: str) -> tuple[str | None, float]:
        """(object, m): the object whose grasp region is nearest the pinch point, leaving out the
        one the other hand holds; (None, inf) when there is none."""
        other = self.held["left" if side == "right" else "right"]
        best, best_d = None, math.inf
        for name in self.objects:
            if name == other:
                continue
            dist = self.grasp_distance(side, name)
            if dist <= best_d:
                best, best_d = name, dist
        return best, best_d

    def graspable_near(self, side: str) -> str | None:
        """The object whose grasp region is nearest the pinch point, if within the radius."""
        best, dist = self._nearest_graspable(side)
        return best if dist <= self.params["grasp"]["radius_m"] else None

    # ------------------------------------------------------------------ task steps
    def _update_steps(self) -> None:
        """Steps succeed in order and stay done (a later step cannot count before an earlier)."""
        for k in range(len(self.task.steps)):
            if self.steps_done[k]:
                continue
            if self.task.step_done(self, k):
                self.steps_done[k] = True
            else:
                break

    @property
    def success(self) -> bool:
        return bool(self.steps_done.all())

    def close(self) -> None:
        if self.rig is not None:
            self.rig.close()
            self.rig = None

    def _classify_geoms(self) -> None:
        """geom id -> class for per-pixel ground truth: 0 static scene, 1 robot, 2 dynamic."""
        self.geom_class = np.asarray(self.model.geom_group, dtype=np.int32).clip(0, 2)
