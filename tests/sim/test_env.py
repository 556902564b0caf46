"""The simulator: scenes load and step cleanly, success checks, grasping, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from mavp.data import features as F
from mavp.geometry import wrap_angle
from mavp.robot.interface import Command
from mavp.sim.demonstrator import Teleoperator, run_demonstration
from mavp.sim.env import SimEnv
from mavp.sim.tasks import available_tasks

TASKS = available_tasks()


@pytest.fixture(scope="module")
def envs():
    made = {name: SimEnv(name, render=False) for name in TASKS}
    yield made
    for e in made.values():
        e.close()


def idle(env) -> Command:
    home = env.task.home_posture()
    return Command(np.zeros(3), home["torso"], home["arm"], np.zeros(2))


@pytest.mark.parametrize("task", TASKS)
def test_scene_loads_and_steps_without_warnings(envs, task):
    env = envs[task]
    env.reset(0)
    for _ in range(20):
        env.apply(idle(env))
    warnings = {i: int(env.data.warning[i].number) for i in range(len(env.data.warning))}
    assert not any(warnings.values()), f"MuJoCo warnings in {task}: {warnings}"
    assert np.all(np.isfinite(env.data.qpos))


@pytest.mark.parametrize("task", TASKS)
def test_doing_nothing_completes_no_step(envs, task):
    env = envs[task]
    env.reset(3)
    for _ in range(30):
        env.apply(idle(env))
    assert not env.steps_done.any()
    assert not env.success


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_scripted_demonstrations_succeed(envs, task):
    env = envs[task]
    results = [run_demonstration(env, seed)[0] for seed in range(6)]
    assert sum(results) >= 5, f"{task}: demonstrations succeeded {sum(results)}/6"


def test_grasp_needs_the_gripper_at_the_object(envs):
    env = envs["disassemble_and_deliver"]
    env.reset(0)
    op = Teleoperator(env, np.random.default_rng(0))
    # close the gripper where it is (far from every object): nothing is grasped
    for cmd in op.gripper("right", 1.0, 0.6):
        env.apply(cmd)
    assert env.held["right"] is None
    for cmd in op.gripper("right", 0.0, 0.3):
        env.apply(cmd)
    # drive to the table and close the hand 6 cm beside the peg: still nothing
    for cmd in op.drive_to(env.task.table_pose()):
        env.apply(cmd)
    peg = env.grasp_point("peg")
    for cmd in op.move_hand("right", peg + [0.0, -0.06, 0.0], op.hand_yaw(), 1.0):
        env.apply(cmd)
    for cmd in op.gripper("right", 1.0, 0.5):
        env.apply(cmd)
    assert env.held["right"] is None
    # open, move onto the peg, close: now it holds it
    for cmd in op.gripper("right", 0.0, 0.3):
        env.apply(cmd)
    for cmd in op.move_hand("right", peg, op.hand_yaw(), 0.8):
        env.apply(cmd)
    for cmd in op.gripper("right", 1.0, 0.5):
        env.apply(cmd)
    assert env.held["right"] == "peg"
    # each close is an event: where the hand was against the nearest object, and what it held
    far, beside, onto = env.closes
    assert all(c["side"] == "right" for c in env.closes) and far["held"] is None and beside["held"] is None
    assert beside["object"] == "peg" and beside["distance_cm"] == pytest.approx(6.0, abs=0.8)
    # the world's -y is the base's right at the table (the base faces +x): 6 cm to the right
    yaw = env.base_pose()[2]
    assert abs(yaw) < 0.1 and beside["offset_cm"][1] == pytest.approx(-6.0, abs=0.8)
    assert onto["held"] == "peg" and onto["distance_cm"] < 1.0
    assert far["t"] < beside["t"] < onto["t"]
    # letting it go is an event too: where the peg was; D&D names no release point
    assert env.releases == []
    for cmd in op.gripper("right", 0.0, 0.3):
        env.apply(cmd)
    (release,) = env.releases
    assert release["object"] == "peg" and release["side"] == "right" and release["t"] > onto["t"]
    assert release["position_m"] == pytest.approx(env.grasp_point("peg").tolist(), abs=0.02)
    assert release["target"] is None and release["offset_cm"] is None
    env.reset(0)
    assert env.closes == [] and env.releases == []


def _arrival_heading_deg(env, seed: int, approach_m: float) -> float:
    """Direction of the base's world-frame motion over its last 8 cm before stopping at the
    lidded box task's table pose, against the pose's heading (deg)."""
    env.reset(seed)
    op = Teleoperator(env, np.random.default_rng(seed))
    target = env.task.table_pose()
    path = [env.base_pose()]
    for cmd in op.drive_to(target, via_offset_sigma=0.08, approach_m=approach_m):
        env.apply(cmd)
        path.append(env.base_pose())
    path = np.array(path)
    assert np.hypot(*(path[-1, :2] - target[:2])) < 0.01
    dist = np.hypot(*(path[:, :2] - path[-1, :2]).T)
    before = path[np.nonzero(dist > 0.08)[0][-1], :2]
    step = path[-1, :2] - before
    return float(np.degrees(abs(wrap_angle(np.arctan2(step[1], step[0]) - target[2]))))


def test_approach_m_arrives_driving_straight_ahead(envs):
    # lidded_box_packing's table lies ahead-left of the start: a plain drive comes in diagonally
    env = envs["lidded_box_packing"]
    for seed in (0, 1):
        assert _arrival_heading_deg(env, seed, 0.0) > 25.0
        assert _arrival_heading_deg(env, seed, 0.15) < 10.0


@pytest.mark.slow
def test_same_seed_same_episode(envs):
    env = envs["disassemble_and_deliver"]
    runs = []
    for _ in range(2):
        poses = []
        run_demonstration(env, 11, record=lambda obs, cmd, poses=poses: poses.append(obs.privileged[F.GT_BASE_POSE]))
        runs.append(np.array(poses))
    assert runs[0].shape == runs[1].shape
    np.testing.assert_array_equal(runs[0], runs[1])
    other = []
    run_demonstration(env, 12, record=lambda obs, cmd: other.append(obs.privileged[F.GT_BASE_POSE]))
    assert len(other) != len(runs[0]) or not np.allclose(other, runs[0])


def test_observation_layout_and_rendering():
    env = SimEnv("disassemble_and_deliver", render=True)
    try:
        obs = env.reset(0)
        assert obs.state.shape == (F.STATE_DIM,)
        assert obs.odom_pose.shape == (3,)
        np.testing.assert_allclose(obs.odom_pose, 0.0)
        assert set(obs.images) == set(F.CAMERAS)
        assert obs.images[F.HEAD_LEFT].shape == (240, 320, 3)
        assert obs.images[F.WRIST_LEFT].shape == (96, 128, 3)
        # textured scene: the head view is far from uniform, and the stereo views differ
        left, right = obs.images[F.HEAD_LEFT], obs.images[F.HEAD_RIGHT]
        assert left.std() > 20
        assert np.abs(left.astype(int) - right.astype(int)).mean() > 5
        seg = env.rig.segmentation(env.data, F.HEAD_LEFT, env.geom_class)
        assert set(np.unique(seg)) >= {0, 1}  # static scene and the robot's arms are in view
    finally:
        env.close()


def test_reset_scene_keeps_the_robot_and_its_odometry(envs):
    """The next trial of a session: the objects are put back, the robot is not touched."""
    env = envs["disassemble_and_deliver"]
    env.reset(3)
    home = env.task.home_posture()
    for _ in range(15):
        env.apply(Command(np.array([0.2, 0.05, 0.1]), home["torso"], home["arm"], np.zeros(2)))
    base, odom, t, state = env.base_pose(), env.odometry.pose.copy(), env.time, env.state()
    assert np.abs(odom).max() > 0.05  # it drove
    obs = env.reset_scene(4)
    assert np.allclose(env.base_pose(), base) and np.allclose(obs.odom_pose, odom)
    assert obs.time == pytest.approx(t) and np.allclose(obs.state[:14], state[:14], atol=1e-6)
    assert not obs.privileged[F.GT_STEPS_DONE].any()
    placed = dict(env.episode_params)
    env.reset(4, start_pose=base)  # the objects are placed from the seed as in a reset from that pose
    assert env.episode_params == placed
    fresh = SimEnv("disassemble_and_deliver", render=False)
    try:
        with pytest.raises(RuntimeError, match="reset"):
            fresh.reset_scene(0)
    finally:
        fresh.close()


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_every_demonstrated_grasp_rests_at_its_object_before_closing(envs, task):
    """Each grasp of every task's demonstration holds the open hand still at the object's grasp
    point (within 1 cm, relative to the object: the conveyor's parcel moves) for
    ``common.SLOW_SETTLE_S`` before the gripper closes, and then holds the object: what a policy
    of the quick profile's size learns to close on (results.md, "Slow grasps on the other tasks")."""
    from mavp.sim.tasks.common import SLOW_SETTLE_S

    env = envs[task]
    g = env.params["grasp"]
    log = []

    def record(obs, cmd):
        rel = {(s, o): env.pinch_pos(s) - env.grasp_point(o) for s in ("left", "right") for o in env.objects}
        log.append((np.asarray(cmd.gripper, float).copy(), rel, dict(env.held)))

    ok, _ = run_demonstration(env, 0, record=record)
    assert ok
    rest = int(round(SLOW_SETTLE_S * env.control_hz))
    closes = 0
    for k in range(1, len(log) - 3):
        for i, side in enumerate(("left", "right")):
            if not (log[k][0][i] > g["close_threshold"] >= log[k - 1][0][i]):
                continue
            closes += 1
            held = log[k + 3][2][side]
            assert held is not None, f"{task}: the {side} hand closed at step {k} on nothing"
            before = np.array([log[j][1][(side, held)] for j in range(k - rest, k + 1)])
            assert np.linalg.norm(before - before[-1], axis=1).max() < 0.01, \
                f"{task}: the {side} hand moved against {held} in the {SLOW_SETTLE_S} s before closing at step {k}"
    assert closes > 0


def test_a_demonstrated_hang_lets_the_bag_go_at_the_hook(envs):
    # bag_packing names the hook as the bag's release point once the bag is packed: the demo's
    # first release (set down at the table) has no target, its last is at the hook
    env = envs["bag_packing"]
    ok, _ = run_demonstration(env, 0)
    assert ok
    bag = [r for r in env.releases if r["object"] == "bag"]
    assert len(bag) == 2 and bag[0]["target"] is None
    assert bag[-1]["target"] == "hook" and bag[-1]["target_cm"] < 1.0
    assert np.linalg.norm(bag[-1]["offset_cm"]) == pytest.approx(bag[-1]["target_cm"], abs=0.02)
    assert {r["object"] for r in env.releases} == {"bag", "sponge", "tape"}
