"""The wire format of ``mavp serve``: msgpack maps with explicitly encoded numpy arrays.

Conventions follow openpi's websocket policy server (binary msgpack frames, numpy arrays as
``{"__ndarray__": True, "dtype", "shape", "data"}`` maps, a metadata message on connect) and
LeRobot's async inference (every observation carries its capture time and a step number).
Nothing is pickled: an array's dtype comes from a short whitelist and its bytes are checked
against its shape before ``numpy.frombuffer`` sees them. ``docs/guide/serving.md`` is the reference
for every message; this module holds the encoding and the checks of a decoded observation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgpack
import numpy as np

from mavp.data.features import GT_BASE_POSE, STATE_DIM
from mavp.robot.interface import Command, Observation

PROTOCOL = "mavp.serve/1"
NDARRAY = "__ndarray__"
# little-endian (or byte-sized) dtypes only: what a robot sends and what a command holds
DTYPES = {"|u1": np.uint8, "|b1": np.bool_, "<i4": np.int32, "<i8": np.int64, "<f4": np.float32, "<f8": np.float64}
MAX_NDIM = 4
MAX_IMAGE_SIDE = 4096
COMMAND_KEYS = ("base_velocity", "torso", "arm", "gripper")

OBSERVATION_REQUIRED = ("type", "protocol", "seq", "time", "images", "state", "odom_pose")
OBSERVATION_OPTIONAL = ("odom_time", "privileged")
PRIVILEGED_KEYS = (GT_BASE_POSE,)  # "base_pose_world": simulator ground truth


class ProtocolError(ValueError):
    """A message that cannot be used; ``code`` names the kind of fault for the error reply."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


# ------------------------------------------------------------------------------ encoding
def _default(obj):
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        if arr.dtype.byteorder == ">" or (arr.dtype.byteorder == "=" and np.little_endian is False):
            arr = arr.astype(arr.dtype.newbyteorder("<"))
        if arr.dtype.str not in DTYPES:
            raise TypeError(f"cannot send a {arr.dtype} array; use one of {sorted(DTYPES)}")
        return {NDARRAY: True, "dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__} (send numbers, strings, lists, dicts, numpy arrays)")


def _decode_array(d: dict) -> np.ndarray:
    dtype, shape, data = d.get("dtype"), d.get("shape"), d.get("data")
    if set(d) != {NDARRAY, "dtype", "shape", "data"}:
        raise ProtocolError("bad_array", f"an array map has exactly the keys {NDARRAY}, dtype, shape, data; got "
                                         f"{sorted(d)}")
    if dtype not in DTYPES:
        raise ProtocolError("bad_array", f"array dtype {dtype!r} is not one of {sorted(DTYPES)}")
    if (not isinstance(shape, list | tuple) or len(shape) > MAX_NDIM
            or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)):
        raise ProtocolError("bad_array", f"array shape must be a list of at most {MAX_NDIM} non-negative ints, "
                                         f"got {shape!r}")
    if not isinstance(data, bytes):
        raise ProtocolError("bad_array", f"array data must be msgpack bin bytes, got {type(data).__name__}")
    want = math.prod(shape) * np.dtype(DTYPES[dtype]).itemsize
    if len(data) != want:
        raise ProtocolError("bad_array", f"array of shape {list(shape)} {dtype} needs {want} bytes, got {len(data)}")
    return np.frombuffer(data, dtype=DTYPES[dtype]).reshape(shape)


def _object_hook(d: dict):
    if NDARRAY in d:
        return _decode_array(d)
    return d


def pack(message: dict) -> bytes:
    """A message map -> one binary frame."""
    return msgpack.packb(message, default=_default, use_bin_type=True)


