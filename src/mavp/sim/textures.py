"""Procedural textures: unique, feature-rich surfaces so that feature-based mapping has
something to hold on to. Content is a pure function of (seed, size, palette), so the scene is
identical across episodes and processes; textures are cached in memory per process."""

from __future__ import annotations

import functools

import cv2
import numpy as np


@functools.lru_cache(maxsize=256)
def procedural_texture(seed: int, size: int = 256, base_rgb: tuple[int, int, int] = (150, 140, 125),
                       contrast: float = 1.0, shapes: int = 40) -> bytes:
    """A PNG-encoded (size x size) RGB texture: multi-octave value noise around ``base_rgb``
    plus random rectangles, discs and strokes."""
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size, 3), np.float32)
    for octave, amp in ((4, 30.0), (16, 18.0), (64, 9.0)):
        # mostly luminance variation with a little colour, like real surfaces
        lum = rng.normal(0.0, 1.0, (octave, octave, 1)).astype(np.float32)
        chroma = 0.25 * rng.normal(0.0, 1.0, (octave, octave, 3)).astype(np.float32)
        grid = np.repeat(lum, 3, axis=2) + chroma
        img += amp * contrast * cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC)
    img += np.array(base_rgb, np.float32)
    base = np.array(base_rgb, np.float32)
    for _ in range(shapes):
        # muted colours around the surface's base colour, like paint, paper and dirt
        tone = rng.uniform(-100, 100) + rng.normal(0.0, 18.0, 3)
        colour = tuple(float(c) for c in np.clip(base + tone, 10, 245))
        kind = rng.integers(0, 3)
        x, y = (int(v) for v in rng.integers(0, size, 2))
        s = int(rng.integers(size // 40 + 2, size // 8 + 3))
        if kind == 0:
            cv2.rectangle(img, (x, y), (x + s, y + int(s * rng.uniform(0.4, 1.6))), colour, -1)
        elif kind == 1:
            cv2.circle(img, (x, y), s // 2, colour, -1)
        else:
            x2, y2 = (int(v) for v in rng.integers(0, size, 2))
            cv2.line(img, (x, y), (x2, y2), colour, int(rng.integers(1, 4)))
    img = np.clip(img, 0, 255).astype(np.uint8)
    ok, png = cv2.imencode(".png", img[:, :, ::-1])
    assert ok
    return png.tobytes()


@functools.lru_cache(maxsize=64)
def stripe_texture(seed: int, size: int = 128, rgb_a=(200, 200, 205), rgb_b=(60, 62, 70)) -> bytes:
    """Industrial-looking texture for the robot's arms: panels, bolts and stripes."""
    rng = np.random.default_rng(seed)
    img = np.full((size, size, 3), rgb_a, np.uint8)
    for k in range(0, size, size // 8):
        cv2.rectangle(img, (0, k), (size, k + 2), rgb_b, -1)
    for _ in range(20):
        x, y = (int(v) for v in rng.integers(0, size, 2))
        cv2.circle(img, (x, y), int(rng.integers(2, 5)), rgb_b, -1)
    cv2.putText(img, "MAVP", (size // 8, size // 2), cv2.FONT_HERSHEY_SIMPLEX, size / 160, (230, 120, 20), 2)
    ok, png = cv2.imencode(".png", img[:, :, ::-1])
    assert ok
    return png.tobytes()
