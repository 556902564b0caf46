"""Procedural textures: unique, feature-rich surfaces so that feature-based mapping has
something to hold on to. Content is a pure function of (seed, size, palette), so the scene is
identical across episodes and processes; textures are cached in memory per process."""

from __future__ import annotations

import base64
import functools
import zlib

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


# Coverage (0-255) of "MAVP" in cv2.FONT_HERSHEY_SIMPLEX, scale 0.8, thickness 2, at (16, 64) of
# a 128 px texture, as OpenCV 4.x-5.0 draws it; a (17, 65) uint8 array, zlib + base64.
_LETTERING = (
    "eNqNk01oU0EQxyetlZiEhICSYKmHGvUgNgcFL16qImIUxSJtVQhiDYiKEFFXhKBF9CT4dRNt8VBESw852HpRxKL4gdQiVBBE"
    "9KAWldraxnz178zse+k7iDiHt///7M6P3Z19waw5HCAn2o1Z6shOY45bvcSYo2GbDB4xppmCWSNxcteyOs61ArjgFG1mfcbK"
    "dSzxROUmVjmbzbLcqSU2pnI+Ws/jTJNO179mfdYuva4LVohs+AGM2OwwMB3QEjcGQup6dXofaoAFEzp9Tk0vq2YR8SrQTwp4"
    "aEzu6SyLLgVUk1L0aQ7QAcwOAh/kkLSN01kRGRadFqCn3suiz+5niO0pzAHuAY/kGlrF+H8Cj0UwshD2APyTwBdxvJWNtHBC"
    "RguIl4GM7z3Qo7g+3mOMKFIE8uQBNFWAt+IGgFd1l3W0gGPA7yh1A5NBsW2czxDt5iHtATTeZHFN3PYxbl8RxVUuYIRhRMvZ"
    "7hEbmAYGie4CpagDGB8dHZMNY6u4VJse/0rIASS13UTPgPt6hn6gGPFP2bvytrGwX13K91xeRcwFXOR2r0wkEueBSqM+S7l+"
    "acYBL+DXi5411qVoA3+7yQHM++x5KSekJFwA7vCJK4tcwI14PKY9dgCUx8eIC9jiqccbXZXnDX4DHtRKrrq/jwugUD25gNvc"
    "tXEN7jNWy6q0pR36B0DCAiIzzmURtXDikohoSR/s4v8CdPG33cm8BL42iBgSwDD9BZAsobzW0fO/AwfpFvDO72TSZVRbROzg"
    "bRU6aiU4XQP8AZvlFaI="
)
_LETTERING_SIZE = 128  # the texture size it was drawn for
_LETTERING_BOX = (47, 17, 17, 65)  # row, column, height, width


@functools.lru_cache(maxsize=1)
def _lettering() -> np.ndarray:
    """(size, size, 1) int64 coverage of the lettering over the whole texture."""
    y, x, h, w = _LETTERING_BOX
    alpha = np.zeros((_LETTERING_SIZE, _LETTERING_SIZE, 1), np.int64)
    alpha[y:y + h, x:x + w, 0] = np.frombuffer(zlib.decompress(base64.b64decode(_LETTERING)), np.uint8).reshape(h, w)
    alpha.setflags(write=False)  # cached: shared by every call
    return alpha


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
    # The "MAVP" lettering, blended from a stored coverage map (not cv2.putText: OpenCV 5.1
    # draws its fonts differently, and the recordings should not depend on the OpenCV release).
    if size != _LETTERING_SIZE:
        raise ValueError(f"stripe_texture: size {size} px has no stored lettering (only {_LETTERING_SIZE})")
    alpha = _lettering()
    img = ((img.astype(np.int64) * (255 - alpha) + np.array((230, 120, 20)) * alpha + 127) // 255).astype(np.uint8)
    ok, png = cv2.imencode(".png", img[:, :, ::-1])
    assert ok
    return png.tobytes()
