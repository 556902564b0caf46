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

from mavp.sim.description import FINGER_TRAVEL, RobotDescription, _fmt
from mavp.sim.textures import procedural_texture, stripe_texture

# geom groups: 0 static scene, 1 robot, 2 dynamic objects (visible); 4 invisible helpers
GROUP_STATIC, GROUP_ROBOT, GROUP_DYNAMIC = 0, 1, 2


@dataclass
class ObjectInfo:
    """A graspable or movable object. ``grasp_offset``: the grasp point in the body frame;
    ``grasp_extent``: half-lengths (m, body axes) of the region around it where a closing gripper
    takes hold — zero for a point (a peg's head), a stretch along a long object's axis (a block
    can be gripped anywhere along its free half); the grasp radius is added around that region."""

    name: str
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    free: bool = True  # has a free joint (else moves through a slide/hinge joint, e.g. a drawer)


@dataclass(frozen=True)
class DrawerInfo:
    """A drawer built by ``SceneBuilder.drawer_cabinet``. ``name``: the sliding body, also the
    graspable object (grasp point: its knob). ``joint`` slides it out along the cabinet's +x,
    from 0 (closed) to ``travel`` (m, open). ``inner_center``, ``inner_half``: the interior
    (drawer frame, m)."""

    name: str
    joint: str
    travel: float
    inner_center: tuple[float, float, float]
    inner_half: tuple[float, float, float]


@dataclass(frozen=True)
class LidInfo:
    """A lidded box built by ``SceneBuilder.lidded_box``. ``name``: the lid body, also the
    graspable object (grasp point: its handle); ``joint``: its hinge along the box's back edge,
    0 (shut) to ``open_limit`` (rad). ``inner_center``, ``inner_half``: the interior (box frame);
    ``hinge``: a point on the hinge axis (box frame), the lid frame's origin; ``handle``: the
    handle's grasp point (lid frame)."""

    box: str
    name: str
    joint: str
    open_limit: float
    inner_center: tuple[float, float, float]
    inner_half: tuple[float, float, float]
    hinge: tuple[float, float, float]
    handle: tuple[float, float, float]


