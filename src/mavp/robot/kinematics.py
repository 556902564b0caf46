"""The robot model that mapping, localisation and odometry share: URDF forward kinematics from
the recorded joint states, camera extrinsics from the calibration, and the visual primitives
that the arm masks project.

Everything here comes from the dataset (``meta/mavp/robot.urdf`` and ``calibration.json``), as
it would on a real robot; nothing reads the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavp.data import features as F
from mavp.geometry import invert, so3_exp
from mavp.robot.cameras import PinholeCamera, RobotModelError, camera_from_calibration


@dataclass(frozen=True)
class Primitive:
    """One visual shape of a link. ``kind``: "box" (size = full extents x, y, z), "cylinder"
    (radius, length along z) or "sphere" (radius,); metres. ``link_from_geom``: (4, 4)."""

    link: str
    kind: str
    size: tuple[float, ...]
    link_from_geom: np.ndarray


@dataclass(frozen=True)
class _Joint:
    """One URDF joint as the forward kinematics uses it: parent_from_child = ``origin @
    motion(q)``; q is cfg[name], or for a mimic joint cfg[mimic[0]] * mimic[1] + mimic[2]."""

    name: str
    kind: str            # "revolute" | "continuous" | "prismatic" | "fixed"
    parent: str
    child: str
    origin: np.ndarray   # (4, 4) parent_from_joint
    axis: np.ndarray     # (3,) unit, in the joint frame
    mimic: tuple[str, float, float] | None


class _Chain:
    """Forward kinematics of a URDF tree (revolute, continuous, prismatic and fixed joints, mimic
    joints included) from its root, in numpy: the transforms of yourdfpy's scene graph at a
    fraction of its cost, which the localiser pays for every query and earlier frame."""

    def __init__(self, urdf):
        joints = []
        for j in urdf.robot.joints:
            if j.type not in ("revolute", "continuous", "prismatic", "fixed"):
                raise RobotModelError(f"joint {j.name!r}: type {j.type!r} is not supported "
                                      "(revolute, continuous, prismatic or fixed)")
            axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), float)
            norm = float(np.linalg.norm(axis))
            if j.type != "fixed" and not (np.isfinite(norm) and norm > 0):
                raise RobotModelError(f"joint {j.name!r}: axis {axis.tolist()} has no direction")
            mimic = None
            if j.mimic is not None:
                mimic = (j.mimic.joint, 1.0 if j.mimic.multiplier is None else float(j.mimic.multiplier),
                         0.0 if j.mimic.offset is None else float(j.mimic.offset))
            joints.append(_Joint(j.name, j.type, j.parent, j.child,
                                 np.eye(4) if j.origin is None else np.asarray(j.origin, float),
                                 axis / norm if norm > 0 else axis, mimic))
        children_of_joints = {j.child for j in joints}
        roots = [link.name for link in urdf.robot.links if link.name not in children_of_joints]
        if len(roots) != 1:
            raise RobotModelError(f"the URDF must be one tree with one root link, found roots {roots}")
        self.root = roots[0]
        children: dict[str, list[_Joint]] = {}
        for j in joints:
            children.setdefault(j.parent, []).append(j)
        self.order: list[_Joint] = []   # parents before children
        todo = [self.root]
        while todo:
            for j in children.get(todo.pop(), []):
                self.order.append(j)
                todo.append(j.child)
        self.links = {self.root} | {j.child for j in self.order}

    def poses(self, cfg: dict[str, float]) -> dict[str, np.ndarray]:
        """link -> root_from_link (4, 4) for every link; cfg: joint name -> position (rad, m),
        0 for a joint it does not name."""
        out = {self.root: np.eye(4)}
        for j in self.order:
            m = j.origin
            if j.kind != "fixed":
                q = cfg.get(j.name, 0.0) if j.mimic is None else \
                    cfg.get(j.mimic[0], 0.0) * j.mimic[1] + j.mimic[2]
                motion = np.eye(4)
                if j.kind == "prismatic":
                    motion[:3, 3] = q * j.axis
                else:
                    motion[:3, :3] = so3_exp(q * j.axis)
                m = m @ motion
            out[j.child] = out[j.parent] @ m
        return out


class RobotModel:
    """URDF kinematics driven by ``observation.state`` vectors (the URDF read by yourdfpy, the
    forward kinematics by ``_Chain``).

    ``state``: (18,) float, the layout of ``mavp.data.features.STATE_NAMES`` (arm joints rad,
    grippers 0 open .. 1 closed, torso lift m and yaw rad)."""

    def __init__(self, urdf_path: str | Path, calibration: dict[str, Any]):
        import yourdfpy

        self.calibration = calibration
        self._urdf_path = str(urdf_path)
        robot = calibration.get("robot") or {}
        self.base_link = robot.get("base_link", "base_link")
        joints = robot.get("state_joints")
        if not joints:
            raise RobotModelError("calibration.json has no robot.state_joints: mapping cannot "
                                  "tell which URDF joints the state vector holds")
        self._state_joints = joints
        self._gripper_travel = float(robot.get("gripper_travel_m", 0.04))
        try:
            self.urdf = yourdfpy.URDF.load(str(urdf_path), build_scene_graph=False,
                                           load_meshes=False)
        except Exception as e:  # yourdfpy raises assorted XML / value errors
            raise RobotModelError(f"{urdf_path}: not a readable URDF ({e})") from None
        names = set(self.urdf.actuated_joint_names)
        listed = (joints["left_arm"] + joints["right_arm"] + joints["torso"]
                  + [j for side in joints["grippers"].values() for j in side])
        missing = [j for j in listed if j not in names]
        if missing:
            raise RobotModelError(f"{urdf_path}: joints {missing} named in calibration.json "
                                  "robot.state_joints are not in the URDF")
        self.primitives = self._read_primitives()
        self._chain = _Chain(self.urdf)
        self._posed_links = sorted({p.link for p in self.primitives}
                                   | {c["parent_link"] for c in calibration["cameras"].values()})
        unknown = [n for n in [self.base_link, *self._posed_links] if n not in self._chain.links]
        if unknown:
            raise RobotModelError(f"{urdf_path}: links {unknown} (base, visuals or camera parents) are "
                                  f"not connected to the URDF's root link {self._chain.root!r}")

    def __reduce__(self):  # the parsed URDF does not pickle: a worker process reads the file again
        return (type(self), (self._urdf_path, self.calibration))

    @classmethod
    def from_dataset(cls, dataset) -> RobotModel:
        calibration = dataset.calibration
        if calibration is None:
            raise RobotModelError(f"{dataset.root}: no meta/mavp/calibration.json")
        urdf_name = (calibration.get("robot") or {}).get("urdf", "robot.urdf")
        path = dataset.mavp_file_path(urdf_name)
        if path is None:
            raise RobotModelError(f"{dataset.root}: no meta/mavp/{urdf_name} (robot model)")
        return cls(path, calibration)

    def camera(self, name: str) -> PinholeCamera:
        return camera_from_calibration(self.calibration, name)

    def joint_config(self, state) -> dict[str, float]:
        s = np.asarray(state, float)
        if s.shape != (F.STATE_DIM,):
            raise ValueError(f"state must have shape ({F.STATE_DIM},), got {s.shape}")
        j = self._state_joints
        cfg = dict(zip(j["left_arm"], s[F.STATE_SLICES["left_arm"]], strict=True))
        cfg.update(zip(j["right_arm"], s[F.STATE_SLICES["right_arm"]], strict=True))
        cfg.update(zip(j["torso"], s[F.STATE_SLICES["torso"]], strict=True))
        grip = s[F.STATE_SLICES["gripper"]]
        for k, side in enumerate(("left", "right")):
            for name in j["grippers"][side]:
                cfg[name] = float(np.clip(grip[k], 0.0, 1.0)) * self._gripper_travel
        return {k: float(v) for k, v in cfg.items()}

    def link_poses(self, state) -> dict[str, np.ndarray]:
        """link -> base_from_link (4, 4) for every link with visual geometry or a camera."""
        poses = self._chain.poses(self.joint_config(state))
        if self.base_link == self._chain.root:
            return {name: poses[name] for name in self._posed_links}
        base_from_root = invert(poses[self.base_link])
        return {name: base_from_root @ poses[name] for name in self._posed_links}

    def base_from_cam(self, state, camera: str, poses: dict[str, np.ndarray] | None = None):
        """(4, 4) pose of ``camera`` (OpenCV axes) in ``base_link``."""
        cam = self.camera(camera)
        poses = poses if poses is not None else self.link_poses(state)
        return poses[cam.parent_link] @ cam.link_from_cam

    def cam_from_base(self, state, camera: str) -> np.ndarray:
        return invert(self.base_from_cam(state, camera))

    def _read_primitives(self) -> list[Primitive]:
        out = []
        for link in self.urdf.robot.links:
            for vis in link.visuals:
                g = vis.geometry
                origin = np.eye(4) if vis.origin is None else np.asarray(vis.origin, float)
                if g.box is not None:
                    out.append(Primitive(link.name, "box", tuple(map(float, g.box.size)), origin))
                elif g.cylinder is not None:
                    out.append(Primitive(link.name, "cylinder",
                                         (float(g.cylinder.radius), float(g.cylinder.length)),
                                         origin))
                elif g.sphere is not None:
                    out.append(Primitive(link.name, "sphere", (float(g.sphere.radius),), origin))
                else:
                    raise RobotModelError(f"link {link.name!r}: mesh visuals are not supported "
                                          "by the arm-mask projection (use box/cylinder/sphere)")
        return out