def unpack(frame) -> dict:
    """One frame -> a message map (arrays decoded, read-only); ``ProtocolError`` if it is not one."""
    if isinstance(frame, str):
        raise ProtocolError("bad_frame", "send binary msgpack frames; got a text frame")
    try:
        msg = msgpack.unpackb(frame, object_hook=_object_hook, raw=False, strict_map_key=True)
    except ProtocolError:
        raise
    except Exception as exc:  # msgpack raises several types for truncated / invalid data
        reason = f"{type(exc).__name__}: {exc}"
        raise ProtocolError("bad_msgpack", f"could not decode the frame as msgpack: {reason}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("bad_message", f"a message is a msgpack map; got {type(msg).__name__}")
    return msg


def check_protocol(msg: dict) -> str:
    """The message's type, after checking its protocol version."""
    protocol = msg.get("protocol")
    if not (isinstance(protocol, str) and protocol == PROTOCOL):
        raise ProtocolError("bad_protocol", f"protocol {_short(protocol)} is not this server's {PROTOCOL!r}")
    kind = msg.get("type")
    if not isinstance(kind, str):
        raise ProtocolError("bad_message", f"message 'type' must be a string, got {_short(kind)}")
    return kind


def _short(value) -> str:
    """A value for an error line: arrays by dtype and shape, anything else cut to 60 characters."""
    if isinstance(value, np.ndarray):
        return f"an array {value.dtype} {list(value.shape)}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _keys(keys) -> list[str]:
    """Map keys (str, or bytes from another client's msgpack) for an error line, in a stable order."""
    return sorted(k if isinstance(k, str) else repr(k) for k in keys)


def valid_seq(value) -> int | None:
    """``value`` if it is a usable ``seq`` (an int >= 0, not a bool), else None."""
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def peek_seq(frame) -> int | None:
    """The ``seq`` of a frame that failed to decode as a message (a bad array inside, say), if it
    has a valid one: the error reply echoes it. Arrays are not decoded here."""
    if isinstance(frame, str):
        return None
    try:
        msg = msgpack.unpackb(frame, raw=False, strict_map_key=False)
    except Exception:  # not msgpack at all: no seq to echo
        return None
    return valid_seq(msg.get("seq")) if isinstance(msg, dict) else None


# ------------------------------------------------------------------------------ ping, reset
REQUEST_KEYS = {"ping": ("type", "protocol", "seq"), "reset": ("type", "protocol", "seq")}
REQUEST_OPTIONAL = {"ping": (), "reset": ("seed",)}
SEED_MAX = 2**64 - 1  # what numpy and torch generators accept, and the largest msgpack int


def _check_keys(msg: dict, kind: str, required, optional) -> int:
    missing = [k for k in required if k not in msg]
    if missing:
        raise ProtocolError("missing_key", f"{kind} lacks {missing}")
    unknown = _keys(set(msg) - set(required) - set(optional))
    if unknown:
        raise ProtocolError("unknown_key", f"{kind} has unknown keys {unknown} (allowed: {list(required + optional)})")
    seq = valid_seq(msg["seq"])
    if seq is None:
        raise ProtocolError("bad_field", f"seq must be a non-negative int, got {_short(msg['seq'])}")
    return seq


def parse_request(msg: dict, kind: str) -> tuple[int, dict]:
    """A decoded ``ping`` or ``reset`` -> (seq, its fields), or ``ProtocolError`` naming the fault."""
    seq = _check_keys(msg, kind, REQUEST_KEYS[kind], REQUEST_OPTIONAL[kind])
    fields = {}
    if kind == "reset":
        seed = msg.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= SEED_MAX):
            raise ProtocolError("bad_field", f"reset seed must be an int in 0..2**64-1 or absent, got {_short(seed)}")
        fields["seed"] = seed
    return seq, fields


# ------------------------------------------------------------------------------ observation
@dataclass(frozen=True)
class ObservationSpec:
    """What the server accepts. ``cameras``: name -> (H, W) or None (any size up to
    ``MAX_IMAGE_SIDE``); ``privileged``: simulator ground truth is accepted (and required)."""

    cameras: dict[str, tuple[int, int] | None]
    privileged: bool = False

    def to_dict(self) -> dict:
        return {"cameras": {c: (None if s is None else {"height": s[0], "width": s[1]}) for c, s in
                            self.cameras.items()},
                "state_dim": STATE_DIM, "privileged": list(PRIVILEGED_KEYS) if self.privileged else []}