@dataclass(frozen=True)
class ConveyorInfo:
    """A belt built by ``SceneBuilder.conveyor``. Local x is the direction of travel; the belt
    surface is at height ``surface_z`` over ``|x| <= length / 2``, ``|y| <= width / 2``.
    ``slats``: the mocap bodies that form the moving belt surface, ``pitch`` (m) apart."""

    name: str
    center: tuple[float, float]
    yaw: float
    length: float
    width: float
    surface_z: float
    slats: tuple[str, ...]
    pitch: float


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
        for k, (px, py, sx, sy) in enumerate(((ix + wall / 2, 0, wall / 2, iy + wall),
                                              (-ix - wall / 2, 0, wall / 2, iy + wall),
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
                    mass: float = 0.1, euler=(0.0, 0.0, 0.0), grasp_extent=(0.0, 0.0, 0.0)) -> ET.Element:
        """A movable object with a free joint. ``geoms``: dicts of MJCF geom attributes;
        ``grasp_extent``: see ``ObjectInfo`` (stored as the size of a box-shaped grasp site)."""
        body = ET.SubElement(self.world, "body", name=name, pos=_fmt(pos), euler=_fmt(euler))
        ET.SubElement(body, "freejoint", name=f"{name}_free")
        ET.SubElement(body, "inertial", pos="0 0 0", mass=f"{mass:g}", diaginertia="0.0002 0.0002 0.0002")
        for k, g in enumerate(geoms):
            attrs = {"name": f"{name}_g{k}", "group": str(GROUP_DYNAMIC), "friction": "1.0 0.01 0.001",
                     "condim": "4", "solref": "0.01 1", "mass": "0"}
            attrs.update({key: (_fmt(v) if isinstance(v, tuple | list) else str(v)) for key, v in g.items()})
            ET.SubElement(body, "geom", attrs)
        if any(e > 0 for e in grasp_extent):
            ET.SubElement(body, "site", name=f"{name}_grasp", type="box", pos=_fmt(grasp_offset),
                          size=_fmt(tuple(max(float(e), 1e-4) for e in grasp_extent)), rgba="0 1 0 0", group="4")
        else:
            ET.SubElement(body, "site", name=f"{name}_grasp", pos=_fmt(grasp_offset), size="0.005",
                          rgba="0 1 0 0", group="4")
        self.objects[name] = ObjectInfo(name, tuple(grasp_offset), free=True)
        return body

    def jointed_object(self, name: str, body: ET.Element, grasp_offset) -> None:
        """Register a body with its own (slide or hinge) joint as graspable (drawer, lid)."""
        ET.SubElement(body, "site", name=f"{name}_grasp", pos=_fmt(grasp_offset), size="0.005",
                      rgba="0 1 0 0", group="4")
        self.objects[name] = ObjectInfo(name, tuple(grasp_offset), free=False)

    def weld(self, name: str, body1: str, body2: str, active: bool = False) -> None:
        ET.SubElement(self.equality, "weld", name=name, body1=body1, body2=body2, active=str(active).lower(),
                      solref="0.02 1")

    def exclude(self, body1: str, body2: str) -> None:
        ET.SubElement(self.contact, "exclude", body1=body1, body2=body2)

    # ------------------------------------------------------------------ furniture with moving parts
    def _furniture_body(self, name: str, center_xy, yaw: float) -> ET.Element:
        return ET.SubElement(self.world, "body", name=name, pos=f"{center_xy[0]} {center_xy[1]} 0",
                             euler=f"0 0 {yaw}")

    def drawer_cabinet(self, name: str, center_xy, yaw: float = 0.0, size=(0.40, 0.70, 0.70),
                       drawer=(0.34, 0.40, 0.09), travel: float = 0.22, rgb=(120, 130, 110),
                       front_rgb=(180, 70, 60)) -> DrawerInfo:
        """A cabinet (``size``: depth, width, height, m) with one drawer (``drawer``: length,
        width, wall height) in a slot under its top, sliding out of the front face (local +x).
        The knob on the drawer front takes a top grasp. The slide is damped and has dry
        friction, so a released drawer stays put; the drawer clears the carcass by a few mm."""
        D, W, H = size
        Ld, Wd, Hd = drawer
        top_t, slot_h = 0.03, Hd + 0.04
        z_slot = H - top_t - slot_h
        mat = self.material(f"{name}_mat", rgb, 1.2, shapes=70)
        cab = self._furniture_body(name, center_xy, yaw)
        self.box(f"{name}_top", (0, 0, H - top_t / 2), (D / 2, W / 2, top_t / 2), material=mat,
                 parent=cab)
        self.box(f"{name}_lower", (0, 0, z_slot / 2), (D / 2, W / 2, z_slot / 2), material=mat,
                 parent=cab)
        zc = z_slot + slot_h / 2
        for k, sy in enumerate((1, -1)):
            self.box(f"{name}_side{k}", (0, sy * (W / 2 - 0.01), zc), (D / 2, 0.01, slot_h / 2),
                     material=mat, parent=cab)
        self.box(f"{name}_back", (-D / 2 + 0.01, 0, zc), (0.01, W / 2 - 0.02, slot_h / 2),
                 material=mat, parent=cab)
        dname = f"{name}_drawer"
        dmat = self.material(f"{dname}_mat", front_rgb, 0.8, shapes=30)
        drawer_pos = (D / 2 - Ld / 2 + 0.003, 0, z_slot + 0.006)
        drw = ET.SubElement(cab, "body", name=dname, pos=_fmt(drawer_pos))
        ET.SubElement(drw, "joint", name=f"{dname}_slide", type="slide", axis="1 0 0",
                      range=f"0 {travel}", damping="6", frictionloss="2", armature="0.2")
        ET.SubElement(drw, "inertial", pos="0 0 0.03", mass="1", diaginertia="0.02 0.02 0.02")
        t = 0.005
        parts = [((0, 0, t), (Ld / 2, Wd / 2, t)),
                 ((0, Wd / 2 - t, Hd / 2), (Ld / 2, t, Hd / 2)),
                 ((0, -Wd / 2 + t, Hd / 2), (Ld / 2, t, Hd / 2)),
                 ((-Ld / 2 + t, 0, Hd / 2), (t, Wd / 2 - 2 * t, Hd / 2)),
                 ((Ld / 2 - t, 0, Hd / 2), (t, Wd / 2 - 2 * t, Hd / 2)),
                 ((Ld / 2 + 0.008, 0, slot_h / 2 - 0.008),
                  (0.008, W / 2 - 0.015, slot_h / 2 + 0.004))]
        for k, (p, sz) in enumerate(parts):
            self.box(f"{dname}_g{k}", p, sz, material=dmat, group=GROUP_DYNAMIC, parent=drw)
        knob = (Ld / 2 + 0.036, 0.0, slot_h / 2 - 0.008)
        self.box(f"{dname}_knob", knob, (0.02, 0.015, 0.012), rgba=(0.15, 0.15, 0.17, 1),
                 group=GROUP_DYNAMIC, parent=drw, contact=False)
        self.jointed_object(dname, drw, knob)
        self.exclude(name, dname)
        return DrawerInfo(dname, f"{dname}_slide", travel, (0.0, 0.0, Hd / 2 + t),
                          (Ld / 2 - 2 * t, Wd / 2 - 2 * t, Hd / 2 - t))

    def lidded_box(self, name: str, center, inner_half=(0.09, 0.12), height=0.10, wall=0.01,
                   yaw: float = 0.0, open_limit_deg: float = 100.0, rgb=(70, 120, 160),
                   lid_rgb=(200, 170, 60)) -> LidInfo:
        """An ``open_box`` with a lid hinged along its back edge (local -x). The lid opens
        upwards and, past vertical, rests open against its limit; its handle, on the front edge
        (local +x), takes a top grasp."""
        box = self.open_box(name, center, inner_half, height, wall, yaw=yaw, rgb=rgb)
        ix, iy = inner_half
        depth = 2 * (ix + wall)
        lname = f"{name}_lid"
        lmat = self.material(f"{lname}_mat", lid_rgb, 0.9, shapes=30)
        hinge = (-(ix + wall), 0.0, height)
        lid = ET.SubElement(box, "body", name=lname, pos=_fmt(hinge))
        ET.SubElement(lid, "joint", name=f"{name}_hinge", type="hinge", axis="0 -1 0",
                      range=f"0 {math.radians(open_limit_deg):.6g}", damping="0.15",
                      armature="0.01")
        ET.SubElement(lid, "inertial", pos=_fmt((depth / 2, 0, 0.006)), mass="0.2",
                      diaginertia="0.002 0.002 0.003")
        plate = (depth / 2 + 0.004, iy + wall + 0.004, 0.006)
        self.box(f"{lname}_plate", (depth / 2, 0, 0.007), plate, material=lmat,
                 group=GROUP_DYNAMIC, parent=lid)
        handle = (depth - 0.02, 0.0, 0.025)
        self.box(f"{lname}_handle", handle, (0.012, 0.03, 0.012), rgba=(0.15, 0.15, 0.17, 1),
                 group=GROUP_DYNAMIC, parent=lid, contact=False)
        self.jointed_object(lname, lid, handle)
        self.exclude(name, lname)
        return LidInfo(name, lname, f"{name}_hinge", math.radians(open_limit_deg),
                       (0.0, 0.0, height / 2), (ix, iy, height / 2), hinge, handle)

    def rack(self, name: str, center_xy, yaw: float = 0.0, hook_height: float = 1.0,
             arm_length: float = 0.32, rgb=(90, 90, 100)) -> tuple[float, float, float]:
        """A floor-standing rack: a post with an arm along local +x that ends in an upturned tip.
        Returns the hook point (world, m): where the handle bar of a hung bag rests."""
        mat = self.material(f"{name}_mat", rgb, 0.9, shapes=20)
        body = self._furniture_body(name, center_xy, yaw)
        self.box(f"{name}_foot", (0, 0, 0.015), (0.22, 0.22, 0.015), material=mat, parent=body)
        hp = (hook_height + 0.1) / 2
        self.box(f"{name}_post", (0, 0, hp), (0.02, 0.02, hp), material=mat, parent=body)
        arm_z = hook_height - 0.016
        self.box(f"{name}_arm", (arm_length / 2, 0, arm_z), (arm_length / 2, 0.012, 0.01),
                 material=mat, parent=body)
        self.box(f"{name}_tip", (arm_length - 0.008, 0, arm_z + 0.03), (0.008, 0.012, 0.02),
                 material=mat, parent=body)
        hx = arm_length - 0.07
        return (center_xy[0] + math.cos(yaw) * hx, center_xy[1] + math.sin(yaw) * hx, hook_height)

    def bag(self, name: str, pos, yaw: float = 0.0, inner_half=(0.12, 0.075), height=0.13,
            handle_height=0.10, wall=0.008, rgb=(160, 60, 120), mass: float = 0.15) -> ET.Element:
        """A tote bag (free object, ``pos``: centre of its bottom): an open box with an arched
        handle over its long axis (local x). The handle is visual only (objects drop past it);
        the grasp point is the middle of its bar."""
        mat = self.material(f"{name}_mat", rgb, 1.0, shapes=40)
        ix, iy = inner_half
        g = [dict(type="box", pos=(0, 0, wall / 2), size=(ix + wall, iy + wall, wall / 2),
                  material=mat)]
        for px, py, sx, sy in ((ix + wall / 2, 0, wall / 2, iy + wall),
                               (-ix - wall / 2, 0, wall / 2, iy + wall),
                               (0, iy + wall / 2, ix, wall / 2), (0, -iy - wall / 2, ix, wall / 2)):
            g.append(dict(type="box", pos=(px, py, height / 2), size=(sx, sy, height / 2),
                          material=mat))
        strap = dict(type="box", rgba=(0.25, 0.12, 0.1, 1), contype=0, conaffinity=0)
        for sx in (1, -1):
            g.append(dict(pos=(sx * (ix + wall / 2), 0, height + handle_height / 2),
                          size=(0.004, 0.01, handle_height / 2), **strap))
        g.append(dict(pos=(0, 0, height + handle_height), size=(ix + wall, 0.01, 0.006), **strap))
        return self.free_object(name, pos, g, grasp_offset=(0.0, 0.0, height + handle_height),
                                mass=mass, euler=(0.0, 0.0, yaw))

    def conveyor(self, name: str, center_xy, yaw: float = 0.0, length: float = 2.4,
                 width: float = 0.34, height: float = 0.72, pitch: float = 0.06) -> ConveyorInfo:
        """A belt conveyor running along local +x: a static frame (bed, rails, legs, end hoods)
        and a belt surface of slats (mocap bodies in the dynamic group, without contacts) that
        the task moves, together with the objects on the belt."""
        fmat = self.material(f"{name}_frame", (80, 95, 110), 1.0, shapes=30)
        body = self._furniture_body(name, center_xy, yaw)
        L, Wb = length, width
        self.box(f"{name}_bed", (0, 0, height - 0.03), (L / 2, Wb / 2, 0.02),
                 rgba=(0.12, 0.12, 0.13, 1), parent=body)
        leg_h = (height - 0.05) / 2
        for k, sy in enumerate((1, -1)):
            self.box(f"{name}_rail{k}", (0, sy * (Wb / 2 + 0.015), height - 0.02),
                     (L / 2, 0.015, 0.035), material=fmat, parent=body)
            for j, sx in enumerate((-1, 0, 1)):
                self.box(f"{name}_leg{k}{j}", (sx * (L / 2 - 0.08), sy * (Wb / 2 - 0.02), leg_h),
                         (0.025, 0.025, leg_h), material=fmat, parent=body)
        for k, sx in enumerate((1, -1)):
            self.box(f"{name}_hood{k}", (sx * (L / 2 + 0.06), 0, height + 0.02),
                     (0.09, Wb / 2 + 0.03, 0.07), material=fmat, parent=body)
        mats = [self.material(f"{name}_slat{k}", rgb, 0.7, shapes=8)
                for k, rgb in enumerate(((35, 37, 42), (105, 110, 98)))]
        slats = []
        c, s = math.cos(yaw), math.sin(yaw)
        for i in range(int(round(L / pitch))):
            xi = -L / 2 + (i + 0.5) * pitch
            sname = f"{name}_slat_{i}"
            pos = (center_xy[0] + c * xi, center_xy[1] + s * xi, height - 0.004)
            sb = ET.SubElement(self.world, "body", name=sname, mocap="true", pos=_fmt(pos),
                               euler=f"0 0 {yaw}")
            self.box(f"{sname}_g", (0, 0, 0), (pitch * 0.45, Wb / 2, 0.004), material=mats[i % 2],
                     group=GROUP_DYNAMIC, parent=sb, contact=False)
            slats.append(sname)
        return ConveyorInfo(name, tuple(center_xy), yaw, L, Wb, height, tuple(slats), pitch)

    def mocap_box(self, name: str, pos, size, rgb=(150, 150, 150), yaw: float = 0.0) -> str:
        """A textured box on a mocap body (moved by the task, e.g. items riding a belt): dynamic
        group, no contacts. Returns the body name."""
        mat = self.material(f"{name}_mat", rgb, 0.6, shapes=8)
        body = ET.SubElement(self.world, "body", name=name, mocap="true", pos=_fmt(pos),
                             euler=f"0 0 {yaw}")
        self.box(f"{name}_g", (0, 0, 0), size, material=mat, group=GROUP_DYNAMIC, parent=body,
                 contact=False)
        return name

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
