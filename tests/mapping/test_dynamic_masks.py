"""Dynamic-region masks D: a textured patch that moves against the recorded scene is found,
the static scene is not; the VGGT4D adapter is probed with a clear message."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.geometry import invert
from mavp.mapping.arm_masks import ArmMaskProjector
from mavp.mapping.dynamic_masks import (
    DynamicMaskUnavailable,
    FrameView,
    StereoContext,
    StereoFlowMasker,
    StereoFlowSettings,
    make_masker,
)
from mavp.mapping.kinematics import RobotModel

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


def test_vggt4d_adapter_is_probed_with_a_clear_message():
    with pytest.raises(DynamicMaskUnavailable, match="VGGT4D.*stereo-flow"):
        make_masker("vggt4d")
    with pytest.raises(DynamicMaskUnavailable, match="not importable"):
        make_masker("vggt4d", vggt4d_entry="no_such_vggt4d_module:masks")