def _number(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProtocolError("bad_field", f"{name} must be a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ProtocolError("bad_value", f"{name} must be finite, got {v}")
    return v


def _vector(value, dim: int, name: str) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise ProtocolError("bad_field", f"{name} must be an encoded numpy array of shape ({dim},), got "
                                         f"{type(value).__name__}")
    if value.dtype not in (np.float32, np.float64):
        raise ProtocolError("bad_dtype", f"{name} must be float32 or float64, got {value.dtype}")
    if value.shape != (dim,):
        raise ProtocolError("bad_shape", f"{name} must have shape ({dim},), got {value.shape}")
    if not np.all(np.isfinite(value)):
        raise ProtocolError("bad_value", f"{name} contains NaN or inf: {value.tolist()}")
    return value.astype(np.float64)


def _image(value, name: str, size: tuple[int, int] | None) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise ProtocolError("bad_field", f"image {name!r} must be an encoded numpy array, got {type(value).__name__}")
    if value.dtype != np.uint8:
        raise ProtocolError("bad_dtype", f"image {name!r} must be uint8, got {value.dtype}")
    if value.ndim != 3 or value.shape[2] != 3:
        raise ProtocolError("bad_shape", f"image {name!r} must be (H, W, 3) RGB, got shape {value.shape}")
    h, w = value.shape[:2]
    if size is not None and (h, w) != tuple(size):
        raise ProtocolError("bad_image_size", f"image {name!r} is {w}x{h} (WxH); the run's calibration says "
                                              f"{size[1]}x{size[0]} (send unresized camera images)")
    if size is None and not (1 <= h <= MAX_IMAGE_SIDE and 1 <= w <= MAX_IMAGE_SIDE):
        raise ProtocolError("bad_image_size", f"image {name!r} is {w}x{h}; sides must be 1..{MAX_IMAGE_SIDE}")
    return value


def parse_observation(msg: dict, spec: ObservationSpec) -> tuple[int, Observation]:
    """A decoded ``observation`` message -> (seq, Observation), or ``ProtocolError`` naming
    the first fault. Timestamps are checked against the session by the caller."""
    seq = _check_keys(msg, "observation", OBSERVATION_REQUIRED, OBSERVATION_OPTIONAL)
    t = _number(msg["time"], "time")
    odom_time = msg.get("odom_time")
    odom_time = None if odom_time is None else _number(odom_time, "odom_time")
    images = msg["images"]
    if not isinstance(images, dict):
        raise ProtocolError("bad_field", f"images must be a map camera -> (H, W, 3) uint8, got {type(images).__name__}")
    lacking = [c for c in spec.cameras if c not in images]
    extra = _keys(set(images) - set(spec.cameras))
    if lacking or extra:
        raise ProtocolError("bad_cameras", f"images must hold exactly the cameras {list(spec.cameras)}; "
                                           f"missing {lacking}, unexpected {extra}")
    images = {c: _image(images[c], c, spec.cameras[c]) for c in spec.cameras}
    state = _vector(msg["state"], STATE_DIM, "state")
    odom = _vector(msg["odom_pose"], 3, "odom_pose")
    privileged = {}
    p = msg.get("privileged")
    if spec.privileged:
        if not isinstance(p, dict) or GT_BASE_POSE not in p:
            raise ProtocolError("missing_key", "this server uses simulator ground truth (--pose-source ground-truth): "
                                               f"send privileged.{GT_BASE_POSE}")
        unknown = _keys(set(p) - set(PRIVILEGED_KEYS))
        if unknown:
            raise ProtocolError("unknown_key", f"privileged has unknown keys {unknown} (allowed: "
                                               f"{list(PRIVILEGED_KEYS)})")
        privileged = {GT_BASE_POSE: _vector(p[GT_BASE_POSE], 3, f"privileged.{GT_BASE_POSE}")}
    elif p is not None and not (isinstance(p, dict) and not p):  # absent, null or {} is no ground truth
        raise ProtocolError("unknown_key", "privileged ground truth is accepted only by a server started with "
                                           "--pose-source ground-truth (simulation)")
    obs = Observation(time=t, images=images, state=state, odom_pose=odom, privileged=privileged, odom_time=odom_time)
    return seq, obs


# ------------------------------------------------------------------------------ messages
def observation_message(obs: Observation, seq: int, privileged: bool = False) -> dict:
    """The client side of ``parse_observation``: an ``Observation`` -> an observation map."""
    msg = {"type": "observation", "protocol": PROTOCOL, "seq": int(seq), "time": float(obs.time),
           "images": {c: np.asarray(im) for c, im in obs.images.items()},
           "state": np.asarray(obs.state, np.float64), "odom_pose": np.asarray(obs.odom_pose, np.float64)}
    if obs.odom_time is not None:
        msg["odom_time"] = float(obs.odom_time)
    if privileged:
        msg["privileged"] = {k: np.asarray(obs.privileged[k], np.float64) for k in PRIVILEGED_KEYS}
    return msg


def command_fields(cmd: Command) -> dict[str, np.ndarray]:
    return {k: np.asarray(getattr(cmd, k), np.float64) for k in COMMAND_KEYS}


def command_from_fields(fields: dict) -> Command:
    """A reply's command maps -> ``Command`` (which checks sizes and finiteness)."""
    return Command(**{k: np.asarray(fields[k], np.float64) for k in COMMAND_KEYS})


def error_message(code: str, message: str, seq: int | None = None) -> dict:
    return {"type": "error", "protocol": PROTOCOL, "seq": seq, "code": code, "message": message}
