"""The server cannot be hogged: idle and stalled sessions time out, stalled handshakes are
dropped, extra connections are refused before any websocket work, and no request ends a session.

Every socket here is on 127.0.0.1 and every wait is bounded."""

from __future__ import annotations

import base64
import os
import socket
import time

import numpy as np
import pytest

from mavp.robot.interface import Observation
from mavp.serve.assemble import ServeConfig, build_served_policy
from mavp.serve.client import PolicyClient, ServeError
from mavp.serve.protocol import PROTOCOL, pack, unpack
from mavp.serve.server import PolicyServer, TransportConfig


def _server(run, **transport) -> PolicyServer:
    served = build_served_policy(run, ServeConfig(pose_source="ground-truth"))
    return PolicyServer(served, TransportConfig(port=0, **transport)).start()


def _obs(t: float, rng) -> Observation:
    images = {c: rng.integers(0, 255, (24, 32, 3), dtype=np.uint8) for c in ("head_left", "wrist_left", "wrist_right")}
    return Observation(time=t, images=images, state=rng.normal(0, 0.2, 18), odom_pose=np.zeros(3),
                       privileged={"base_pose_world": np.zeros(3)})


def _raw(srv: PolicyServer, timeout: float = 8.0) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", srv.port), timeout=timeout)
    s.settimeout(timeout)
    return s


def _upgrade(s: socket.socket) -> bytes:
    """A websocket handshake by hand; -> the response head."""
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = s.recv(4096)
        assert chunk, head
        head += chunk
    return head


def _read_until_closed(s: socket.socket, limit_s: float) -> bytes:
    """Everything the server sends until it closes the connection (or ``limit_s`` passes: then fail)."""
    data, stop = b"", time.monotonic() + limit_s
    while time.monotonic() < stop:
        try:
            chunk = s.recv(65536)
        except TimeoutError:
            break
        except ConnectionResetError:
            return data
        if not chunk:
            return data
        data += chunk
    pytest.fail(f"the server kept the connection open for {limit_s} s")


def test_timeouts_default_to_a_few_seconds():
    t = TransportConfig()
    assert 0 < t.idle_timeout_s <= 10 and 0 < t.open_timeout_s <= 10
    with pytest.raises(ValueError, match="idle_timeout_s"):
        TransportConfig(idle_timeout_s=0)


def test_an_idle_client_is_closed_and_frees_the_session(run):
    srv = _server(run, idle_timeout_s=1.5)
    try:
        idle = PolicyClient(srv.uri, reply_deadline_s=2.0)
        assert idle.metadata["idle_timeout_s"] == 1.5
        with pytest.raises(ServeError, match="another robot session"):
            PolicyClient(srv.uri)
        stop = time.monotonic() + 8.0  # bounded: the idle one is closed after ~1 s
        while True:
            try:
                other = PolicyClient(srv.uri, reply_deadline_s=2.0)
                break
            except ServeError:
                assert time.monotonic() < stop, "the idle client still holds the session"
                time.sleep(0.2)
        with other:
            assert other.ping() is not None
            with pytest.raises(ServeError, match="closed the connection"):  # the idle one lost its session
                idle.act(_obs(0.0, np.random.default_rng(0)))
        # the idle one's next episode reconnects by itself once the session is free
        stop = time.monotonic() + 8.0  # (the server frees it a moment after the other client has gone)
        while True:
            try:
                assert idle.reset(seed=1)["type"] == "reset_done" and idle.ping() is not None
                break
            except ServeError as exc:
                assert "busy" in str(exc) and time.monotonic() < stop, exc
                time.sleep(0.1)
        idle.close()
    finally:
        srv.shutdown()


def test_a_session_silent_after_its_last_observation_times_out_too(run):
    """After the observation timeout's stop notice the server used to wait forever."""
    srv = _server(run, idle_timeout_s=1.0)
    try:
        client = PolicyClient(srv.uri, reply_deadline_s=2.0)
        assert client.act(_obs(0.0, np.random.default_rng(1))).ok
        stop = time.monotonic() + 8.0
        while True:
            try:
                PolicyClient(srv.uri).close()
                break
            except ServeError:
                assert time.monotonic() < stop, "a silent session still holds the server"
                time.sleep(0.2)
        client.close()
    finally:
        srv.shutdown()


