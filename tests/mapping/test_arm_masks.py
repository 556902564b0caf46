"""Robot-arm masks A: the projected robot model against the simulator's robot segmentation
(SIMULATION ONLY ground truth); the closed-form projections are tested in
tests/robot/test_projection.py."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.eval.segmentation import SEG_ROBOT, SimSegmenter
from mavp.robot.kinematics import RobotModel
from mavp.robot.projection import ArmMaskProjector, mask_iou


def test_projected_robot_matches_sim_segmentation(dataset):
    """SIMULATION ONLY: IoU of the undilated projection with the robot's rendered pixels."""
    model = RobotModel.from_dataset(dataset)
    projector = ArmMaskProjector(model)
    seg = SimSegmenter(dataset)
    episode = dataset.episode(0)
    state = episode.frames["observation.state"]
    ious = []
    try:
        for t in np.linspace(0, episode.length - 1, 4).astype(int):
            for cam in ("head_left", "head_right"):
                truth = seg.labels(0, int(t), cam, window_frames=0) == SEG_ROBOT
                ious.append(mask_iou(projector.project(state[t], cam), truth))
    finally:
        seg.close()
    assert min(ious) >= 0.9, ious


def test_robot_model_rejects_a_bad_state(dataset):
    model = RobotModel.from_dataset(dataset)
    with pytest.raises(ValueError, match="state must have shape"):
        model.joint_config(np.zeros(5))
