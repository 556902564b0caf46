"""The websocket transport of ``mavp serve``: one robot session at a time.

On connect the server sends a ``metadata`` map (the run, the cameras and sizes it expects,
rates and timeouts); then each binary frame from the robot is one message (``observation``,
``reset`` or ``ping``) and gets exactly one reply (``command``, ``reset_done``, ``pong`` or
``error``). A bad message is answered with an ``error`` and the session goes on. If no
observation arrives within the observation timeout, the server sends one ``stop`` notice and
restarts the runner from a stopped base when observations resume (``mavp.serve.session``).

Security: the server binds to loopback unless told otherwise (``allow_remote``); with a token
it refuses a websocket handshake that lacks ``Authorization: Bearer <token>`` (HTTP 401, compared
in constant time). The transport is plain ``ws://``; across a network use a VPN or an SSH
tunnel, since the token alone does not encrypt anything.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import threading
import time
from dataclasses import dataclass
from http import HTTPStatus

from mavp.serve.assemble import ServedPolicy
from mavp.serve.protocol import PROTOCOL, ProtocolError, check_protocol, error_message, pack, unpack
from mavp.serve.session import ServeSession

log = logging.getLogger("mavp.serve")


@dataclass(frozen=True)
class TransportConfig:
    """``port`` 0 picks a free port (see ``PolicyServer.port``); ``max_message_mb``: the largest
    frame accepted (four 640x480 RGB images are ~3.7 MB)."""

    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = None
    allow_remote: bool = False
    max_message_mb: float = 32.0

    def __post_init__(self):
        if not is_loopback(self.host) and not self.allow_remote:
            raise ValueError(f"--host {self.host} is not a loopback address: anyone who reaches it can command the "
                             "robot; pass --allow-remote (and --token) to serve beyond this machine")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {self.port}")
        if self.token is not None and len(self.token) < 8:
            raise ValueError("a token must have at least 8 characters")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class PolicyServer:
    """Serve ``served`` over websockets. ``serve_forever()`` blocks; ``start()`` serves from a
    background thread (tests, notebooks) and returns self; ``shutdown()`` stops either."""

    def __init__(self, served: ServedPolicy, transport: TransportConfig | None = None):
        self.served = served
        self.transport = transport or TransportConfig()
        self._busy = threading.Lock()
        self._server = None
        self._thread: threading.Thread | None = None
        self.sessions = 0

    # ------------------------------------------------------------------ lifecycle
    def _bind(self):
        from websockets.sync.server import serve

        if self._server is None:
            t = self.transport
            self._server = serve(self._handle, t.host, t.port, process_request=self._authorise,
                                 max_size=int(t.max_message_mb * 2**20), compression=None,
                                 logger=logging.getLogger("mavp.serve.websockets"))
        return self._server

    @property
    def port(self) -> int:
        return self._bind().socket.getsockname()[1]

    @property
    def uri(self) -> str:
        host = self.transport.host
        return f"ws://{'[' + host + ']' if ':' in host else host}:{self.port}"

    def serve_forever(self) -> None:
        self._bind().serve_forever()

    def start(self) -> PolicyServer:
        self._bind()
        self._thread = threading.Thread(target=self._server.serve_forever, name="mavp-serve", daemon=True)
        self._thread.start()
        return self

    def shutdown(self) -> None:
        if self._server is not None:
            self._server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.shutdown()

    # ------------------------------------------------------------------ handshake
    def _authorise(self, connection, request):
        if request.path == "/healthz":
            return connection.respond(HTTPStatus.OK, "ok\n")
        token = self.transport.token
        if token is None:
            return None
        given = request.headers.get("Authorization", "")
        expected = f"Bearer {token}"
        if not hmac.compare_digest(given.encode(), expected.encode()):
            log.warning("refused a connection from %s: %s token", connection.remote_address,
                        "missing" if not given else "wrong")
            return connection.respond(HTTPStatus.UNAUTHORIZED, "mavp serve: missing or wrong token; send the "
                                                               "header 'Authorization: Bearer <token>'\n")
        return None

    # ------------------------------------------------------------------ one connection
    def _handle(self, ws) -> None:
        if not self._busy.acquire(blocking=False):
            ws.send(pack(error_message("busy", "another robot session is connected; one session at a time")))
            ws.close(code=1013, reason="busy")
            return
        try:
            self.sessions += 1
            log.info("session %d from %s", self.sessions, ws.remote_address)
            self._serve_session(ws, ServeSession(self.served))
        finally:
            self._busy.release()
            log.info("session %d closed", self.sessions)

    def _serve_session(self, ws, session: ServeSession) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            ws.send(pack({"type": "metadata", "protocol": PROTOCOL, **self.served.metadata}))
            while True:
                deadline = session.deadline()
                try:
                    frame = ws.recv(timeout=None if deadline is None else max(0.0, deadline - time.monotonic()))
                except TimeoutError:
                    notice = session.timeout(time.monotonic())
                    if notice is not None:
                        log.warning(notice["reason"])
                        ws.send(pack(notice))
                    continue
                arrival = time.monotonic()
                ws.send(pack(self._reply(session, frame, arrival)))
        except ConnectionClosed:
            return

    def _reply(self, session: ServeSession, frame, arrival: float) -> dict:
        seq = None
        try:
            msg = unpack(frame)
            seq = msg.get("seq") if isinstance(msg.get("seq"), int) else None
            kind = check_protocol(msg)
        except ProtocolError as exc:
            log.warning("bad message: %s", exc)
            return error_message(exc.code, str(exc), seq)
        if kind == "observation":
            reply = session.step(msg, arrival)
            if reply["type"] == "error":
                log.warning("bad observation %s: %s", seq, reply["message"])
            return reply
        if kind == "reset":
            s = msg.get("seed")
            if s is not None and (isinstance(s, bool) or not isinstance(s, int)):
                return error_message("bad_field", f"reset seed must be an int or absent, got {s!r}", seq)
            return session.reset(seed=s) | {"seq": seq}
        if kind == "ping":
            return {"type": "pong", "protocol": PROTOCOL, "seq": seq}
        return error_message("unknown_type", f"unknown message type {kind!r} (observation, reset, ping)", seq)
