"""The robot's own image in a camera, from its joint state: the arm masks (Sec. III-A).

Each visual primitive of the robot model (box, cylinder, sphere) is a convex solid, so its image
is the convex hull of its projected vertices once the solid is clipped at the camera's near
plane. The filled hulls, dilated by a few pixels, are where the robot covers the image: the
mapping stage's mask A (``mavp.mapping.arm_masks``), and the masks that localisation and visual
odometry put over their query images.
"""

from __future__ import annotations

import cv2
import numpy as np

from mavp.robot.cameras import PinholeCamera
from mavp.robot.kinematics import Primitive, RobotModel

NEAR_PLANE_M = 0.01
_SUBPIXEL_BITS = 4  # cv2.fillConvexPoly fixed-point shift


def primitive_vertices(p: Primitive, segments: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) in the primitive's frame and its edges (E, 2); cylinders and spheres
    are circumscribed polytopes, so their hull never falls inside the true outline."""
    if p.kind == "box":
        h = np.asarray(p.size) / 2.0
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        verts = corners * h
        edges = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)
                          if np.sum(corners[i] != corners[j]) == 1])
        return verts, edges
    if p.kind == "cylinder":
        r, length = p.size
        a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
        rr = r / np.cos(np.pi / segments)  # circumscribed polygon
        ring = np.stack([rr * np.cos(a), rr * np.sin(a)], 1)
        verts = np.concatenate([np.c_[ring, np.full(segments, -length / 2)],
                                np.c_[ring, np.full(segments, length / 2)]])
        k = np.arange(segments)
        edges = np.concatenate([np.c_[k, (k + 1) % segments],
                                np.c_[k + segments, (k + 1) % segments + segments],
                                np.c_[k, k + segments]])
        return verts, edges
    if p.kind == "sphere":
        import trimesh

        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        # Scale so that every face plane lies at or beyond the true radius.
        normals_dist = np.abs(np.einsum("ij,ij->i", mesh.face_normals,
                                        mesh.vertices[mesh.faces[:, 0]])).min()
        verts = mesh.vertices * (p.size[0] / normals_dist)
        return np.asarray(verts), np.asarray(mesh.edges_unique)
    raise ValueError(f"unknown primitive kind {p.kind!r}")


def _clip_near(verts_cam: np.ndarray, edges: np.ndarray, near: float) -> np.ndarray:
    """Vertices of the convex solid clipped to z >= near (camera frame, metres)."""
    z = verts_cam[:, 2]
    inside = z >= near
    if inside.all():
        return verts_cam
    a, b = verts_cam[edges[:, 0]], verts_cam[edges[:, 1]]
    za, zb = a[:, 2], b[:, 2]
    crossing = (za - near) * (zb - near) < 0
    t = (near - za[crossing]) / (zb[crossing] - za[crossing])
    cut = a[crossing] + t[:, None] * (b[crossing] - a[crossing])
    return np.concatenate([verts_cam[inside], cut])


class ArmMaskProjector:
    """Rasterises the robot's visual primitives into a camera's image."""

    def __init__(self, model: RobotModel, links: tuple[str, ...] | None = None):
        self.model = model
        prims = model.primitives if links is None else [p for p in model.primitives
                                                        if p.link in links]
        self._geoms = [(p, *primitive_vertices(p)) for p in prims]

    def project(self, state, camera: str | PinholeCamera, dilate_px: int = 0,
                poses: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """(H, W) bool mask, True where the robot covers the pixel. poses: the model's
        ``link_poses(state)`` when the caller has them already (None: computed here)."""
        cam = camera if isinstance(camera, PinholeCamera) else self.model.camera(camera)
        poses = poses if poses is not None else self.model.link_poses(state)
        cam_from_base = np.linalg.inv(poses[cam.parent_link] @ cam.link_from_cam)
        mask = np.zeros((cam.height, cam.width), np.uint8)
        for prim, verts, edges in self._geoms:
            cam_from_geom = cam_from_base @ poses[prim.link] @ prim.link_from_geom
            rasterise_convex(mask, cam, cam_from_geom, verts, edges)
        return dilate(mask, dilate_px).astype(bool)


def rasterise_convex(mask: np.ndarray, cam: PinholeCamera, cam_from_geom: np.ndarray,
                     verts: np.ndarray, edges: np.ndarray) -> None:
    """Fill (in place, value 1) the image of a convex solid: vertices (N, 3) and edges (E, 2)
    in the solid's frame, posed by cam_from_geom (4, 4) in the camera (OpenCV axes)."""
    pts = verts @ cam_from_geom[:3, :3].T + cam_from_geom[:3, 3]
    if np.all(pts[:, 2] < NEAR_PLANE_M):
        return
    pts = _clip_near(pts, edges, NEAR_PLANE_M)
    K = cam.K(opencv=True)
    uv = pts[:, :2] / pts[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    # Far outside the image the hull is still correct; clamp to keep fixed point sane.
    uv = np.clip(uv, -4 * cam.width, 5 * cam.width)
    scale = float(1 << _SUBPIXEL_BITS)
    hull = cv2.convexHull(np.round(uv * scale).astype(np.int32))
    cv2.fillConvexPoly(mask, hull, 1, lineType=cv2.LINE_8, shift=_SUBPIXEL_BITS)


def dilate(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1,) * 2)
    return cv2.dilate(mask.astype(np.uint8), k)


def mask_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two (H, W) bool masks (1.0 when both are empty)."""
    union = np.logical_or(pred, truth).sum()
    return float(np.logical_and(pred, truth).sum() / union) if union else 1.0


__all__ = ["NEAR_PLANE_M", "ArmMaskProjector", "dilate", "mask_iou", "primitive_vertices", "rasterise_convex"]
