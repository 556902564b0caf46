"""RobotModel's forward kinematics against yourdfpy's scene graph, on the example robot."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mavp.robot.calibration import load_calibration
from mavp.robot.cameras import RobotModelError
from mavp.robot.kinematics import RobotModel

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "robot"


def _model(tmp_path: Path, urdf: str | None = None, drop_joint: str | None = None) -> RobotModel:
    calib = load_calibration(EXAMPLE / "calibration.yaml").dataset_dict()
    for side in calib["robot"]["state_joints"]["grippers"].values():
        if drop_joint in side:
            side.remove(drop_joint)   # a mimic joint is not actuated: the state does not drive it
    path = tmp_path / "robot.urdf"
    path.write_text(urdf if urdf is not None else (EXAMPLE / "robot.urdf").read_text())
    return RobotModel(path, calib)


def _scene_graph_poses(model: RobotModel, state) -> dict[str, np.ndarray]:
    import yourdfpy

    urdf = yourdfpy.URDF.load(model._urdf_path, build_scene_graph=True, load_meshes=False)
    urdf.update_cfg(model.joint_config(state))
    return {name: np.asarray(urdf.get_transform(name, model.base_link), float)
            for name in model.link_poses(state)}


def test_link_poses_equal_the_urdf_scene_graph(tmp_path):
    model = _model(tmp_path)
    rng = np.random.default_rng(0)
    for _ in range(20):
        state = rng.uniform(-1.5, 1.5, 18)
        state[14:16] = rng.uniform(0, 1, 2)        # grippers
        state[16] = rng.uniform(0.0, 0.3)          # torso lift, m
        ours, ref = model.link_poses(state), _scene_graph_poses(model, state)
        assert set(ours) == set(ref) and len(ours) > 5
        for name in ref:
            # The scene graph drops near-identity joint motions (1e-8), so not to the last bit.
            np.testing.assert_allclose(ours[name], ref[name], atol=1e-7, err_msg=name)


def test_a_mimic_joint_follows_its_leader(tmp_path):
    text = (EXAMPLE / "robot.urdf").read_text()
    model = _model(tmp_path)
    follower = model._state_joints["grippers"]["left"][-1]
    leader = model._state_joints["grippers"]["left"][0]
    assert follower != leader
    start = text.index(f'<joint name="{follower}"')
    end = text.index("</joint>", start)
    mimic = f'<mimic joint="{leader}" multiplier="-1.0" offset="0.0"/>'
    model = _model(tmp_path, text[:end] + mimic + text[end:], drop_joint=follower)
    state = np.zeros(18)
    state[14] = 0.5
    ours, ref = model.link_poses(state), _scene_graph_poses(model, state)
    for name in ref:
        np.testing.assert_allclose(ours[name], ref[name], atol=1e-7, err_msg=name)


def test_an_unsupported_joint_type_is_named(tmp_path):
    text = (EXAMPLE / "robot.urdf").read_text().replace('type="revolute"', 'type="planar"', 1)
    with pytest.raises(RobotModelError, match="type 'planar' is not supported"):
        _model(tmp_path, text)


def test_a_moving_joint_without_an_axis_direction_is_named(tmp_path):
    text = (EXAMPLE / "robot.urdf").read_text()
    start = text.index('type="revolute"')
    axis = text.index("<axis", start)
    end = text.index("/>", axis)
    with pytest.raises(RobotModelError, match="has no direction"):
        _model(tmp_path, text[:axis] + '<axis xyz="0 0 0"' + text[end:])


def test_a_urdf_of_two_trees_is_refused(tmp_path):
    text = (EXAMPLE / "robot.urdf").read_text()
    end = text.rindex("</robot>")
    with pytest.raises(RobotModelError, match="one tree with one root link"):
        _model(tmp_path, text[:end] + '<link name="stray"/>\n' + text[end:])
