"""Every request is validated as docs/guide/serving.md says, every error echoes a valid ``seq``, and no
value in any field makes the request handler raise (which would end the session)."""

from __future__ import annotations

import copy

import msgpack
import numpy as np
import pytest

from mavp.robot.interface import Observation
from mavp.serve.assemble import ServeConfig, build_served_policy
from mavp.serve.gate import HandshakeLimiter
from mavp.serve.protocol import PROTOCOL, observation_message, pack
from mavp.serve.session import ServeSession

CAMERAS = ("head_left", "wrist_left", "wrist_right")
BAD = [None, True, False, -1, 0, 2**64 - 1, -(2**63), 1.5, float("nan"), float("inf"), "x", "", b"\x00", [], [1, 2],
       {}, {"k": 1}, {b"k": 1}, {1: 2}, np.zeros(3), np.zeros(18, np.float32), np.zeros((24, 32, 3), np.uint8),
       np.array([True]), np.zeros((2, 0)), {"__ndarray__": True, "dtype": "<f8", "shape": [3], "data": b"\0"}]


@pytest.fixture(scope="module")
def session(run):
    return ServeSession(build_served_policy(run, ServeConfig(pose_source="ground-truth")))


def _observation(seq: int, t: float) -> dict:
    rng = np.random.default_rng(seq)
    obs = Observation(time=t, images={c: rng.integers(0, 255, (24, 32, 3), dtype=np.uint8) for c in CAMERAS},
                      state=rng.normal(0, 0.2, 18), odom_pose=np.zeros(3), odom_time=t,
                      privileged={"base_pose_world": np.zeros(3)})
    return observation_message(obs, seq, privileged=True)


def _requests() -> dict[str, dict]:
    return {"observation": _observation(5, 1.0),
            "reset": {"type": "reset", "protocol": PROTOCOL, "seq": 5, "seed": 3},
            "ping": {"type": "ping", "protocol": PROTOCOL, "seq": 5}}


def _paths(msg: dict, prefix=()):
    for k, v in msg.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


def _set(msg: dict, path, value) -> dict:
    out = copy.deepcopy(msg)
    d = out
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    return out


def _drop(msg: dict, path) -> dict:
    out = copy.deepcopy(msg)
    d = out
    for k in path[:-1]:
        d = d[k]
    del d[path[-1]]
    return out


def _check(session, frame, kind: str, seq) -> dict:
    session.reset()  # each case on a fresh episode: an accepted odd value must not shape the next case
    reply = session.handle(frame, arrival=100.0)
    ok = {"observation": "command", "reset": "reset_done", "ping": "pong"}[kind]
    assert reply["type"] in (ok, "error"), reply
    if reply["type"] == "error":
        assert reply["seq"] == seq, (reply, seq)
        assert isinstance(reply["code"], str) and isinstance(reply["message"], str)
    return reply


def test_bad_values_in_every_field_answer_errors(session):
    answered = 0
    for kind, good in _requests().items():
        for path in _paths(good):
            for value in BAD:
                msg = _set(good, path, value)
                try:
                    frame = pack(msg)
                except (TypeError, ValueError):
                    continue
                valid_seq = path != ("seq",) or (isinstance(value, int) and not isinstance(value, bool)
                                                  and value >= 0)
                reply = _check(session, frame, kind, msg["seq"] if valid_seq else None)
                if path in (("type",), ("protocol",)) or not valid_seq:
                    assert reply["type"] == "error", (path, value, reply)
                answered += 1
            _check(session, pack(_drop(good, path)), kind, None if path == ("seq",) else 5)
        _check(session, pack({**good, "extra": 1}), kind, 5)
    assert answered >= 400
    reply = session.handle(pack(_observation(9, 2.0)), arrival=200.0)  # the session still works
    assert reply["type"] == "command" and reply["seq"] == 9


def test_ping_and_reset_are_validated_like_observations(session):
    def err(msg):
        reply = session.handle(pack(msg), arrival=1.0)
        assert reply["type"] == "error", reply
        return reply

    ping = {"type": "ping", "protocol": PROTOCOL, "seq": 4}
    assert session.handle(pack(ping))["type"] == "pong" and session.handle(pack(ping))["seq"] == 4
    assert err({**ping, "seq": "4"})["code"] == "bad_field"
    assert err({**ping, "seq": -4})["code"] == "bad_field"
    assert err({**ping, "seq": True})["code"] == "bad_field"
    assert err({k: v for k, v in ping.items() if k != "seq"})["code"] == "missing_key"
    r = err({**ping, "payload": 1})
    assert r["code"] == "unknown_key" and r["seq"] == 4 and "payload" in r["message"]
    r = err({"type": "reset", "protocol": PROTOCOL, "seq": 6, "seed": 1, "sed": 2})
    assert r["code"] == "unknown_key" and r["seq"] == 6
    r = err({"type": "reset", "protocol": PROTOCOL, "seq": 6, "seed": -1})
    assert r["code"] == "bad_field" and "seed" in r["message"]
    assert session.seed != -1


def test_errors_raised_while_decoding_echo_a_valid_seq(session):
    bad_array = {"__ndarray__": True, "dtype": "<f8", "shape": [18], "data": b"\0" * 8}
    frame = msgpack.packb({**_observation(11, 1.0), "state": bad_array}, default=lambda a: {
        "__ndarray__": True, "dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()})
    reply = session.handle(frame, arrival=1.0)
    assert reply["code"] == "bad_array" and reply["seq"] == 11
    reply = session.handle(pack({"type": "ping", "protocol": "mavp.serve/0", "seq": 12}))
    assert reply["code"] == "bad_protocol" and reply["seq"] == 12
    reply = session.handle(pack({"type": "observe", "protocol": PROTOCOL, "seq": 13}))
    assert reply["code"] == "unknown_type" and reply["seq"] == 13
    assert session.handle(b"\xc1")["seq"] is None


def test_the_handshake_limiter_admits_a_burst_then_a_rate_then_refuses():
    now = [0.0]
    lim = HandshakeLimiter(rate=10.0, burst=2, max_wait_s=0.25, clock=lambda: now[0])
    assert lim.admit() == 0.0 and lim.admit() == 0.0  # the burst
    waits = [lim.admit() for _ in range(3)]
    assert waits[:2] == pytest.approx([0.1, 0.2]) and waits[2] is None  # beyond max_wait: refused at once
    now[0] = 10.0  # a quiet while refills the burst
    assert lim.admit() == 0.0 and lim.admit() == 0.0
    assert HandshakeLimiter(rate=None, burst=1, max_wait_s=0.0).admit() == 0.0  # off


def test_ground_truth_sent_to_a_robot_server_is_refused_whatever_its_type():
    from mavp.serve.protocol import ObservationSpec, ProtocolError, parse_observation, unpack

    spec = ObservationSpec(cameras={c: (24, 32) for c in CAMERAS}, privileged=False)
    for value in (np.zeros(3), [1.0], {"base_pose_world": np.zeros(3)}, "x"):
        msg = unpack(pack({**_observation(1, 1.0), "privileged": value}))
        with pytest.raises(ProtocolError, match="only by a server started with") as info:
            parse_observation(msg, spec)
        assert info.value.code == "unknown_key"
    for value in (None, {}):  # no ground truth at all
        assert parse_observation(unpack(pack({**_observation(1, 1.0), "privileged": value})), spec)[0] == 1
