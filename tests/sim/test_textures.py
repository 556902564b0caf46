"""The procedural textures are a pure function of their arguments, the same under every
supported OpenCV release (the recordings, and so every figure, depend on them)."""

from __future__ import annotations

import hashlib

import cv2
import numpy as np
import pytest

from mavp.sim.textures import procedural_texture, stripe_texture


def _digest(png: bytes) -> str:
    pixels = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    return hashlib.sha256(pixels.tobytes()).hexdigest()[:16]


def test_textures_have_the_pixels_the_figures_were_measured_on():
    # digests of the pixels under OpenCV 5.0.0, where the arm lettering was drawn by cv2.putText
    # (5.1 draws its fonts differently; the lettering is now blended from a stored coverage map)
    assert _digest(stripe_texture(0, 128)) == "23878baae6921981"
    assert _digest(procedural_texture(0, 256)) == "8bf1ec1b37f93c8a"
    assert _digest(procedural_texture(7, 512)) == "5d63b82284d5b5f8"


def test_arm_lettering_is_drawn_over_the_stripes():
    img = cv2.imdecode(np.frombuffer(stripe_texture(3, 128), np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    letters = np.all(img == (230, 120, 20), axis=2)
    assert 100 < letters.sum() < 1000 and letters[47:64, 17:82].sum() == letters.sum()
    with pytest.raises(ValueError, match="size 64"):
        stripe_texture(3, 64)
