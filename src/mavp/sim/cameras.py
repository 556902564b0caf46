"""Rendering the robot's cameras, with an imperfect sensor.

Real cameras add noise, vary exposure and blur when they move, and the room's lighting changes
between sessions; without that, localisation noise (and the Sigma estimated from it for the
pose-noise augmentation) would be unrealistically close to zero. Per-pixel ground truth
(static scene / robot / dynamic objects) comes from MuJoCo's segmentation rendering.
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np

SEG_STATIC, SEG_ROBOT, SEG_DYNAMIC = 0, 1, 2


class CameraRig:
    def __init__(self, model: mujoco.MjModel, specs: dict, params: dict):
        self.model = model
        self.specs = specs
        self.p = params
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._seg: dict[tuple[int, int], mujoco.Renderer] = {}
        self.cam_ids = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, n) for n in specs}
        self._light0 = model.light_diffuse.copy()
        self.gain = 1.0
        self.rng = np.random.default_rng(0)

    def new_episode(self, rng: np.random.Generator) -> None:
        self.rng = np.random.default_rng(rng.integers(2**63))
        self.gain = float(1.0 + rng.normal(0.0, self.p["exposure_sigma"]))
        light = float(np.clip(1.0 + rng.normal(0.0, self.p["light_sigma"]), 0.5, 1.6))
        self.model.light_diffuse[:] = self._light0 * light

    def _renderer(self, w: int, h: int, segmentation: bool = False) -> mujoco.Renderer:
        cache = self._seg if segmentation else self._renderers
        if (w, h) not in cache:
            # the renderer's framebuffer takes its multisampling from the model when it is made
            # (datasets recorded before the parameter existed were rendered at MuJoCo's default, 4)
            self.model.vis.quality.offsamples = int(self.p.get("msaa_samples", 4))
            r = mujoco.Renderer(self.model, height=h, width=w)
            if segmentation:
                r.enable_segmentation_rendering()
            cache[(w, h)] = r
        return cache[(w, h)]

    def render_clean(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        spec = self.specs[camera]
        r = self._renderer(spec.width, spec.height)
        r.update_scene(data, camera=self.cam_ids[camera])
        return r.render()

    def render(self, data: mujoco.MjData, cameras, speed: float = 0.0, yaw_rate: float = 0.0) -> dict:
        out = {}
        for cam in cameras:
            img = self.render_clean(data, cam).astype(np.float32)
            blur = self.p["motion_blur_px_per_rad_s"] * yaw_rate + self.p["motion_blur_px_per_m_s"] * speed
            blur *= self.specs[cam].width / 320.0
            if blur >= 1.5:
                k = int(round(blur))
                kernel = np.full((1, k), 1.0 / k, np.float32)
                img = cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT)
            img = img * self.gain + self.rng.normal(0.0, self.p["noise_sigma"], img.shape).astype(np.float32)
            out[cam] = np.clip(img, 0, 255).astype(np.uint8)
        return out

    def segmentation(self, data: mujoco.MjData, camera: str, geom_class: np.ndarray) -> np.ndarray:
        """(H, W) uint8 class per pixel: 0 static scene (and background), 1 robot, 2 dynamic."""
        spec = self.specs[camera]
        r = self._renderer(spec.width, spec.height, segmentation=True)
        r.update_scene(data, camera=self.cam_ids[camera])
        seg = r.render()
        ids, types = seg[..., 0], seg[..., 1]
        out = np.zeros(ids.shape, np.uint8)
        is_geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
        out[is_geom] = geom_class[ids[is_geom]]
        return out

    def close(self) -> None:
        for r in list(self._renderers.values()) + list(self._seg.values()):
            r.close()
        self._renderers.clear()
        self._seg.clear()
