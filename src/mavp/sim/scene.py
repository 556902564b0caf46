"""Builds a task's MuJoCo scene: a textured room, furniture, task objects and the robot.

Scenes are static across the episodes of a task (they share one map); what varies per episode
(the robot's start pose, small object offsets, light, exposure) is set at reset time. A task
describes its furniture and objects through the ``SceneBuilder`` methods; physics never depends
on the order in which they are added.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco

from mavp.robot.description import FINGER_TRAVEL, RobotDescription, _fmt
from mavp.sim.textures import procedural_texture, stripe_texture

# geom groups: 0 static scene, 1 robot, 2 dynamic objects (visible); 4 invisible helpers
GROUP_STATIC, GROUP_ROBOT, GROUP_DYNAMIC = 0, 1, 2


@dataclass
class ObjectInfo:
    """A graspable or movable object. ``grasp_offset``: the grasp point in the body frame."""

    name: str
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    free: bool = True  # has a free joint (else moves through a slide/hinge joint, e.g. a drawer)


@dataclass
class SceneBuilder:
    texture_seed: int = 7
    texture_size: int = 256
    root: ET.Element = field(default_factory=lambda: ET.Element("mujoco", model="mavp_scene"))
    assets_png: dict[str, bytes] = field(default_factory=dict)
    objects: dict[str, ObjectInfo] = field(default_factory=dict)
    receptacle_welds: list[tuple[str, str]] = field(default_factory=list)
    _n_tex: int = 0

    def __post_init__(self):
        ET.SubElement(self.root, "compiler", angle="radian", autolimits="true")
        ET.SubElement(self.root, "option", timestep="0.002", integrator="implicitfast", cone="elliptic")
        vis = ET.SubElement(self.root, "visual")
        ET.SubElement(vis, "headlight", ambient="0.35 0.35 0.35", diffuse="0.35 0.35 0.35", specular="0 0 0")
        ET.SubElement(vis, "quality", shadowsize="1024")
        ET.SubElement(vis, "global", offwidth="640", offheight="480")
        self.asset = ET.SubElement(self.root, "asset")
        self.world = ET.SubElement(self.root, "worldbody")
        self.equality = ET.SubElement(self.root, "equality")
        self.contact = ET.SubElement(self.root, "contact")
        self.actuator = ET.SubElement(self.root, "actuator")

    # ------------------------------------------------------------------ materials
    def material(self, name: str, base_rgb=(150, 140, 125), contrast: float = 1.0, size: int | None = None,
                 repeat=(1.0, 1.0), shapes: int = 40, stripes: bool = False) -> str:
        """A unique procedural texture (seeded by the scene's texture seed and a counter)."""
        self._n_tex += 1
        fname = f"{name}.png"
        if stripes:
            png = stripe_texture(self.texture_seed * 1000 + self._n_tex, 128)
        else:
            png = procedural_texture(self.texture_seed * 1000 + self._n_tex, size or self.texture_size,
                                     tuple(base_rgb), contrast, shapes)
        self.assets_png[fname] = png
        ET.SubElement(self.asset, "texture", name=f"tex_{name}", type="2d", file=fname)
        ET.SubElement(self.asset, "material", name=name, texture=f"tex_{name}", texrepeat=_fmt(repeat),
                      texuniform="false", specular="0.1", shininess="0.1")
        return name

    # ------------------------------------------------------------------ static scene
    def room(self, x_range=(-2.0, 4.5), y_range=(-2.5, 3.5), height=2.6) -> None:
        x0, x1 = x_range
        y0, y1 = y_range
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        floor = self.material("floor", (120, 110, 95), 1.2, size=512, shapes=150)
        ET.SubElement(self.world, "geom", name="floor", type="plane", pos=f"{cx} {cy} 0",
                      size=f"{(x1 - x0) / 2} {(y1 - y0) / 2} 0.1", material=floor, group="0")
        walls = [("wall_n", (cx, y1 + 0.05), ((x1 - x0) / 2, 0.05)), ("wall_s", (cx, y0 - 0.05), ((x1 - x0) / 2, 0.05)),
                 ("wall_e", (x1 + 0.05, cy), (0.05, (y1 - y0) / 2)), ("wall_w", (x0 - 0.05, cy), (0.05, (y1 - y0) / 2))]
        palettes = [(170, 165, 150), (140, 160, 170), (175, 150, 130), (150, 170, 140)]
        for (name, (px, py), (sx, sy)), pal in zip(walls, palettes, strict=True):
            mat = self.material(name, pal, 1.4, size=512, shapes=220)
            ET.SubElement(self.world, "geom", name=name, type="box", pos=f"{px} {py} {height / 2}",
                          size=f"{sx} {sy} {height / 2}", material=mat, group="0")
        ET.SubElement(self.world, "light", name="sun", directional="true", pos=f"{cx} {cy} 5",
                      dir="0.3 0.2 -1", diffuse="0.55 0.55 0.55", specular="0.1 0.1 0.1", castshadow="false")
        ET.SubElement(self.world, "light", name="lamp", pos=f"{cx} {cy} {height - 0.2}", dir="0 0 -1",
                      diffuse="0.35 0.35 0.32", specular="0 0 0", castshadow="false", attenuation="1 0 0")

    def box(self, name: str, pos, size, material: str | None = None, rgba=None, group: int = GROUP_STATIC,
            parent: ET.Element | None = None, contact: bool = True, euler=None) -> ET.Element:
        attrs = {"name": name, "type": "box", "pos": _fmt(pos), "size": _fmt(size), "group": str(group)}
        if material:
            attrs["material"] = material
        elif rgba is not None:
            attrs["rgba"] = _fmt(rgba)
        if euler is not None:
            attrs["euler"] = _fmt(euler)
        if not contact:
            attrs["contype"] = "0"
            attrs["conaffinity"] = "0"
        return ET.SubElement(parent if parent is not None else self.world, "geom", attrs)

    def table(self, name: str, center_xy, size_xy=(0.6, 0.8), height=0.72, yaw=0.0) -> float:
        """A textured table; returns the height of its top surface."""
        top = self.material(f"{name}_top", (160, 120, 80), 1.0, shapes=60)
        body = ET.SubElement(self.world, "body", name=name, pos=f"{center_xy[0]} {center_xy[1]} 0",
                             euler=f"0 0 {yaw}")
        sx, sy = size_xy[0] / 2, size_xy[1] / 2
        self.box(f"{name}_top", (0, 0, height - 0.02), (sx, sy, 0.02), material=top, parent=body)
        legmat = self.material(f"{name}_leg", (70, 70, 75), 0.6, shapes=10)
        for i, (lx, ly) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
            self.box(f"{name}_leg{i}", (lx * (sx - 0.04), ly * (sy - 0.04), (height - 0.04) / 2),
                     (0.025, 0.025, (height - 0.04) / 2), material=legmat, parent=body)
        return height

    def open_box(self, name: str, center, inner_half=(0.13, 0.09), height=0.08, wall=0.01, yaw=0.0,
                 parent: ET.Element | None = None, rgb=(60, 110, 170)) -> ET.Element:
        """An open-topped container (static unless ``parent`` is a moving body): floor and four
        walls; ``center`` is the centre of its floor's top surface."""
        mat = self.material(f"{name}_mat", rgb, 0.9, shapes=30)
        body = ET.SubElement(parent if parent is not None else self.world, "body", name=name,
                             pos=_fmt(center), euler=f"0 0 {yaw}")
        ix, iy = inner_half
        self.box(f"{name}_floor", (0, 0, -wall / 2), (ix + wall, iy + wall, wall / 2), material=mat, parent=body)
        for k, (px, py, sx, sy) in enumerate(((ix + wall / 2, 0, wall / 2, iy + wall), (-ix - wall / 2, 0, wall / 2, iy + wall),
                                              (0, iy + wall / 2, ix, wall / 2), (0, -iy - wall / 2, ix, wall / 2))):
            self.box(f"{name}_wall{k}", (px, py, height / 2), (sx, sy, height / 2), material=mat, parent=body)
        return body

    def clutter(self, items) -> None:
        """Static textured boxes (shelves, crates, cabinets) that give the map structure.
        ``items``: iterable of (name, (x, y), (sx, sy, sz) half sizes, yaw)."""
        for i, (name, (x, y), (sx, sy, sz), yaw) in enumerate(items):
            mat = self.material(name, (100 + 20 * (i % 5), 120 + 15 * (i % 3), 140 - 10 * (i % 4)), 1.3, shapes=80)
            self.box(name, (x, y, sz), (sx, sy, sz), material=mat, euler=(0, 0, yaw))

    # ------------------------------------------------------------------ dynamic objects
    def free_object(self, name: str, pos, geoms: list[dict], grasp_offset=(0.0, 0.0, 0.0),
                    mass: float = 0.1, euler=(0.0, 0.0, 0.0)) -> ET.Element:
        """A movable object with a free joint. ``geoms``: dicts of MJCF geom attributes."""
        body = ET.SubElement(self.world, "body", name=name, pos=_fmt(pos), euler=_fmt(euler))
        ET.SubElement(body, "freejoint", name=f"{name}_free")
        ET.SubElement(body, "inertial", pos="0 0 0", mass=f"{mass:g}", diaginertia="0.0002 0.0002 0.0002")
        for k, g in enumerate(geoms):
            attrs = {"name": f"{name}_g{k}", "group": str(GROUP_DYNAMIC), "friction": "1.0 0.01 0.001",
                     "condim": "4", "solref": "0.01 1", "mass": "0"}
            attrs.update({key: (_fmt(v) if isinstance(v, tuple | list) else str(v)) for key, v in g.items()})
            ET.SubElement(body, "geom", attrs)
        ET.SubElement(body, "site", name=f"{name}_grasp", pos=_fmt(grasp_offset), size="0.005", rgba="0 1 0 0", group="4")
        self.objects[name] = ObjectInfo(name, tuple(grasp_offset), free=True)
        return body

    def jointed_object(self, name: str, body: ET.Element, grasp_offset) -> None:
        """Register a body with its own (slide or hinge) joint as graspable (drawer, lid)."""
        ET.SubElement(body, "site", name=f"{name}_grasp", pos=_fmt(grasp_offset), size="0.005", rgba="0 1 0 0", group="4")
        self.objects[name] = ObjectInfo(name, tuple(grasp_offset), free=False)

    def weld(self, name: str, body1: str, body2: str, active: bool = False) -> None:
        ET.SubElement(self.equality, "weld", name=name, body1=body1, body2=body2, active=str(active).lower(),
                      solref="0.02 1")

    def exclude(self, body1: str, body2: str) -> None:
        ET.SubElement(self.contact, "exclude", body1=body1, body2=body2)

    # ------------------------------------------------------------------ robot
    def robot(self, robot: RobotDescription, cameras) -> None:
        for side in ("left", "right"):
            self.material(f"{side}_arm_mat", stripes=True)
        self.material("base_mat", (60, 65, 75), 0.8, shapes=30)
        self.material("torso_mat", (200, 110, 40), 0.6, shapes=20)
        mount = ET.SubElement(self.world, "body", name="base_mount", pos="0 0 0")
        ET.SubElement(mount, "joint", name="base_x", type="slide", axis="1 0 0", damping="0", armature="1")
        ET.SubElement(mount, "joint", name="base_y", type="slide", axis="0 1 0", damping="0", armature="1")
        ET.SubElement(mount, "joint", name="base_yaw", type="hinge", axis="0 0 1", damping="0", armature="1")
        ET.SubElement(mount, "inertial", pos="0 0 0.2", mass="40", diaginertia="2 2 2")
        robot.mjcf_body(mount, cameras)
        pos = {"kp": "4000", "kv": "400"}
        ET.SubElement(self.actuator, "position", name="torso_lift", joint="torso_lift", **pos, forcerange="-2000 2000")
        ET.SubElement(self.actuator, "position", name="torso_yaw", joint="torso_yaw", kp="800", kv="80")
        for side in ("left", "right"):
            for i in range(1, 8):
                kp = 400 if i <= 4 else 150
                ET.SubElement(self.actuator, "position", name=f"{side}_j{i}", joint=f"{side}_j{i}",
                              kp=str(kp), kv=str(kp // 10))
            for k in ("a", "b"):
                ET.SubElement(self.actuator, "position", name=f"{side}_finger_{k}", joint=f"{side}_finger_{k}_joint",
                              kp="300", kv="10", ctrlrange=f"0 {FINGER_TRAVEL}")

    def compile(self) -> mujoco.MjModel:
        xml = ET.tostring(self.root, encoding="unicode")
        try:
            return mujoco.MjModel.from_xml_string(xml, assets=dict(self.assets_png))
        except ValueError as exc:
            raise RuntimeError(f"the simulated scene does not compile: {exc}") from None

    def xml(self) -> str:
        ET.indent(self.root)
        return ET.tostring(self.root, encoding="unicode")


def grasp_welds(builder: SceneBuilder, graspable: list[str]) -> None:
    """One inactive weld per (gripper, object) pair; the simulator activates it on a grasp."""
    for side in ("left", "right"):
        for obj in graspable:
            builder.weld(f"grasp_{side}_{obj}", f"{side}_link7", obj)


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
