"""Reading ROS 1 (.bag) and ROS 2 (MCAP or sqlite3) bags with ``rosbags``, no ROS install.

One bag is one episode. Supported message types: cameras ``sensor_msgs/msg/Image`` (rgb8, bgr8,
rgba8, bgra8, mono8, bayer_*8) and ``sensor_msgs/msg/CompressedImage`` (JPEG, PNG); joint and
gripper signals ``sensor_msgs/msg/JointState`` (components by joint name) or
``std_msgs/msg/Float{32,64}MultiArray`` (components by index); odometry ``nav_msgs/msg/Odometry``,
``geometry_msgs/msg/PoseStamped`` or ``geometry_msgs/msg/PoseWithCovarianceStamped`` (planar x, y, yaw
of the pose); base velocity
``geometry_msgs/msg/Twist`` or ``TwistStamped`` (linear.x, linear.y, angular.z).

Timestamps: the message header's stamp (``clock: header``, the default) where the message has
one and it is set, else the time the bag recorded it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mavp.data.errors import DatasetError
from mavp.importers.config import RobotConfig, Signal
from mavp.importers.episode import RawEpisode, RawStream, pick_components

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
VECTOR_TYPES = ("sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray")
POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")
_POSE_WITH_COVARIANCE = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped")  # msg.pose.pose
TWIST_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
_BAYER = {"bayer_rggb8": cv2.COLOR_BayerRG2RGB, "bayer_bggr8": cv2.COLOR_BayerBG2RGB,
          "bayer_gbrg8": cv2.COLOR_BayerGB2RGB, "bayer_grbg8": cv2.COLOR_BayerGR2RGB}


class BagError(DatasetError, ValueError):
    """A bag is unreadable, lacks a topic, or holds a message mavp cannot use; names the bag."""


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise BagError("reading ROS bags needs the rosbags package: pip install 'mavp[ros]'") from None
    return AnyReader, AnyReaderError, Stores, get_typestore


def is_bag(path: Path) -> bool:
    return (path.is_file() and path.suffix in (".bag", ".mcap", ".db3")) or (path / "metadata.yaml").is_file()


def find_bags(source: Path) -> list[Path]:
    """The bags under SOURCE: itself when it is a bag (a .bag file, a ROS 2 bag folder, or a
    .mcap / .db3 file), else every bag directly inside it, sorted by name."""
    if is_bag(source):
        return [source]
    if source.is_dir():
        return sorted(p for p in source.iterdir() if is_bag(p))
    return []


def _open(path: Path):
    AnyReader, AnyReaderError, Stores, get_typestore = _rosbags()
    reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
    try:
        reader.open()
    except Exception as e:  # rosbags raises reader-specific errors (ReaderError, AnyReaderError, OSError)
        raise BagError(f"{path}: not a readable ROS bag ({type(e).__name__}: {e})") from None
    return reader


def _check_topics(path: Path, reader, config: RobotConfig) -> dict[str, str]:
    """topic -> message type for every topic the config names; BagError on a missing topic or
    a message type that does not fit the signal."""
    topics = {topic: info.msgtype for topic, info in reader.topics.items()}
    for signal in config.signals():
        if signal.kind != "topic":
            raise BagError(f"{config.path}: {signal.key} names feature {signal.source!r}; a bag needs topic:")
        if signal.source not in topics:
            raise BagError(f"{path}: topic {signal.source} ({signal.key}) is not in the bag; it has "
                           f"{sorted(topics)}")
        msgtype = topics[signal.source]
        allowed = (IMAGE_TYPES if signal.key.startswith("cameras.") else POSE_TYPES if signal.key == "odometry"
                   else TWIST_TYPES if signal.key == "base_velocity" else VECTOR_TYPES)
        if msgtype not in allowed:
            raise BagError(f"{path}: topic {signal.source} ({signal.key}) carries {msgtype}; use one of {allowed}")
    return topics


def _stamp(msg, recorded_ns: int, clock: str) -> float:
    header = getattr(msg, "header", None)
    if clock == "header" and header is not None:
        t = header.stamp.sec + 1e-9 * header.stamp.nanosec
        if t > 0:
            return float(t)
    return recorded_ns * 1e-9


def _yaw(q) -> float:
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def read_bag(path: Path, config: RobotConfig, progress: Callable[[int], None] | None = None) -> RawEpisode:
    """First pass over a bag: every signal's stamps and values, the cameras' frame stamps."""
    path = Path(path)
    reader = _open(path)
    try:
        topics = _check_topics(path, reader, config)
        by_topic: dict[str, list[Signal]] = {}
        for signal in config.signals():
            by_topic.setdefault(signal.source, []).append(signal)
        times: dict[str, list[float]] = {s.key: [] for s in config.signals()}
        values: dict[str, list[np.ndarray]] = {s.key: [] for s in config.signals()}
        picked: dict[tuple[str, tuple], list[int]] = {}
        lacking = {s.key: 0 for s in config.signals()}        # messages without the signal's components
        seen_names: dict[str, set[str]] = {}                  # JointState topic -> every joint name it carried
        conns = [c for c in reader.connections if c.topic in by_topic]
        count = 0
        for conn, recorded, rawdata in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(rawdata, conn.msgtype)
            except Exception as e:  # a truncated or foreign message: rosbags raises assorted errors
                raise BagError(f"{path}: message {count} on {conn.topic} cannot be decoded "
                               f"({type(e).__name__}: {e})") from None
            t = _stamp(msg, recorded, config.clock)
            if topics[conn.topic] == "sensor_msgs/msg/JointState":
                seen_names.setdefault(conn.topic, set()).update(msg.name)
            for signal in by_topic[conn.topic]:
                value = _values(path, msg, topics[conn.topic], signal, picked)
                if value is None:
                    lacking[signal.key] += 1
                else:
                    times[signal.key].append(t)
                    values[signal.key].append(value)
            count += 1
            if progress is not None and count % 200 == 0:
                progress(200)
        if progress is not None:
            progress(count % 200)
    finally:
        reader.close()
    for signal in config.signals():
        if not times[signal.key]:
            raise BagError(_no_samples(path, signal, topics[signal.source], lacking[signal.key],
                                       seen_names.get(signal.source, set())))
    streams = {}
    for signal in config.signals():
        t = np.asarray(times[signal.key], np.float64)
        if signal.key.startswith("cameras."):
            streams[signal.key] = RawStream(t)
        else:
            v = np.asarray(values[signal.key], np.float64).reshape(len(t), -1)
            streams[signal.key] = RawStream(t, v)
    camera_topics = {camera: s.source for camera, s in config.cameras.items()}

    def load_images(camera: str, indices: np.ndarray) -> np.ndarray:
        return _load_images(path, camera_topics[camera], np.asarray(indices))

    skipped = {s.describe(): n for s in config.signals() if (n := lacking[s.key])}
    return RawEpisode(name=str(path), streams=streams, load_images=load_images, task=None,
                      source={"bag": str(path), "messages": count,
                              "messages_without_the_signal": skipped})


def _no_samples(path: Path, signal: Signal, msgtype: str, lacking: int, seen: set[str]) -> str:
    """Why a signal got no sample from its topic, naming the episode, topic and joints."""
    where = f"episode {path}: {signal.describe()}"
    if msgtype == "sensor_msgs/msg/JointState" and lacking:
        missing = sorted(str(n) for n in signal.names if not isinstance(n, int) and n not in seen)
        if missing:
            return (f"{where}: joint(s) {missing} are in none of its {lacking} messages; "
                    f"the topic carries {sorted(seen)}")
        return (f"{where}: no single message of its {lacking} carries all of {list(signal.names)} "
                f"(give each group of joints published together its own signal)")
    return f"{where}: the topic has no message"


def _values(path: Path, msg, msgtype: str, signal: Signal, picked: dict) -> np.ndarray | None:
    """The signal's components in one message (None: the message does not carry them all, as
    when a driver publishes arm and gripper joints in separate JointState messages)."""
    if signal.key.startswith("cameras."):
        return np.zeros(0)
    if msgtype in POSE_TYPES:
        pose = msg.pose.pose if msgtype in _POSE_WITH_COVARIANCE else msg.pose
        return np.array([pose.position.x, pose.position.y, _yaw(pose.orientation)])
    if msgtype in TWIST_TYPES:
        tw = msg.twist if msgtype == "geometry_msgs/msg/TwistStamped" else msg
        return np.array([tw.linear.x, tw.linear.y, tw.angular.z])
    if msgtype == "sensor_msgs/msg/JointState":
        names = tuple(msg.name)
        if not all(isinstance(n, int) or n in names for n in signal.names):
            return None
        key = (signal.key, names)
        if key not in picked:
            picked[key] = pick_components(names, signal.names, f"{path}: {signal.describe()}")
        position = np.asarray(msg.position, np.float64)
        if position.size != len(names):
            raise BagError(f"{path}: {signal.source} has {len(names)} joint names but {position.size} positions")
        return position[picked[key]]
    data = np.asarray(msg.data, np.float64)  # Float{32,64}MultiArray: components by index
    idx = pick_components([str(i) for i in range(data.size)], signal.names, f"{path}: {signal.describe()}")
    return data[idx]


def _load_images(path: Path, topic: str, indices: np.ndarray) -> np.ndarray:
    """Second pass: decode the frames of ``topic`` at message positions ``indices`` (any order)."""
    wanted = set(indices.tolist())
    decoded: dict[int, np.ndarray] = {}
    reader = _open(path)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        for k, (conn, _, rawdata) in enumerate(reader.messages(connections=conns)):
            if k in wanted:
                msg = reader.deserialize(rawdata, conn.msgtype)
                decoded[k] = decode_image(msg, conn.msgtype, f"{path}: {topic} message {k}")
            if len(decoded) == len(wanted):
                break
    finally:
        reader.close()
    missing = wanted - set(decoded)
    if missing:
        raise BagError(f"{path}: {topic} ended before message {min(missing)}")
    return np.stack([decoded[i] for i in indices.tolist()])


def decode_image(msg: Any, msgtype: str, where: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB from an Image or CompressedImage message."""
    if msgtype == "sensor_msgs/msg/CompressedImage":
        bgr = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise BagError(f"{where}: compressed image ({msg.format!r}) cannot be decoded")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    enc = msg.encoding.lower()
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3}
    channels.update({k: 1 for k in _BAYER})
    if enc not in channels:
        raise BagError(f"{where}: image encoding {msg.encoding!r} is not supported (use rgb8, bgr8, rgba8, "
                       "bgra8, mono8, bayer_*8 or CompressedImage)")
    c = channels[enc]
    data = np.asarray(msg.data, np.uint8)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if step < w * c or data.size < h * step:
        raise BagError(f"{where}: {data.size} bytes do not hold a {w}x{h} {enc} image (step {step})")
    img = data[:h * step].reshape(h, step)[:, :w * c].reshape(h, w, c)
    if enc in ("rgb8", "8uc3"):
        return np.ascontiguousarray(img)
    if enc == "bgr8":
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if enc == "rgba8":
        return cv2.cvtColor(img, cv2.COLOR_RGBA2RGB)
    if enc == "bgra8":
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    if enc in _BAYER:
        return cv2.cvtColor(img[..., 0], _BAYER[enc])
    return cv2.cvtColor(img[..., 0], cv2.COLOR_GRAY2RGB)
