"""The websocket transport of ``mavp serve``: one robot session at a time.

On connect the server sends a ``metadata`` map (the run, the cameras and sizes it expects,
rates and timeouts); then each binary frame from the robot is one message (``observation``,
``reset`` or ``ping``) and gets exactly one reply (``command``, ``reset_done``, ``pong`` or
``error``). A bad message is answered with an ``error`` and the session goes on. If no
observation arrives within the observation timeout, the server sends one ``stop`` notice and
restarts the runner from a stopped base when observations resume (``mavp.serve.session``).

Nothing can hold the only session by doing nothing: a session with no message for
``idle_timeout_s`` is closed (close code 4000) and the next robot may connect; a handshake must
finish within ``open_timeout_s``. Before websockets sees a connection, ``mavp.serve.gate``
rate-limits handshakes and, while a session is active, refuses others in plain HTTP (503), so
that a flood of reconnecting clients does not push the served robot past its reply deadline.

Security: the server binds to loopback unless told otherwise (``allow_remote``, which needs a
token); with a token it refuses a websocket handshake that lacks ``Authorization: Bearer
<token>`` (HTTP 401, compared in constant time). The token is never logged (``mavp.serve.redact``)
nor shown in a config's repr. The transport is plain ``ws://``; across a network use a VPN or an
SSH tunnel, since the token alone does not encrypt anything.
"""

from __future__ import annotations

import ipaddress
import logging
import threading
import time
from dataclasses import dataclass, field
from http import HTTPStatus

from mavp.serve.assemble import ServedPolicy
from mavp.serve.gate import TOKEN_BODY, Gate, HandshakeLimiter, token_matches
from mavp.serve.protocol import PROTOCOL, error_message, pack, peek_seq
from mavp.serve.redact import redacted_logger
from mavp.serve.session import ServeSession

log = logging.getLogger("mavp.serve")
IDLE_CLOSE = 4000  # websocket close code of a session closed for idleness
CLOSE_TIMEOUT_S = 2.0  # how long a closing connection waits for the peer's close frame