def test_a_socket_stalled_mid_frame_is_closed(run):
    srv = _server(run, idle_timeout_s=1.0)
    try:
        s = _raw(srv)
        assert b" 101 " in _upgrade(s).split(b"\r\n")[0]
        # a masked binary frame announcing 1000 bytes, of which only 3 ever come
        s.sendall(b"\x82\xfe\x03\xe8" + b"\x01\x02\x03\x04" + b"abc")
        _read_until_closed(s, limit_s=8.0)
        s.close()
        with PolicyClient(srv.uri) as client:
            assert client.ping() is not None
    finally:
        srv.shutdown()


def test_a_stalled_handshake_is_dropped_after_the_open_timeout(run):
    srv = _server(run, open_timeout_s=1.0)
    try:
        s = _raw(srv)
        s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # and never the rest
        with PolicyClient(srv.uri) as client:  # a stalled handshake holds no session
            assert client.ping() is not None
            busy = _raw(srv)  # the same while a session is active
            busy.sendall(b"GET / HTTP/1.1\r\n")
            _read_until_closed(busy, limit_s=8.0)
            busy.close()
        _read_until_closed(s, limit_s=8.0)
        s.close()
    finally:
        srv.shutdown()


def test_while_a_session_is_active_other_connections_are_refused_before_the_websocket_handshake(run):
    srv = _server(run)
    try:
        with PolicyClient(srv.uri) as client:
            with pytest.raises(ServeError, match="HTTP 503 .*another robot session"):
                PolicyClient(srv.uri)
            s = _raw(srv)
            head = _upgrade(s)
            assert head.startswith(b"HTTP/1.1 503") and b"Retry-After" in head  # no 101, no websocket
            s.close()
            h = _raw(srv)
            h.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            assert _read_until_closed(h, limit_s=8.0).startswith(b"HTTP/1.1 200")
            h.close()
            assert client.ping() is not None
        assert srv.refused["busy"] == 2
    finally:
        srv.shutdown()


def test_a_connection_beyond_the_handshake_rate_waits_or_is_dropped(run):
    srv = _server(run, handshake_rate=1.0, handshake_burst=1, handshake_queue_s=0.5)
    try:
        with PolicyClient(srv.uri) as client:  # the burst
            outcomes = []
            for _ in range(4):  # one per second is allowed: these come faster
                try:
                    PolicyClient(srv.uri, connect_timeout_s=5.0)
                except ServeError as exc:
                    outcomes.append(str(exc))
            assert len(outcomes) == 4 and srv.refused["rate"] >= 1, (outcomes, srv.refused)
            assert client.ping() is not None
    finally:
        srv.shutdown()


def test_a_bad_reset_seed_is_an_error_and_the_session_goes_on(run):
    srv = _server(run)
    try:
        with PolicyClient(srv.uri, reply_deadline_s=2.0) as client:
            for seed in (-1, 1.5, "1", True):
                reply = client.send_raw(pack({"type": "reset", "protocol": PROTOCOL, "seq": 7, "seed": seed}))
                assert reply["type"] == "error" and reply["code"] == "bad_field" and reply["seq"] == 7, reply
                assert "seed" in reply["message"]
            assert client.ping() is not None
            assert client.reset(seed=2**64 - 1)["seed"] == 2**64 - 1
            assert client.act(_obs(0.0, np.random.default_rng(2))).ok
    finally:
        srv.shutdown()


def test_an_unexpected_fault_answers_an_error_and_the_session_goes_on(run, monkeypatch):
    from mavp.serve.session import ServeSession

    srv = _server(run)
    real = ServeSession.handle

    def faulty(self, frame, arrival=None):
        if unpack(frame).get("type") == "ping":
            raise KeyError("a bug")
        return real(self, frame, arrival)

    monkeypatch.setattr(ServeSession, "handle", faulty)
    try:
        with PolicyClient(srv.uri, reply_deadline_s=2.0) as client:
            reply = client.send_raw(pack({"type": "ping", "protocol": PROTOCOL, "seq": 3}))
            assert reply["type"] == "error" and reply["code"] == "internal_error" and reply["seq"] == 3
            assert client.reset()["type"] == "reset_done"
    finally:
        srv.shutdown()
