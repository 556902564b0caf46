"""The robot's image in a camera: closed-form projections of its visual primitives."""

from __future__ import annotations

import numpy as np

from mavp.robot.cameras import PinholeCamera
from mavp.robot.kinematics import Primitive
from mavp.robot.projection import dilate, primitive_vertices, rasterise_convex

CAM = PinholeCamera("test", 320, 240, 200.0, 200.0, 160.0, 120.0, "head_link", np.eye(4))


def _pose(t) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def test_box_facing_the_camera_projects_to_its_front_rectangle():
    # A 0.4 x 0.2 x 0.02 m box centred 1 m in front: its near face at z = 0.99 m spans
    # u = 160 +- 200 * 0.2 / 0.99 (OpenCV centres: cx - 0.5), v = 120 +- 200 * 0.1 / 0.99.
    box = Primitive("l", "box", (0.4, 0.2, 0.02), np.eye(4))
    verts, edges = primitive_vertices(box)
    mask = np.zeros((240, 320), np.uint8)
    rasterise_convex(mask, CAM, _pose([0, 0, 1.0]), verts, edges)
    u0, u1 = 159.5 - 200 * 0.2 / 0.99, 159.5 + 200 * 0.2 / 0.99
    v0, v1 = 119.5 - 200 * 0.1 / 0.99, 119.5 + 200 * 0.1 / 0.99
    uu, vv = np.meshgrid(np.arange(320), np.arange(240))
    inner = (uu > u0 + 1) & (uu < u1 - 1) & (vv > v0 + 1) & (vv < v1 - 1)
    outer = (uu > u0 - 1) & (uu < u1 + 1) & (vv > v0 - 1) & (vv < v1 + 1)
    assert mask[inner].all()
    assert not mask[~outer].any()


def test_sphere_projects_to_its_circle():
    # On the optical axis a sphere of radius r at distance d images as a disc of radius
    # f * r / sqrt(d^2 - r^2).
    r, d = 0.1, 1.0
    verts, edges = primitive_vertices(Primitive("l", "sphere", (r,), np.eye(4)))
    mask = np.zeros((240, 320), np.uint8)
    rasterise_convex(mask, CAM, _pose([0, 0, d]), verts, edges)
    radius = 200 * r / np.sqrt(d**2 - r**2)
    uu, vv = np.meshgrid(np.arange(320), np.arange(240))
    dist = np.hypot(uu - 159.5, vv - 119.5)
    assert mask[dist < radius - 1].all()
    assert not mask[dist > radius + 1.5].any()


def test_solid_through_the_camera_plane_is_clipped_not_lost():
    # A long box from z = -0.5 to z = 1.5 m on the right of the camera fills the image's right
    # side; without near-plane clipping its projection would be garbage.
    verts, edges = primitive_vertices(Primitive("l", "box", (0.2, 0.2, 2.0), np.eye(4)))
    mask = np.zeros((240, 320), np.uint8)
    rasterise_convex(mask, CAM, _pose([0.2, 0, 0.5]), verts, edges)
    assert mask[:, 300:].mean() > 0.5
    assert not mask[:, :150].any()


def test_dilation_grows_by_the_radius():
    m = np.zeros((51, 51), np.uint8)
    m[25, 25] = 1
    grown = dilate(m, 3).astype(bool)
    dist = np.hypot(*np.mgrid[-25:26, -25:26])
    assert grown[dist <= 2.0].all() and not grown[dist > 3.2].any()
    np.testing.assert_array_equal(dilate(m, 0), m)
