"""Eq. 1 mask combination and the guarantee that no feature survives in a masked pixel."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.mapping.features import Features, SiftExtractor
from mavp.mapping.masks import combine_masks
from mavp.mapping.reconstruction import moving_view_fraction


def test_combined_mask_is_eq1():
    A = np.array([[0, 1], [0, 1]], bool)
    D = np.array([[0, 0], [1, 1]], bool)
    expected = (1 - A.astype(int)) * (1 - D.astype(int))
    np.testing.assert_array_equal(combine_masks(A, D), expected.astype(bool))
    np.testing.assert_array_equal(combine_masks(None, D), ~D)
    np.testing.assert_array_equal(combine_masks(A, None), ~A)
    assert combine_masks(None, None, (3, 4)).all()


def test_combined_mask_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="shapes differ"):
        combine_masks(np.zeros((2, 2), bool), np.zeros((3, 2), bool))


def _texture(seed=0, shape=(240, 320)):
    rng = np.random.default_rng(seed)
    import cv2

    img = cv2.resize(rng.integers(0, 255, (shape[0] // 8, shape[1] // 8), np.uint8),
                     shape[::-1], interpolation=cv2.INTER_NEAREST)
    return np.repeat(cv2.GaussianBlur(img, (3, 3), 0)[..., None], 3, axis=2)


@pytest.mark.parametrize("root", [False, True])
def test_sift_keeps_no_keypoint_in_masked_pixels(root):
    image = _texture()
    keep = np.ones(image.shape[:2], bool)
    keep[:, 100:220] = False
    keep[50:90, :] = False
    ex = SiftExtractor(1024, root=root)
    free = ex.extract(image, None)
    masked = ex.extract(image, keep)
    assert len(free) > 200 and 50 < len(masked) < len(free)
    px = np.floor(masked.keypoints).astype(int)
    assert keep[px[:, 1], px[:, 0]].all()
    np.testing.assert_allclose(np.linalg.norm(masked.descriptors, axis=1), 1.0, atol=1e-5)


def test_keep_inside_uses_colmap_pixel_convention():
    # COLMAP coordinates: pixel (col 2, row 1) spans [2, 3) x [1, 2).
    f = Features(np.array([[2.5, 1.5], [2.99, 1.01], [3.0, 1.5]], np.float32),
                 np.eye(3, 4, dtype=np.float32), np.ones(3, np.float32))
    keep = np.zeros((4, 4), bool)
    keep[1, 2] = True
    assert len(f.keep_inside(keep)) == 2


def test_moving_view_fraction_counts_the_views_that_see_a_point():
    def project(X):  # pinhole, f = 100 px, principal point (50, 50), COLMAP pixel convention
        return 100.0 * X[:, :2] / X[:, 2:] + 50.0

    def cam_from_world(x):  # a camera at (x, 0, 0) looking along +z
        return np.hstack([np.eye(3), [[-x], [0.0], [0.0]]])

    still, moving = np.zeros((100, 100), bool), np.zeros((100, 100), bool)
    moving[40:60, 40:60] = True  # the image centre
    points = np.array([[0.0, 0.0, 2.0],     # at the centre of the first two views
                       [0.0, 0.0, -1.0],    # behind every camera
                       [50.0, 0.0, 1.0]])   # outside every image
    views = [(project, cam_from_world(0.0), moving), (project, cam_from_world(0.01), moving),
             (project, cam_from_world(0.5), moving),   # sees the first point 25 px off centre
             (project, cam_from_world(0.0), still)]
    frac = moving_view_fraction(points, views)
    np.testing.assert_allclose(frac, [0.5, 0.0, 0.0])
