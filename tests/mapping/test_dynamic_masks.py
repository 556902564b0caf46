"""Dynamic-region masks D: a textured patch that moves against the recorded scene is found,
the static scene is not; an object carried in front of the camera is found when odometry says
the camera moved, or when the stereo VO's tracked motion is the camera's; the VGGT4D adapter is
probed with a clear message."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mavp.geometry import invert, make_transform
from mavp.mapping.dynamic_masks import (
    DynamicMaskUnavailable,
    FrameView,
    StereoContext,
    StereoFlowMasker,
    StereoFlowSettings,
    make_masker,
)
from mavp.robot.kinematics import RobotModel
from mavp.robot.projection import ArmMaskProjector

T0, GAP, SIZE, STEP, DISPARITY = 20, 2, 36, 8, 16
TOP, LEFT = 150, 150


def _paste(img, patch, top, left):
    out = img.copy()
    out[top:top + patch.shape[0], left:left + patch.shape[1]] = patch
    return out


def test_moving_patch_is_dynamic_and_scene_is_static(dataset):
    model = RobotModel.from_dataset(dataset)
    projector = ArmMaskProjector(model)
    state = dataset.episode(0).frames["observation.state"]
    frames = np.array([T0 - GAP, T0, T0 + GAP])
    left = dataset.images(0, "head_left", frames=frames)
    right = dataset.images(0, "head_right", frames=np.array([T0]))[0]
    rng = np.random.default_rng(0)
    patch = np.repeat(rng.integers(0, 255, (SIZE // 4, SIZE // 4, 3), np.uint8), 4, 0).repeat(4, 1)
    # The patch moves 8 px to the right per 2 frames, at a stereo disparity of 16 px.
    imgs = [_paste(left[k], patch, TOP, LEFT + (k - 1) * STEP) for k in range(3)]
    right = _paste(right, patch, TOP, LEFT - DISPARITY)
    cam = model.camera("head_left")
    right_from_left = invert(model.camera("head_right").link_from_cam) @ cam.link_from_cam
    robot = [projector.project(state[t], cam, 2) for t in frames]
    masker = StereoFlowMasker(StereoFlowSettings(dilate_px=0))
    D = masker.mask(FrameView(imgs[1], robot[1]), StereoContext(right, right_from_left),
                    [[FrameView(imgs[0], robot[0])], [FrameView(imgs[2], robot[2])]],
                    cam.K(opencv=True))
    truth = np.zeros_like(D)
    truth[TOP:TOP + SIZE, LEFT:LEFT + SIZE] = True
    recall = (D & truth).sum() / truth.sum()
    false_alarm = (D & ~truth & ~robot[1]).sum() / (~truth & ~robot[1]).sum()
    assert recall >= 0.8, recall
    assert false_alarm < 0.05, false_alarm
    # The same test at points only (what localisation asks): SIFT keypoints of the frame.
    sift = cv2.SIFT_create(contrastThreshold=0.02)
    pts = np.array([k.pt for k in sift.detect(cv2.cvtColor(imgs[1], cv2.COLOR_RGB2GRAY), None)], np.float32)
    moving = masker.moving_points(FrameView(imgs[1], robot[1]), StereoContext(right, right_from_left),
                                  [[FrameView(imgs[0], robot[0])], [FrameView(imgs[2], robot[2])]],
                                  cam.K(opencv=True), pts)
    r, c = np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)
    on_patch = truth[r, c]
    # away from the patch by more than the reach of its moving keypoints (the dense mask's dilation)
    reach = masker.s.point_reach_px
    near = np.zeros_like(truth)
    near[TOP - reach:TOP + SIZE + reach, LEFT - reach:LEFT + SIZE + reach] = True
    static = ~near[r, c] & ~robot[1][r, c]
    assert on_patch.sum() >= 10 and moving[on_patch].mean() >= 0.8, moving[on_patch].mean()
    # Lucas-Kanade flags more static points than the dense mask's pixels (here the camera's motion
    # is fitted to the images; measured on localisation queries: docs/results/mapping_history.md)
    assert static.sum() >= 100 and moving[static].mean() < 0.08, moving[static].mean()
    assert (moving[static | on_patch] == D[r, c][static | on_patch]).mean() >= 0.9  # as the dense mask
    assert masker.moving_points(FrameView(imgs[1], robot[1]), StereoContext(right, right_from_left), [],
                                cam.K(opencv=True), pts[:0]).shape == (0,)


def test_static_residual_is_the_reprojection_or_epipolar_distance():
    """Against the closed form: a point 2 m ahead, the camera 10 cm to the left (the scene
    shifts right by f * 0.1 / 2 = 10 px): a flow 3 px right and 4 px down of that lies 5 px
    off; without depth, what counts is the 4 px across the (horizontal) epipolar line."""
    from mavp.mapping.dynamic_masks import _static_residual

    K = np.array([[200.0, 0, 160], [0, 200.0, 120], [0, 0, 1]])
    n_from_t = _translation_x(0.1)
    hom = np.array([[100.0, 80.0, 1.0], [100.0, 80.0, 1.0]], np.float32)
    rays = hom @ np.linalg.inv(K).T
    u1 = np.array([113.0, 113.0], np.float32)
    v1 = np.array([84.0, 84.0], np.float32)
    res = _static_residual(hom, rays, np.array([2.0, 0.0], np.float32), u1, v1, K, np.linalg.inv(K), n_from_t)
    np.testing.assert_allclose(res, [5.0, 4.0], atol=1e-4)


def _translation_x(x: float) -> np.ndarray:
    return make_transform(np.eye(3), [x, 0.0, 0.0])


def test_carried_object_is_dynamic_when_odometry_says_the_camera_moved():
    """A sharp textured box held still in the image (carried, 0.5 m away) in front of a faint
    background plane (2 m away) while the camera slides 6 cm per frame. The box's corners
    outvote the background's, so the images alone take the box's motion (none) for the
    camera's; odometry rules that out."""
    w, h, f, baseline, pad, step = 320, 240, 200.0, 0.1, 40, 0.06
    rng = np.random.default_rng(0)
    bg = cv2.resize(rng.integers(0, 255, (h // 4, (w + 2 * pad) // 4), np.uint8).astype(np.float32),
                    (w + 2 * pad, h), interpolation=cv2.INTER_CUBIC)
    bg = (100 + 0.1 * (cv2.GaussianBlur(bg, (0, 0), 1.0) - bg.mean())).clip(0, 255)
    box = np.repeat(rng.integers(0, 255, (25, 25)), 4, 0).repeat(4, 1).astype(np.float32)
    top, left = 70, 110

    def view(shift_bg: float, disparity_box: float = 0.0) -> np.ndarray:
        img = cv2.warpAffine(bg, np.float32([[1, 0, pad + shift_bg], [0, 1, 0]]), (w, h),
                             flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        x = int(round(left - disparity_box))
        img[top:top + 100, x:x + 100] = box
        return cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_GRAY2RGB)

    frames = [view(k * f * step / 2.0) for k in (-1, 0, 1)]  # the background plane at 2 m
    right = view(f * baseline / 2.0, f * baseline / 0.5)
    truth = np.zeros((h, w), bool)
    truth[top:top + 100, left:left + 100] = True
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
    robot = np.zeros((h, w), bool)

    def masks(with_odometry: bool) -> np.ndarray:
        views = [FrameView(img, robot, _translation_x(step * k) if with_odometry else None)
                 for img, k in zip(frames, (-1, 0, 1), strict=True)]
        return StereoFlowMasker(StereoFlowSettings(dilate_px=0)).mask(
            views[1], StereoContext(right, _translation_x(-baseline)), [[views[0]], [views[2]]], K)

    blind = masks(with_odometry=False)
    assert (blind & truth).sum() / truth.sum() < 0.2  # the hard case: the images alone miss it
    D = masks(with_odometry=True)
    assert (D & truth).sum() / truth.sum() >= 0.9
    assert (D & ~truth).sum() / (~truth).sum() < 0.05

    def vo_masks(segments) -> np.ndarray:
        """No odometry; the stereo VO's poses, tracked in the given stretches."""
        views = [FrameView(img, robot, None, _translation_x(step * k), seg)
                 for img, k, seg in zip(frames, (-1, 0, 1), segments, strict=True)]
        return StereoFlowMasker(StereoFlowSettings(dilate_px=0)).mask(
            views[1], StereoContext(right, _translation_x(-baseline)), [[views[0]], [views[2]]], K)

    # between frames of one unbroken stretch of tracking the VO's motion is the camera's
    D = vo_masks((0, 0, 0))
    assert (D & truth).sum() / truth.sum() >= 0.9
    assert (D & ~truth).sum() / (~truth).sum() < 0.05
    # tracking lost in between: the motion is estimated from the two images again
    apart = vo_masks((0, 1, 2))
    assert (apart & truth).sum() / truth.sum() < 0.2


def test_vggt4d_adapter_is_probed_with_a_clear_message():
    with pytest.raises(DynamicMaskUnavailable, match="VGGT4D.*stereo-flow"):
        make_masker("vggt4d")
    with pytest.raises(DynamicMaskUnavailable, match="not importable"):
        make_masker("vggt4d", vggt4d_entry="no_such_vggt4d_module:masks")


def test_two_worker_processes_write_the_same_masks(full_map, dataset, tmp_path):
    """build_dynamic_masks(workers=2): one demonstration per process, the same masks as the
    single-process run that built ``full_map``."""
    import shutil

    from mavp.mapping.config import MapConfig
    from mavp.mapping.dynamic_masks import build_dynamic_masks
    from mavp.mapping.layout import MapLayout, read_mask

    copy = tmp_path / "map"
    shutil.copytree(full_map, copy)
    layout = MapLayout(copy)
    shutil.rmtree(layout.dynamic_mask_dir)
    c = MapConfig()
    masker = make_masker(c.dynamic_masks, c.dynamic_residual_px, c.dynamic_dilate_px)
    build_dynamic_masks(dataset, layout, RobotModel.from_dataset(dataset), masker, c.dynamic_gap_frames,
                        show_progress=False, workers=2)
    made = sorted(p.relative_to(layout.dynamic_mask_dir) for p in layout.dynamic_mask_dir.rglob("*.png"))
    ref = MapLayout(full_map).dynamic_mask_dir
    assert made == sorted(p.relative_to(ref) for p in ref.rglob("*.png")) and made
    for name in made:
        np.testing.assert_array_equal(read_mask(layout.dynamic_mask_dir / name), read_mask(ref / name))
    with pytest.raises(ValueError, match="workers"):
        build_dynamic_masks(dataset, layout, RobotModel.from_dataset(dataset), masker, 1, workers=0)
