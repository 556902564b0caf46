"""A short simulated episode, and the robot files and ROS bags the import tests make from it.

One episode (15 control steps, 64x48 head and 32x24 wrist images) is simulated once per test
process and shared by the rosbag, LeRobot and calibration-check tests.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
import yaml

os.environ.setdefault("MUJOCO_GL", "egl")

from mavp.data import features as F  # noqa: E402
from mavp.geometry import interpolate_pose2d  # noqa: E402

TASK = "drawer_packing"
STEPS = 15
HEAD_SIZE = (64, 48)   # W, H
WRIST_SIZE = (32, 24)
EPOCH = 1_700_000_000.0  # header stamps on a wall clock, as on a robot
EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "robot"


def sim_params() -> dict:
    from mavp.sim.params import load_sim_params

    params = load_sim_params()
    params["cameras"]["head_size"] = list(HEAD_SIZE)
    params["cameras"]["wrist_size"] = list(WRIST_SIZE)
    params["textures"]["size"] = 64  # a faster scene build; the tests need no fine texture
    return params


@functools.lru_cache(maxsize=1)
def sim_episode() -> dict:
    """{"times" (T,), "state" (T, 18), "odom" (T, 3), "images" cam -> (T, H, W, 3), features
    of the commands, "calibration" (the simulator's calibration_dict), "urdf", "qpos", "control_hz"}."""
    from mavp.robot.interface import Command
    from mavp.sim.env import SimEnv
    from mavp.sim.record import calibration_dict

    env = SimEnv(TASK, params=sim_params(), render=True)
    try:
        obs = env.reset(seed=3)
        home = env.task.home_posture()
        rows: dict[str, list] = {"times": [], "state": [], "odom": [], "qpos": [], "base": []}
        cmds: dict[str, list] = {F.ACTION: []}
        images: dict[str, list] = {c: [] for c in env.camera_names}
        for k in range(STEPS):
            arm = np.asarray(home["arm"], float) + 0.25 * np.sin(0.4 * k) * np.r_[np.ones(7), -np.ones(7)]
            cmd = Command(base_velocity=np.array([0.15, 0.05, 0.25]), torso=np.asarray(home["torso"], float),
                          arm=arm, gripper=np.array([min(1.0, k / 10), 0.0]))
            rows["times"].append(obs.time)
            rows["state"].append(obs.state)
            rows["odom"].append(obs.odom_pose)
            rows["qpos"].append(obs.privileged[F.GT_SIM_QPOS])
            rows["base"].append(obs.privileged[F.GT_BASE_POSE])
            for cam in images:
                images[cam].append(obs.images[cam])
            for key, value in cmd.as_features().items():
                cmds[key].append(value)
            env.apply(cmd)
            obs = env.observe()
        return {"times": np.asarray(rows["times"]), "state": np.asarray(rows["state"], np.float64),
                "odom": np.asarray(rows["odom"], np.float64), "qpos": np.asarray(rows["qpos"]),
                "base": np.asarray(rows["base"]),
                "images": {c: np.stack(v) for c, v in images.items()},
                **{k: np.asarray(cmds[F.ACTION], np.float64)[:, part] for k, part in F.ACTION_PARTS.items()},
                "calibration": calibration_dict(env), "urdf": env.robot.to_urdf(), "control_hz": env.control_hz}
    finally:
        env.close()


def write_robot_files(folder: Path, episode: dict, robot_overrides: dict | None = None,
                      calibration_overrides: dict | None = None) -> Path:
    """calibration.yaml (from the simulator's calibration, 4x4 extrinsics, COLMAP pixels),
    robot.urdf and robot.yaml (the example's, with overrides) in folder; returns robot.yaml."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "robot.urdf").write_text(episode["urdf"])
    c = episode["calibration"]
    calib = {"schema": "mavp.calibration/1", "pixel_convention": "colmap",
             "robot": {**{k: v for k, v in c["robot"].items()}, "urdf": "robot.urdf"},
             "cameras": {n: {k: v for k, v in cam.items()} for n, cam in c["cameras"].items()},
             "stereo": {**c["stereo"], "rectify": False}}
    for key, value in (calibration_overrides or {}).items():
        calib[key] = value
    (folder / "calibration.yaml").write_text(yaml.safe_dump(calib, sort_keys=False))
    robot = yaml.safe_load((EXAMPLES / "robot.yaml").read_text())
    robot["calibration"] = "calibration.yaml"
    robot.update(robot_overrides or {})
    path = folder / "robot.yaml"
    path.write_text(yaml.safe_dump(robot, sort_keys=False))
    return path


# --------------------------------------------------------------------------------- bags

def _jittered(n: int, period: float, sigma: float, rng: np.random.Generator, offset: float = 0.0) -> np.ndarray:
    return offset + np.arange(n) * period + np.clip(rng.normal(0.0, sigma, n), -2.5 * sigma, 2.5 * sigma)


def bag_messages(episode: dict, rng: np.random.Generator, drop: dict[str, list[int]] | None = None,
                 cut: tuple[str, float, float] | None = None) -> list[tuple[str, str, float, float, dict]]:
    """(topic, msgtype, header stamp s or None, record time s, fields) for the episode.

    Cameras at the control rate with 2 ms jitter, joint states at 50 Hz, odometry at 30 Hz,
    commands at the control rate 3 ms after each step. ``drop``: topic -> message indices to
    leave out; ``cut``: (topic, start s, end s) removes that topic's messages in the window."""
    dt = 1.0 / episode["control_hz"]
    t_end = episode["times"][-1]
    out = []
    topics = {F.HEAD_LEFT: "/head/left/image_raw", F.HEAD_RIGHT: "/head/right/image_raw",
              F.WRIST_LEFT: "/wrist/left/image_raw", F.WRIST_RIGHT: "/wrist/right/image_raw"}
    for cam, topic in topics.items():
        stamps = _jittered(STEPS, dt, 0.002, rng)
        for k, t in enumerate(stamps):
            img = episode["images"][cam][k]
            out.append((topic, "sensor_msgs/msg/Image", t, t + 0.004,
                        {"height": img.shape[0], "width": img.shape[1], "encoding": "rgb8", "step": img.shape[1] * 3,
                         "data": img}))
    # Joint states at 50 Hz over the episode (and a little past its last frame).
    n = int(round(t_end / 0.02)) + 3
    stamps = _jittered(n, 0.02, 0.001, rng)
    state = episode["state"]
    for t in stamps:
        s = np.array([np.interp(t, episode["times"], state[:, d]) for d in range(state.shape[1])])
        names = ([f"left_j{i}" for i in range(1, 8)] + [f"right_j{i}" for i in range(1, 8)]
                 + ["torso_lift", "torso_yaw", "left_finger_a_joint", "left_finger_b_joint",
                    "right_finger_a_joint", "right_finger_b_joint"])
        grip = s[14:16] * 0.04
        pos = np.r_[s[:14], s[16:18], grip[0], grip[0], grip[1], grip[1]]
        out.append(("/joint_states", "sensor_msgs/msg/JointState", t, t + 0.002, {"name": names, "position": pos}))
    n = int(round(t_end * 30)) + 3
    stamps = _jittered(n, 1 / 30, 0.002, rng)
    poses = interpolate_pose2d(episode["times"], episode["odom"], stamps, extrapolate="clamp")
    for t, p in zip(stamps, poses, strict=True):
        out.append(("/odom", "nav_msgs/msg/Odometry", t, t + 0.003, {"pose": p}))
    for k in range(STEPS):
        t = k * dt + 0.003
        out.append(("/cmd_vel", "geometry_msgs/msg/Twist", None, t, {"twist": episode[F.BASE_VELOCITY][k]}))
        names = ([f"left_j{i}" for i in range(1, 8)] + [f"right_j{i}" for i in range(1, 8)]
                 + ["left_gripper", "right_gripper", "torso_lift", "torso_yaw"])
        pos = np.r_[episode[F.ARM][k], episode[F.GRIPPER][k], episode[F.TORSO][k]]
        out.append(("/arm_command", "sensor_msgs/msg/JointState", t, t, {"name": names, "position": pos}))
    drop = drop or {}
    counters: dict[str, int] = {}
    kept = []
    for m in out:
        k = counters.get(m[0], 0)
        counters[m[0]] = k + 1
        if k in drop.get(m[0], []):
            continue
        if cut is not None and m[0] == cut[0] and cut[1] <= m[3] < cut[2]:
            continue
        kept.append(m)
    return sorted(kept, key=lambda m: m[3])


def _message(ts, msgtype: str, stamp: float | None, fields: dict, ros1: bool):
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]
    t = EPOCH + (stamp or 0.0)
    sec = int(np.floor(t))
    header_kw = {"stamp": Time(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000), "frame_id": "base"}
    if ros1:
        header_kw["seq"] = 0
    header = T["std_msgs/msg/Header"](**header_kw)
    if msgtype == "sensor_msgs/msg/Image":
        return T[msgtype](header=header, height=fields["height"], width=fields["width"], encoding=fields["encoding"],
                          is_bigendian=0, step=fields["step"], data=np.ascontiguousarray(fields["data"]).reshape(-1))
    if msgtype == "sensor_msgs/msg/JointState":
        pos = np.asarray(fields["position"], np.float64)
        return T[msgtype](header=header, name=list(fields["name"]), position=pos, velocity=np.zeros(0),
                          effort=np.zeros(0))
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    if msgtype == "geometry_msgs/msg/Twist":
        v = fields["twist"]
        return T[msgtype](linear=V3(x=v[0], y=v[1], z=0.0), angular=V3(x=0.0, y=0.0, z=v[2]))
    if msgtype == "nav_msgs/msg/Odometry":
        x, y, yaw = fields["pose"]
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                           orientation=Q(x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)))
        pwc = T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36))
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=V3(x=0.0, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36))
        return T[msgtype](header=header, child_frame_id="base_link", pose=pwc, twist=twist)
    if msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":  # robot_localization's output
        x, y, yaw = fields["pose"]
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                           orientation=Q(x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)))
        return T[msgtype](header=header, pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose,
                                                                                        covariance=np.zeros(36)))
    raise ValueError(msgtype)


def write_bag(path: Path, messages, fmt: str = "mcap") -> Path:
    """Write messages (``bag_messages``) as a ROS 2 bag (fmt "mcap" or "sqlite3") or a ROS 1
    bag (fmt "ros1", path ending in .bag) with the real rosbags writers."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = fmt == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
    with writer:
        conns = {}
        for topic, msgtype, stamp, recorded, fields in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            msg = _message(ts, msgtype, stamp, fields, ros1)
            data = ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)
            writer.write(conns[topic], int(round((EPOCH + recorded) * 1e9)), data)
    return path
