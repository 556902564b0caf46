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
        # Every primitive's vertices in one array, so that one pass poses them all in the camera.
        sizes = [len(v) for _, v, _ in self._geoms]
        self._starts = np.cumsum([0, *sizes])
        self._owner = np.repeat(np.arange(len(sizes)), sizes)
        self._verts = np.concatenate([v for _, v, _ in self._geoms]) if sizes else np.zeros((0, 3))
        self._link_from_geom = np.stack([p.link_from_geom for p in prims]) if prims else np.zeros((0, 4, 4))

    def project(self, state, camera: str | PinholeCamera, dilate_px: int = 0,
                poses: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """(H, W) bool mask, True where the robot covers the pixel. poses: the model's
        ``link_poses(state)`` when the caller has them already (None: computed here)."""
        cam = camera if isinstance(camera, PinholeCamera) else self.model.camera(camera)
        poses = poses if poses is not None else self.model.link_poses(state)
        cam_from_base = np.linalg.inv(poses[cam.parent_link] @ cam.link_from_cam)
        mask = np.zeros((cam.height, cam.width), np.uint8)
        if not self._geoms:
            return mask.astype(bool)
        cam_from_geom = cam_from_base @ np.stack([poses[p.link] for p, _, _ in self._geoms]) @ self._link_from_geom
        R, t = cam_from_geom[self._owner, :3, :3], cam_from_geom[self._owner, :3, 3]
        pts = np.einsum("nij,nj->ni", R, self._verts) + t
        z = pts[:, 2]
        first = self._starts[:-1]
        z_min, z_max = np.minimum.reduceat(z, first), np.maximum.reduceat(z, first)
        in_front = z_min >= NEAR_PLANE_M
        with np.errstate(divide="ignore", invalid="ignore"):  # only in-front solids use these
            hulls = _fixed_point(pts[:, :2] / pts[:, 2:3], cam)
        for i, (_, verts, edges) in enumerate(self._geoms):
            if z_max[i] < NEAR_PLANE_M:
                continue  # behind the camera
            if in_front[i]:
                s, e = self._starts[i], self._starts[i + 1]
                _fill(mask, hulls[s:e])
            else:  # crosses the near plane: clipped first
                rasterise_convex(mask, cam, cam_from_geom[i], verts, edges)
        return dilate(mask, dilate_px).astype(bool)


def _fixed_point(xy: np.ndarray, cam: PinholeCamera) -> np.ndarray:
    """(N, 2) int32 pixels in cv2.fillConvexPoly's fixed point of normalised image points xy."""
    K = cam.K(opencv=True)
    uv = xy * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    # Far outside the image the hull is still correct; clamp to keep fixed point sane.
    uv = np.clip(uv, -4 * cam.width, 5 * cam.width)
    return np.round(uv * float(1 << _SUBPIXEL_BITS)).astype(np.int32)


def _fill(mask: np.ndarray, points: np.ndarray) -> None:
    cv2.fillConvexPoly(mask, cv2.convexHull(points), 1, lineType=cv2.LINE_8, shift=_SUBPIXEL_BITS)


def rasterise_convex(mask: np.ndarray, cam: PinholeCamera, cam_from_geom: np.ndarray,
                     verts: np.ndarray, edges: np.ndarray) -> None:
    """Fill (in place, value 1) the image of a convex solid: vertices (N, 3) and edges (E, 2)
    in the solid's frame, posed by cam_from_geom (4, 4) in the camera (OpenCV axes)."""
    pts = verts @ cam_from_geom[:3, :3].T + cam_from_geom[:3, 3]
    if np.all(pts[:, 2] < NEAR_PLANE_M):
        return
    pts = _clip_near(pts, edges, NEAR_PLANE_M)
    _fill(mask, _fixed_point(pts[:, :2] / pts[:, 2:3], cam))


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
