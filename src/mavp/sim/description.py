"""The simulated mobile manipulator, defined once and emitted as MJCF and as URDF.

The robot is modelled on the paper's platform (Sec. IV): a four-wheel omnidirectional base
commanded by planar body-frame velocity, a torso that lifts and rotates, two 7-DoF arms with
parallel grippers, a head stereo pair and one camera per wrist.

Frames: ``base_link`` sits on the floor at the centre of the base, x forward, z up (REP-103).
Every joint, link and camera below is data; ``to_urdf`` writes a URDF that a standard URDF
library (yourdfpy) reads, so that the mapping stage can project the robot into the images from
joint states exactly as it would on a real robot; ``mjcf_body`` writes the same tree for MuJoCo.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from mavp.data import features as F


@dataclass(frozen=True)
class Geom:
    """A primitive shape in its link frame. ``size``: box half-extents, cylinder (radius,
    half-length along z), sphere (radius,). ``rgba`` is the base colour; ``material`` names a
    textured material in the MuJoCo scene (URDF gets the colour)."""

    kind: str  # "box" | "cylinder" | "sphere"
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)
    material: str | None = None


@dataclass(frozen=True)
class Joint:
    name: str
    kind: str  # "revolute" | "prismatic" | "fixed"
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0


@dataclass(frozen=True)
class Link:
    name: str
    parent: str | None
    joint: Joint | None  # joint that connects the link to its parent
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)  # parent_from_link translation
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # parent_from_link rotation (URDF rpy)
    geoms: tuple[Geom, ...] = ()
    mass: float = 0.5


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera rigidly attached to ``link``. ``link_from_cam`` follows the
    OpenCV convention (x right, y down, z forward)."""

    name: str
    link: str
    pos: tuple[float, float, float]
    rpy_opencv: tuple[float, float, float]  # link_from_cam rotation, OpenCV camera axes
    fovy_deg: float
    width: int
    height: int

    def link_from_cam(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(self.rpy_opencv)
        T[:3, 3] = self.pos
        return T

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels; square pixels, principal point at the image centre
        (MuJoCo's pinhole)."""
        fy = 0.5 * self.height / math.tan(math.radians(self.fovy_deg) / 2.0)
        return fy, fy, self.width / 2.0, self.height / 2.0

    def K(self) -> np.ndarray:
        fx, fy, cx, cy = self.intrinsics()
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def rpy_matrix(rpy) -> np.ndarray:
    """URDF convention: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _quat_wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return (float(w), float(x), float(y), float(z))


# --------------------------------------------------------------------------------------
# The robot's dimensions (metres, radians)
# --------------------------------------------------------------------------------------
BASE_SIZE = (0.56, 0.46, 0.25)  # length, width, height of the base body
BASE_Z = 0.06  # ground clearance of the base body
TORSO_HEIGHT = 0.62
SHOULDER_Y = 0.21
SHOULDER_X = 0.08
UPPER_ARM = 0.32
FOREARM = 0.30
HAND = 0.13  # wrist-pitch axis to pinch point
HEAD_PITCH = math.radians(42.0)  # head looks down
STEREO_BASELINE = 0.10

ARM_LIMITS = [(-3.0, 1.6), (-1.6, 1.6), (-2.9, 2.9), (-2.6, 0.1), (-2.9, 2.9), (-2.6, 2.6), (-2.9, 2.9)]
TORSO_LIFT_RANGE = (0.0, 0.30)
TORSO_YAW_RANGE = (-1.5, 1.5)
FINGER_TRAVEL = 0.04  # each finger, fully open


def _arm_links(side: str, sign: float) -> list[Link]:
    """Seven revolute joints: shoulder pitch, roll, yaw; elbow; forearm roll; wrist pitch, roll.
    At zero the arm hangs straight down; the gripper points along -z of its link."""
    p = f"{side}_"
    arm_rgba = (0.85, 0.87, 0.9, 1.0)
    dark = (0.15, 0.15, 0.17, 1.0)
    axes = [(0, 1, 0), (1, 0, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1)]
    offsets = [(SHOULDER_X, sign * SHOULDER_Y, TORSO_HEIGHT - 0.06), (0, 0, 0), (0, 0, -0.06),
               (0, 0, -(UPPER_ARM - 0.06)), (0, 0, -0.08), (0, 0, -(FOREARM - 0.08)), (0, 0, -0.04)]
    geoms = [
        (Geom("sphere", (0.055,), rgba=dark),),
        (Geom("cylinder", (0.045, 0.035), pos=(0, 0, -0.03), rgba=arm_rgba, material=p + "arm_mat"),),
        (Geom("cylinder", (0.042, (UPPER_ARM - 0.06) / 2), pos=(0, 0, -(UPPER_ARM - 0.06) / 2),
              rgba=arm_rgba, material=p + "arm_mat"),),
        (Geom("sphere", (0.048,), rgba=dark),
         Geom("cylinder", (0.038, 0.04), pos=(0, 0, -0.04), rgba=arm_rgba, material=p + "arm_mat")),
        (Geom("cylinder", (0.036, (FOREARM - 0.08) / 2), pos=(0, 0, -(FOREARM - 0.08) / 2),
              rgba=arm_rgba, material=p + "arm_mat"),),
        (Geom("sphere", (0.038,), rgba=dark),),
        (Geom("cylinder", (0.034, 0.02), pos=(0, 0, -0.02), rgba=dark),
         Geom("box", (0.03, 0.055, 0.012), pos=(0, 0, -0.052), rgba=(0.2, 0.2, 0.22, 1.0))),
    ]
    links: list[Link] = []
    parent = "torso_link"
    for i in range(7):
        lo, hi = ARM_LIMITS[i]
        name = f"{p}link{i + 1}"
        links.append(Link(name, parent, Joint(f"{p}j{i + 1}", "revolute", axes[i], lo, hi),
                          pos=offsets[i], geoms=geoms[i], mass=1.0 if i < 4 else 0.5))
        parent = name
    # Parallel fingers slide along the hand's y axis; 0 = open (FINGER_TRAVEL apart each).
    finger_rgba = (0.1, 0.1, 0.1, 1.0)
    for k, s in (("a", 1.0), ("b", -1.0)):
        links.append(Link(
            f"{p}finger_{k}", f"{p}link7",
            Joint(f"{p}finger_{k}_joint", "prismatic", (0, -s, 0), 0.0, FINGER_TRAVEL),
            pos=(0, s * (FINGER_TRAVEL + 0.008), -0.064),
            geoms=(Geom("box", (0.012, 0.006, 0.035), pos=(0, 0, -0.03), rgba=finger_rgba),),
            mass=0.05))
    return links


def _build_links() -> list[Link]:
    L, W, H = BASE_SIZE
    base_geoms = [
        Geom("box", (L / 2, W / 2, H / 2), pos=(0, 0, BASE_Z + H / 2), rgba=(0.25, 0.27, 0.3, 1),
             material="base_mat"),
    ]
    for sx in (1, -1):
        for sy in (1, -1):
            base_geoms.append(Geom("cylinder", (0.06, 0.025), pos=(sx * 0.2, sy * 0.2, 0.06),
                                   rpy=(math.pi / 2, 0, 0), rgba=(0.05, 0.05, 0.05, 1)))
    links = [
        Link("base_link", None, None, geoms=tuple(base_geoms), mass=40.0),
        Link("torso_lift_link", "base_link",
             Joint("torso_lift", "prismatic", (0, 0, 1), *TORSO_LIFT_RANGE),
             pos=(-0.05, 0, BASE_Z + H),
             geoms=(Geom("box", (0.08, 0.08, 0.25), pos=(0, 0, 0.25), rgba=(0.3, 0.3, 0.33, 1),
                         material="torso_mat"),), mass=5.0),
        Link("torso_link", "torso_lift_link",
             Joint("torso_yaw", "revolute", (0, 0, 1), *TORSO_YAW_RANGE),
             pos=(0, 0, 0.0),
             geoms=(Geom("box", (0.09, 0.25, 0.05), pos=(0.04, 0, TORSO_HEIGHT - 0.06),
                         rgba=(0.9, 0.45, 0.1, 1), material="torso_mat"),
                    Geom("cylinder", (0.035, 0.13), pos=(0.06, 0, TORSO_HEIGHT + 0.11),
                         rgba=(0.2, 0.2, 0.2, 1))),
             mass=5.0),
        Link("head_link", "torso_link", Joint("head_fixed", "fixed"),
             pos=(0.10, 0, TORSO_HEIGHT + 0.28), rpy=(0, HEAD_PITCH, 0),
             geoms=(Geom("box", (0.05, 0.09, 0.04), rgba=(0.12, 0.12, 0.14, 1)),), mass=0.5),
    ]
    links += _arm_links("left", 1.0)
    links += _arm_links("right", -1.0)
    return links


# OpenCV camera looking along the link's +x axis: z_cam = x_link, x_cam = -y_link, y_cam = -z_link.
_LOOK_ALONG_X = (-math.pi / 2, 0.0, -math.pi / 2)


def _wrist_camera_rpy(tilt: float) -> tuple[float, float, float]:
    """OpenCV camera looking down the gripper (link -z), image x along link +y, image y along
    link +x, tilted by ``tilt`` about its own x axis towards the fingers."""
    from scipy.spatial.transform import Rotation

    R0 = rpy_matrix((math.pi, 0.0, math.pi / 2))
    c, s = math.cos(tilt), math.sin(tilt)
    R = R0 @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    yaw, pitch, roll = Rotation.from_matrix(R).as_euler("ZYX")
    return (float(roll), float(pitch), float(yaw))


@dataclass(frozen=True)
class RobotDescription:
    links: tuple[Link, ...] = field(default_factory=lambda: tuple(_build_links()))

    def cameras(self, head_size=(320, 240), wrist_size=(128, 96)) -> dict[str, CameraSpec]:
        hw, hh = head_size
        ww, wh = wrist_size
        b = STEREO_BASELINE / 2
        return {
            F.HEAD_LEFT: CameraSpec(F.HEAD_LEFT, "head_link", (0.05, b, 0.0), _LOOK_ALONG_X, 62.0, hw, hh),
            F.HEAD_RIGHT: CameraSpec(F.HEAD_RIGHT, "head_link", (0.05, -b, 0.0), _LOOK_ALONG_X, 62.0, hw, hh),
            F.WRIST_LEFT: CameraSpec(F.WRIST_LEFT, "left_link7", (0.045, 0.0, -0.03),
                                     _wrist_camera_rpy(0.55), 75.0, ww, wh),
            F.WRIST_RIGHT: CameraSpec(F.WRIST_RIGHT, "right_link7", (0.045, 0.0, -0.03),
                                      _wrist_camera_rpy(0.55), 75.0, ww, wh),
        }

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(f"robot has no link {name!r}")

    def joint_names(self, kind: str | None = None) -> list[str]:
        return [l.joint.name for l in self.links
                if l.joint is not None and l.joint.kind != "fixed" and (kind is None or l.joint.kind == kind)]

    @staticmethod
    def arm_joint_names(side: str) -> list[str]:
        return [f"{side}_j{i}" for i in range(1, F.ARM_JOINTS + 1)]

    # ---------------------------------------------------------------- URDF
    def to_urdf(self, name: str = "mavp_mobile_manipulator") -> str:
        robot = ET.Element("robot", name=name)
        for link in self.links:
            le = ET.SubElement(robot, "link", name=link.name)
            inertial = ET.SubElement(le, "inertial")
            ET.SubElement(inertial, "mass", value=f"{link.mass:g}")
            ET.SubElement(inertial, "inertia", ixx="0.01", iyy="0.01", izz="0.01", ixy="0", ixz="0", iyz="0")
            for g in link.geoms:
                vis = ET.SubElement(le, "visual")
                ET.SubElement(vis, "origin", xyz=_fmt(g.pos), rpy=_fmt(g.rpy))
                geo = ET.SubElement(vis, "geometry")
                if g.kind == "box":
                    ET.SubElement(geo, "box", size=_fmt([2 * s for s in g.size]))
                elif g.kind == "cylinder":
                    ET.SubElement(geo, "cylinder", radius=f"{g.size[0]:g}", length=f"{2 * g.size[1]:g}")
                elif g.kind == "sphere":
                    ET.SubElement(geo, "sphere", radius=f"{g.size[0]:g}")
                mat = ET.SubElement(vis, "material", name=f"{link.name}_c{len(le)}")
                ET.SubElement(mat, "color", rgba=_fmt(g.rgba))
            if link.joint is None:
                continue
            j = link.joint
            je = ET.SubElement(robot, "joint", name=j.name, type=j.kind)
            ET.SubElement(je, "parent", link=link.parent)
            ET.SubElement(je, "child", link=link.name)
            ET.SubElement(je, "origin", xyz=_fmt(link.pos), rpy=_fmt(link.rpy))
            if j.kind != "fixed":
                ET.SubElement(je, "axis", xyz=_fmt(j.axis))
                ET.SubElement(je, "limit", lower=f"{j.lower:g}", upper=f"{j.upper:g}", effort="100", velocity="2")
        ET.indent(robot)
        return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"

    # ---------------------------------------------------------------- MJCF
    def mjcf_body(self, parent: ET.Element, cameras: dict[str, CameraSpec]) -> ET.Element:
        """Append the robot's body tree (from ``base_link`` down) under ``parent``. The caller
        adds the planar base joints to the returned base body."""
        bodies: dict[str, ET.Element] = {}
        for link in self.links:
            host = parent if link.parent is None else bodies[link.parent]
            attrs = {"name": link.name, "pos": _fmt(link.pos)}
            if link.rpy != (0.0, 0.0, 0.0):
                attrs["quat"] = _fmt(_quat_wxyz(rpy_matrix(link.rpy)))
            if link.parent is not None:
                attrs["gravcomp"] = "1"
            body = ET.SubElement(host, "body", attrs)
            bodies[link.name] = body
            ET.SubElement(body, "inertial", pos="0 0 0", mass=f"{link.mass:g}", diaginertia="0.01 0.01 0.01")
            j = link.joint
            if j is not None and j.kind != "fixed":
                jt = "hinge" if j.kind == "revolute" else "slide"
                ET.SubElement(body, "joint", name=j.name, type=jt, axis=_fmt(j.axis),
                              range=f"{j.lower:g} {j.upper:g}", limited="true",
                              armature="0.05" if jt == "hinge" else "0.02", damping="2.0")
            for k, g in enumerate(link.geoms):
                ga = {"name": f"{link.name}_g{k}", "type": g.kind, "pos": _fmt(g.pos),
                      "contype": "0", "conaffinity": "0", "group": "1", "mass": "0"}
                if g.kind == "box":
                    ga["size"] = _fmt(g.size)
                elif g.kind == "cylinder":
                    ga["size"] = _fmt(g.size)
                else:
                    ga["size"] = f"{g.size[0]:g}"
                if g.rpy != (0.0, 0.0, 0.0):
                    ga["quat"] = _fmt(_quat_wxyz(rpy_matrix(g.rpy)))
                if g.material:
                    ga["material"] = g.material
                else:
                    ga["rgba"] = _fmt(g.rgba)
                ET.SubElement(body, "geom", ga)
        for cam in cameras.values():
            # MuJoCo cameras look along -z with y up: R_mujoco = R_opencv @ diag(1, -1, -1).
            R = rpy_matrix(cam.rpy_opencv) @ np.diag([1.0, -1.0, -1.0])
            ET.SubElement(bodies[cam.link], "camera", name=cam.name, pos=_fmt(cam.pos),
                          quat=_fmt(_quat_wxyz(R)), fovy=f"{cam.fovy_deg:g}")
        for side in ("left", "right"):
            ET.SubElement(bodies[f"{side}_link7"], "site", name=f"{side}_pinch",
                          pos=f"0 0 {-HAND + 0.04:g}", size="0.01", rgba="1 0 0 0", group="4")
        return bodies["base_link"]


def _fmt(v) -> str:
    return " ".join(f"{float(x):.10g}" for x in v)