@dataclass(frozen=True)
class TransportConfig:
    """``port`` 0 picks a free port (see ``PolicyServer.port``); ``max_message_mb``: the largest
    frame accepted (four 640x480 RGB images are ~3.7 MB); ``idle_timeout_s``: a session with no
    message for this long is closed (a partial frame is no message); ``open_timeout_s``: a
    connection must finish its handshake within this; ``handshake_rate`` (per s; 0 or None: no
    limit) after ``handshake_burst`` connections, a connection waiting longer than
    ``handshake_queue_s`` for its slot being closed at once (``mavp.serve.gate``)."""

    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = field(default=None, repr=False)
    allow_remote: bool = False
    max_message_mb: float = 32.0
    idle_timeout_s: float = 5.0
    open_timeout_s: float = 3.0
    handshake_rate: float | None = 20.0
    handshake_burst: int = 10
    handshake_queue_s: float = 5.0

    def __post_init__(self):
        if not is_loopback(self.host) and not self.allow_remote:
            raise ValueError(f"--host {self.host} is not a loopback address: anyone who reaches it can command the "
                             "robot; pass --allow-remote (and --token) to serve beyond this machine")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {self.port}")
        if self.token is not None and not isinstance(self.token, str):
            raise ValueError(f"a token must be a string, got {type(self.token).__name__} (quote it in a config file)")
        if self.token is not None and len(self.token) < 8:
            raise ValueError("a token must have at least 8 characters")
        if self.token is None and not is_loopback(self.host):
            raise ValueError(f"--host {self.host} serves beyond this machine: set a token (MAVP_SERVE_TOKEN, e.g. from "
                             "`python -c 'from mavp.cli.serve import new_token; print(new_token())'`), or keep "
                             "the default host and reach it through an SSH tunnel")
        for name in ("idle_timeout_s", "open_timeout_s", "max_message_mb"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.handshake_rate is not None and not self.handshake_rate >= 0:
            raise ValueError(f"handshake_rate must be >= 0 (0: no limit), got {self.handshake_rate}")
        if self.handshake_burst < 1 or not self.handshake_queue_s >= 0:
            raise ValueError(f"handshake_burst must be >= 1 and handshake_queue_s >= 0, got {self.handshake_burst}, "
                             f"{self.handshake_queue_s}")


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
        self._stopping = threading.Event()
        t = self.transport
        self._gate = Gate(self._busy.locked, t.token, HandshakeLimiter(t.handshake_rate, t.handshake_burst,
                                                                       t.handshake_queue_s),
                          t.open_timeout_s, self._stopping)
        self.sessions = 0

    @property
    def refused(self):
        """Connections refused so far, by reason (busy, token, rate, stalled)."""
        return self._gate.counts

    # ------------------------------------------------------------------ lifecycle
    def _bind(self):
        from websockets.sync.server import serve

        if self._server is None:
            t = self.transport
            self._server = serve(self._handle, t.host, t.port, process_request=self._authorise,
                                 max_size=int(t.max_message_mb * 2**20), compression=None,
                                 open_timeout=t.open_timeout_s, close_timeout=CLOSE_TIMEOUT_S,
                                 logger=redacted_logger("mavp.serve.websockets"))
            self._gate.wrap(self._server)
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
        self._stopping.set()  # connections waiting for a handshake slot give up
        if self._server is not None:
            self._server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._gate.flush()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.shutdown()

    # ------------------------------------------------------------------ handshake
    def _authorise(self, connection, request):
        if request.path == "/healthz":
            return connection.respond(HTTPStatus.OK, "ok\n")
        token = self.transport.token
        if token is None or token_matches(request.headers.get("Authorization", ""), token):
            return None
        self._gate.note("token")
        return connection.respond(HTTPStatus.UNAUTHORIZED, TOKEN_BODY)

    # ------------------------------------------------------------------ one connection
    def _handle(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed

        if not self._busy.acquire(blocking=False):  # the gate let two through at once: refuse the later one
            self._gate.note("busy")
            try:
                ws.send(pack(error_message("busy", "another robot session is connected; one session at a time")))
                ws.close(code=1013, reason="busy")
            except ConnectionClosed:
                pass
            return
        why = None
        try:
            self.sessions += 1
            number = self.sessions
            log.info("session %d from %s", number, ws.remote_address)
            why = self._serve_session(ws, ServeSession(self.served))
        finally:
            self._busy.release()  # before the closing handshake, which may wait for a stalled peer
        if why is None:
            log.info("session %d closed", number)
            return
        log.warning("session %d closed: %s", number, why)
        ws.close(code=IDLE_CLOSE, reason=why[:120])

    def _serve_session(self, ws, session: ServeSession) -> str | None:
        """Serve until the client goes (-> None) or is idle for ``idle_timeout_s`` (-> why)."""
        from websockets.exceptions import ConnectionClosed

        idle = self.transport.idle_timeout_s
        try:
            ws.send(pack({"type": "metadata", "protocol": PROTOCOL, **self.served.metadata, "idle_timeout_s": idle}))
            last = time.monotonic()
            while True:
                observation_deadline, idle_deadline = session.deadline(), last + idle
                until = idle_deadline if observation_deadline is None else min(observation_deadline, idle_deadline)
                try:
                    frame = ws.recv(timeout=max(0.0, until - time.monotonic()))
                except TimeoutError:
                    now = time.monotonic()
                    if now >= idle_deadline:
                        return f"idle: no message for {now - last:.1f} s (idle timeout {idle:g} s)"
                    if observation_deadline is not None and now >= observation_deadline:
                        notice = session.timeout(now)
                        if notice is not None:
                            log.warning(notice["reason"])
                            ws.send(pack(notice))
                    continue
                last = arrival = time.monotonic()
                ws.send(self._reply(session, frame, arrival))
        except ConnectionClosed:
            return None

    @staticmethod
    def _reply(session: ServeSession, frame, arrival: float) -> bytes:
        """The reply frame; a fault of the server's own is answered as ``internal_error``, and the
        session goes on."""
        try:
            reply = session.handle(frame, arrival)
            if reply["type"] == "error":
                log.warning("bad request (seq %s): %s: %s", reply["seq"], reply["code"], reply["message"])
            return pack(reply)
        except Exception as exc:
            seq = peek_seq(frame)
            log.error("internal error on a request (seq %s): %s: %s", seq, type(exc).__name__, exc)
            log.debug("internal error", exc_info=True)
            return pack(error_message("internal_error", f"the server failed on this request: {type(exc).__name__}: "
                                                        f"{exc}", seq))
