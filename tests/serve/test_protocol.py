"""The wire format and the observation checks, without a network or a policy."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from mavp.robot.interface import Observation
from mavp.serve.protocol import (
    PROTOCOL,
    ObservationSpec,
    ProtocolError,
    observation_message,
    pack,
    parse_observation,
    unpack,
)

SPEC = ObservationSpec(cameras={"head_left": (24, 32), "wrist_left": None})


def _obs(rng=None, t=1.0) -> Observation:
    rng = rng or np.random.default_rng(0)
    return Observation(time=t, images={"head_left": rng.integers(0, 255, (24, 32, 3), dtype=np.uint8),
                                       "wrist_left": rng.integers(0, 255, (10, 12, 3), dtype=np.uint8)},
                       state=rng.normal(size=18), odom_pose=np.array([0.1, -0.2, 0.3]))


def _roundtrip(msg: dict) -> dict:
    return unpack(pack(msg))


def test_arrays_round_trip_exactly_with_their_dtype_and_shape():
    rng = np.random.default_rng(1)
    arrays = {"u8": rng.integers(0, 255, (4, 5, 3), dtype=np.uint8), "f4": rng.normal(size=(3,)).astype(np.float32),
              "f8": rng.normal(size=(2, 7)), "i8": np.arange(5), "b": np.array([True, False]),
              "big_endian": np.arange(4, dtype=">f8"), "empty": np.zeros((0, 3))}
    back = _roundtrip({"a": arrays, "n": np.float64(2.5), "s": "x"})
    for k, v in arrays.items():
        assert back["a"][k].shape == v.shape and np.array_equal(back["a"][k], v), k
    assert back["a"]["big_endian"].dtype == np.dtype("<f8") and back["n"] == 2.5
    with pytest.raises(TypeError, match="cannot send"):
        pack({"a": np.array([object()], dtype=object)})
    with pytest.raises(TypeError, match="cannot encode"):
        pack({"a": {1, 2}})


@pytest.mark.parametrize("frame, code, match", [
    (b"\xc1\x00garbage", "bad_msgpack", "could not decode"),
    (b"\x92\x01", "bad_msgpack", "could not decode"),  # a truncated array
    ("a text frame", "bad_frame", "binary"),
    (msgpack.packb([1, 2, 3]), "bad_message", "map"),
    (msgpack.packb({"x": {"__ndarray__": True, "dtype": "|O", "shape": [1], "data": b"\0" * 8}}), "bad_array",
     "dtype"),
    (msgpack.packb({"x": {"__ndarray__": True, "dtype": "<f8", "shape": [3], "data": b"\0" * 16}}), "bad_array",
     "needs 24 bytes"),
    (msgpack.packb({"x": {"__ndarray__": True, "dtype": "<f8", "shape": [-1], "data": b""}}), "bad_array", "shape"),
    (msgpack.packb({"x": {"__ndarray__": True, "dtype": "<f8", "shape": [1], "data": b"\0" * 8, "extra": 1}}),
     "bad_array", "exactly the keys"),
])
def test_undecodable_frames_are_protocol_errors(frame, code, match):
    with pytest.raises(ProtocolError, match=match) as info:
        unpack(frame)
    assert info.value.code == code


def test_a_good_observation_parses_to_the_same_values():
    obs = _obs()
    seq, back = parse_observation(_roundtrip(observation_message(obs, 7)), SPEC)
    assert seq == 7 and back.time == obs.time and back.odom_time is None
    np.testing.assert_array_equal(back.state, obs.state)
    np.testing.assert_array_equal(back.images["head_left"], obs.images["head_left"])
    assert back.privileged == {}


def _bad(**change) -> dict:
    msg = _roundtrip(observation_message(_obs(), 1))
    for k, v in change.items():
        if v is KeyError:
            del msg[k]
        else:
            msg[k] = v
    return msg


@pytest.mark.parametrize("change, code, match", [
    ({"state": KeyError}, "missing_key", "lacks \\['state'\\]"),
    ({"odom_pos": np.zeros(3)}, "unknown_key", "odom_pos"),
    ({"seq": -1}, "bad_field", "seq"),
    ({"time": float("nan")}, "bad_value", "time must be finite"),
    ({"time": "now"}, "bad_field", "time must be a number"),
    ({"state": np.zeros(18, np.int64)}, "bad_dtype", "float32 or float64, got int64"),
    ({"state": np.zeros(16)}, "bad_shape", "shape \\(18,\\)"),
    ({"state": [0.0] * 18}, "bad_field", "encoded numpy array"),
    ({"odom_pose": np.array([0.0, np.nan, 0.0])}, "bad_value", "NaN"),
    ({"odom_pose": np.array([0.0, np.inf, 0.0])}, "bad_value", "NaN or inf"),
    ({"odom_time": float("inf")}, "bad_value", "odom_time"),
    ({"images": {"head_left": np.zeros((24, 32, 3), np.uint8)}}, "bad_cameras", "missing \\['wrist_left'\\]"),
    ({"images": {"head_left": np.zeros((24, 32, 3), np.uint8), "wrist_left": np.zeros((8, 8, 3), np.uint8),
                 "head_right": np.zeros((8, 8, 3), np.uint8)}}, "bad_cameras", "unexpected \\['head_right'\\]"),
    ({"images": {"head_left": np.zeros((24, 32, 3), np.float32), "wrist_left": np.zeros((8, 8, 3), np.uint8)}},
     "bad_dtype", "uint8"),
    ({"images": {"head_left": np.zeros((24, 32), np.uint8), "wrist_left": np.zeros((8, 8, 3), np.uint8)}},
     "bad_shape", "\\(H, W, 3\\)"),
    ({"images": {"head_left": np.zeros((48, 64, 3), np.uint8), "wrist_left": np.zeros((8, 8, 3), np.uint8)}},
     "bad_image_size", "64x48 .* 32x24"),
    ({"privileged": {"base_pose_world": np.zeros(3)}}, "unknown_key", "ground-truth"),
])
def test_each_fault_of_an_observation_is_named(change, code, match):
    with pytest.raises(ProtocolError, match=match) as info:
        parse_observation(_bad(**change), SPEC)
    assert info.value.code == code


def test_ground_truth_is_required_where_the_server_uses_it():
    spec = ObservationSpec(cameras=SPEC.cameras, privileged=True)
    obs = _obs()
    with pytest.raises(ProtocolError, match="base_pose_world"):
        parse_observation(_roundtrip(observation_message(obs, 1)), spec)
    obs.privileged = {"base_pose_world": np.array([1.0, 2.0, 0.5])}
    _, back = parse_observation(_roundtrip(observation_message(obs, 1, privileged=True)), spec)
    np.testing.assert_array_equal(back.privileged["base_pose_world"], [1.0, 2.0, 0.5])
    assert observation_message(obs, 1)["protocol"] == PROTOCOL
