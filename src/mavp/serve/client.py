"""The robot side of ``mavp serve``: send an ``Observation``, get a ``Command`` that is safe to send.

    from mavp.serve.client import PolicyClient

    with PolicyClient("ws://127.0.0.1:8765", token=None, reply_deadline_s=0.2) as client:
        client.reset(seed=0)                  # at every episode start
        while running:
            reply = client.act(robot.observe())
            robot.apply(reply.command)        # always a valid Command

``act`` raises only when the connection is lost (``ServeError``; stop the robot), or when
no command has been received yet and the observed joint state is not finite (nothing to hold).
If the server answers an error, or no reply
comes within ``reply_deadline_s``, the returned command stops the base (zero velocity) and holds
the arms, torso and grippers at their last commanded targets (or the observed joints before the
first command); ``reply.ok`` is False and ``reply.error`` says why. A late reply is discarded
when it arrives, never executed. The server closes a session that sends nothing for its
``idle_timeout_s`` (a few seconds; ``metadata["idle_timeout_s"]``): between episodes either
``ping()`` or just call ``reset()`` when the next one starts, which reconnects if the server
closed the session meanwhile (``act`` never reconnects). What this library cannot do is stop the robot when the robot
process itself dies or hangs: the base driver must have its own command timeout (most ROS base
drivers stop after ~0.2-0.5 s without ``cmd_vel``), see ``docs/guide/serving.md``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mavp.robot.interface import Command, Observation
from mavp.serve.protocol import (
    PROTOCOL,
    ProtocolError,
    check_protocol,
    command_from_fields,
    observation_message,
    pack,
    unpack,
)
from mavp.serve.redact import redacted_logger
from mavp.serve.session import hold_command


class ServeError(RuntimeError):
    """The server refused the connection or the session (wrong token, busy, wrong protocol)."""


@dataclass
class Reply:
    """``command``: what to send to the robot now; ``ok``: it came from the server for this
    observation; ``fields``: the server's whole reply map (watchdog, pose, timing, ...);
    ``round_trip_ms``: time from sending the observation to having this reply."""

    command: Command
    ok: bool
    error: str | None = None
    fields: dict = field(default_factory=dict)
    round_trip_ms: float | None = None

    @property
    def watchdog(self) -> str | None:
        return self.fields.get("watchdog")


class PolicyClient:
    """``uri``: ``ws://host:port``; ``token``: sent as ``Authorization: Bearer <token>``;
    ``reply_deadline_s``: how long ``act`` waits for a reply before it stops the base itself;
    ``privileged``: send the simulator's ground truth (a server with ``--pose-source ground-truth``)
    — None: do so when the server's metadata asks for it."""

    def __init__(self, uri: str = "ws://127.0.0.1:8765", token: str | None = None, reply_deadline_s: float = 0.2,
                 connect_timeout_s: float = 10.0, privileged: bool | None = None, max_message_mb: float = 32.0):
        if not reply_deadline_s > 0:
            raise ValueError(f"reply_deadline_s must be > 0, got {reply_deadline_s}")
        self.uri, self.reply_deadline_s = uri, float(reply_deadline_s)
        self._headers = {"Authorization": f"Bearer {token}"} if token is not None else None
        self._connect_timeout_s, self._max_size = connect_timeout_s, int(max_message_mb * 2**20)
        self._privileged = privileged
        self.seq = 0
        self.last_command: Command | None = None
        self.notices: list[dict] = []  # ``stop`` notices and discarded late replies, newest last
        self._connect()

    def _connect(self) -> None:
        from websockets.exceptions import InvalidStatus, WebSocketException
        from websockets.sync.client import connect

        uri, timeout = self.uri, self._connect_timeout_s
        try:
            self.ws = connect(uri, additional_headers=self._headers, open_timeout=timeout, compression=None,
                              max_size=self._max_size, proxy=None,
                              logger=redacted_logger("mavp.serve.client.websockets"))
        except InvalidStatus as exc:
            body = exc.response.body.decode(errors="replace").strip() if exc.response.body else ""
            raise ServeError(f"{uri} refused the connection: HTTP {exc.response.status_code} {body}") from None
        except (OSError, TimeoutError, WebSocketException) as exc:  # refused, reset or closed mid-handshake
            raise ServeError(f"cannot connect to {uri}: {type(exc).__name__}: {exc}") from None
        except AssertionError:
            # websockets' sync client can fail its own internal assertion instead of raising
            # ConnectionClosed when the server drops the socket during the handshake (a broken
            # pipe on the handshake's write, e.g. a server over its handshake rate)
            raise ServeError(f"cannot connect to {uri}: the server dropped the connection during the "
                             "handshake") from None
        first = self._recv(timeout)
        if first is None:
            self.ws.close()
            raise ServeError(f"{uri} sent no metadata within {timeout} s")
        if first.get("type") == "error":
            self.ws.close()
            raise ServeError(f"{uri} refused the session: {first.get('message')}")
        if first.get("type") != "metadata" or first.get("protocol") != PROTOCOL:
            self.ws.close()
            raise ServeError(f"{uri} speaks {first.get('protocol')!r}, this client {PROTOCOL!r}")
        self.metadata: dict = first
        privileged = self._privileged
        self.privileged = bool(first["observation"]["privileged"]) if privileged is None else privileged

    # ------------------------------------------------------------------ transport
    def _recv(self, timeout: float | None) -> dict | None:
        from websockets.exceptions import ConnectionClosed

        try:
            return unpack(self.ws.recv(timeout=timeout))
        except TimeoutError:
            return None
        except ConnectionClosed as exc:
            raise ServeError(f"the server closed the connection: {exc}") from None

    def _request(self, msg: dict, deadline: float) -> dict | None:
        """Send ``msg`` and wait until ``deadline`` (monotonic) for the reply with its seq;
        notices and replies to earlier (late) requests are set aside."""
        from websockets.exceptions import ConnectionClosed

        try:
            self.ws.send(pack(msg))
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                reply = self._recv(left)
                if reply is None:
                    return None
                if reply.get("seq") == msg["seq"] and reply.get("type") != "stop":
                    return reply
                self.notices = (self.notices + [reply])[-100:]
        except ConnectionClosed as exc:
            raise ServeError(f"the server closed the connection: {exc}") from None

    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, timeout_s: float = 5.0) -> dict:
        """Start a new episode on the server (timestamps may start again); ``seed`` makes it repeatable."""
        msg = {"type": "reset", "protocol": PROTOCOL, "seq": self._next_seq()}
        if seed is not None:
            msg["seed"] = int(seed)
        try:
            reply = self._request(msg, time.monotonic() + timeout_s)
        except ServeError:  # the server closed the session (idle between episodes): a new one
            self.ws.close()
            self._connect()
            reply = self._request(msg, time.monotonic() + timeout_s)
        if reply is None or reply.get("type") != "reset_done":
            raise ServeError(f"reset failed: {None if reply is None else reply.get('message', reply)}")
        self.last_command = None
        return reply

    def _safe(self, obs: Observation) -> Command:
        if self.last_command is None:
            try:
                return hold_command(obs.state)
            except ValueError as exc:
                raise ServeError(f"no command received yet and {exc}: nothing safe to hold; stop the robot") from None
        last = self.last_command
        return Command(np.zeros(3), last.torso, last.arm, last.gripper)

    def act(self, obs: Observation) -> Reply:
        """One control step. Always returns a command that is safe to send (see the module doc)."""
        t0 = time.monotonic()
        msg = observation_message(obs, self._next_seq(), privileged=self.privileged)
        reply = self._request(msg, t0 + self.reply_deadline_s)
        rtt = 1e3 * (time.monotonic() - t0)
        if reply is None:
            return Reply(self._safe(obs), False, f"no reply within {self.reply_deadline_s} s: base stopped", {}, rtt)
        if reply.get("type") == "error":
            return Reply(self._safe(obs), False, f"{reply.get('code')}: {reply.get('message')}", reply, rtt)
        try:
            check_protocol(reply)
            cmd = command_from_fields(reply)
        except (ProtocolError, KeyError, ValueError) as exc:
            return Reply(self._safe(obs), False, f"malformed reply: {exc}", reply, rtt)
        self.last_command = cmd
        return Reply(cmd, True, None, reply, rtt)

    def ping(self, timeout_s: float = 1.0) -> float | None:
        """Round trip in ms, or None."""
        t0 = time.monotonic()
        reply = self._request({"type": "ping", "protocol": PROTOCOL, "seq": self._next_seq()}, t0 + timeout_s)
        return None if reply is None else 1e3 * (time.monotonic() - t0)

    def send_raw(self, frame: bytes | str, timeout_s: float = 2.0) -> dict | None:
        """Send one frame as it is and return the next reply (for tests and debugging)."""
        self.ws.send(frame)
        return self._recv(timeout_s)

    def close(self) -> None:
        self.ws.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
