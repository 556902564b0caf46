"""The robot is defined once: its URDF (read by yourdfpy) and the MuJoCo model agree."""

from __future__ import annotations

import io

import mujoco
import numpy as np
import pytest
import yourdfpy

from mavp.data import features as F
from mavp.sim.description import RobotDescription
from mavp.sim.env import SimEnv


@pytest.fixture(scope="module")
def env():
    e = SimEnv("disassemble_and_deliver", render=False)
    yield e
    e.close()


def _urdf(robot: RobotDescription) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(io.StringIO(robot.to_urdf()), build_scene_graph=True, load_meshes=False)


def test_urdf_has_every_joint(env):
    urdf = _urdf(env.robot)
    names = set(urdf.actuated_joint_names)
    expected = {"torso_lift", "torso_yaw"} | {f"{s}_j{i}" for s in ("left", "right") for i in range(1, 8)}
    assert expected <= names
    assert len(urdf.link_map) == len(env.robot.links)


def test_urdf_forward_kinematics_matches_mujoco(env):
    """Camera poses from URDF FK + calibration equal MuJoCo's cameras (OpenCV axes)."""
    rng = np.random.default_rng(0)
    urdf = _urdf(env.robot)
    for _ in range(5):
        obs = env.reset(int(rng.integers(1000)))
        q = {n: env.joint_qpos(n) for n in urdf.actuated_joint_names}
        q.update({f"{s}_j{i}": float(rng.uniform(-0.8, 0.8)) for s in ("left", "right") for i in range(1, 8)})
        q["torso_lift"], q["torso_yaw"] = float(rng.uniform(0, 0.3)), float(rng.uniform(-0.5, 0.5))
        for name, value in q.items():
            jid = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, name)
            env.data.qpos[env.model.jnt_qposadr[jid]] = value
        mujoco.mj_forward(env.model, env.data)
        urdf.update_cfg(q)
        world_from_base = np.eye(4)
        x, y, yaw = env.base_pose()
        world_from_base[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
        world_from_base[:3, 3] = [x, y, 0.0]
        for name, spec in env.camera_specs.items():
            base_from_link = urdf.get_transform(spec.link, "base_link")
            world_from_cam = world_from_base @ base_from_link @ spec.link_from_cam()
            cid = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            R_mj = env.data.cam_xmat[cid].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
            np.testing.assert_allclose(world_from_cam[:3, 3], env.data.cam_xpos[cid], atol=1e-6)
            np.testing.assert_allclose(world_from_cam[:3, :3], R_mj, atol=1e-6)
        del obs


def test_head_cameras_form_a_stereo_pair(env):
    specs = env.camera_specs
    left, right = specs[F.HEAD_LEFT].link_from_cam(), specs[F.HEAD_RIGHT].link_from_cam()
    right_from_left = np.linalg.inv(right) @ left
    np.testing.assert_allclose(right_from_left[:3, :3], np.eye(3), atol=1e-9)
    # the left camera sits at +baseline along the right camera's x axis... in OpenCV, x_right = x_left - b
    np.testing.assert_allclose(right_from_left[:3, 3], [-0.10, 0.0, 0.0], atol=1e-9)
    fx, fy, cx, cy = specs[F.HEAD_LEFT].intrinsics()
    assert fx == fy and cx == 160 and cy == 120
