"""Admission before the websocket handshake: the established session keeps its deadline.

websockets' sync server starts a thread for every accepted TCP connection and runs the whole
handshake there. Under a flood of reconnecting clients (49 clients at ~420 connections/s on
loopback) that work — HTTP parsing, two more threads per connection, the ``busy`` error frame,
the closing handshake, a log line — competes for the interpreter with the one session being
served, and its round trip grew past the client's reply deadline. The gate runs first in each
connection's thread, before websockets has done anything:

1. ``HandshakeLimiter``: after a burst, connections are let through at most ``rate`` per
   second; one over the rate waits for its slot (so a flooding client is slowed down instead of
   spinning), and one that would wait longer than ``max_wait_s`` is closed at once, unread.
2. While a session is active, a connection is answered in plain HTTP, without websockets:
   ``401`` for a missing or wrong token (when one is set: an unauthorised client does not learn
   that a session is active), else ``503`` "busy" with ``Retry-After`` (``/healthz``: ``200``).
   At most 8 KiB of request head is read, within the open timeout.
3. Otherwise the connection goes on to websockets' handshake (and its token check).

Refusals are counted (``Gate.counts``) and logged at most once per ``LOG_EVERY_S``.
"""

from __future__ import annotations

import hmac
import logging
import math
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from http import HTTPStatus

log = logging.getLogger("mavp.serve")

MAX_HEAD = 8192
LOG_EVERY_S = 10.0
BUSY_BODY = "mavp serve: busy: another robot session is connected; one session at a time\n"
TOKEN_BODY = "mavp serve: missing or wrong token; send the header 'Authorization: Bearer <token>'\n"
RATE_BODY = "mavp serve: too many connections; retry later\n"
WHY = {"busy": "a session is active", "token": "missing or wrong token", "rate": "over the handshake rate",
       "stalled": "no request within the open timeout"}


def token_matches(authorization: str, token: str) -> bool:
    """Constant-time check of an ``Authorization`` header value against ``Bearer <token>``."""
    return hmac.compare_digest(authorization.encode("utf-8", "replace"), f"Bearer {token}".encode())


class HandshakeLimiter:
    """A rate limit with a burst (the generic cell rate algorithm): ``admit()`` -> seconds to wait
    before going on (0.0 within the burst), or None when the wait would exceed ``max_wait_s``
    (refuse now; the refused one uses no slot). ``rate`` None or 0: no limit."""

    def __init__(self, rate: float | None, burst: int, max_wait_s: float, clock: Callable[[], float] = time.monotonic):
        self.interval = 1.0 / rate if rate else 0.0
        self.tolerance = (max(1, burst) - 1) * self.interval
        self.max_wait_s = max_wait_s
        self.clock = clock
        self._tat = -math.inf  # the theoretical arrival time of the next connection
        self._lock = threading.Lock()

    def admit(self) -> float | None:
        if not self.interval:
            return 0.0
        with self._lock:
            now = self.clock()
            tat = max(self._tat, now)
            wait = max(0.0, tat - self.tolerance - now)
            if wait > self.max_wait_s:
                return None
            self._tat = tat + self.interval
            return wait


def read_head(sock: socket.socket, timeout: float) -> tuple[str, dict[str, str]] | None:
    """The request's path and headers (names lower-cased), or None if no complete head of at most
    ``MAX_HEAD`` bytes arrives within ``timeout``."""
    deadline = time.monotonic() + timeout
    buf = b""
    while b"\r\n\r\n" not in buf:
        left = deadline - time.monotonic()
        if left <= 0 or len(buf) > MAX_HEAD:
            return None
        try:
            sock.settimeout(left)
            chunk = sock.recv(4096)
        except OSError:  # a timeout included
            return None
        if not chunk:
            return None
        buf += chunk
    lines = buf.split(b"\r\n\r\n", 1)[0].decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    headers = {}
    for line in lines[1:]:
        name, sep, value = line.partition(":")
        if sep:
            headers[name.strip().lower()] = value.strip()
    return (parts[1] if len(parts) >= 2 else ""), headers


def respond(sock: socket.socket, status: HTTPStatus, body: str, extra: str = "") -> None:
    data = body.encode()
    head = (f"HTTP/1.1 {status.value} {status.phrase}\r\nContent-Type: text/plain; charset=utf-8\r\n"
            f"Content-Length: {len(data)}\r\nConnection: close\r\n{extra}\r\n").encode()
    try:
        sock.settimeout(1.0)
        sock.sendall(head + data)
    except OSError:
        pass


class Gate:
    """``busy()``: a session is active; ``token``: the server's token or None; ``stopping``: set
    when the server shuts down (waiting connections give up)."""

    def __init__(self, busy: Callable[[], bool], token: str | None, limiter: HandshakeLimiter,
                 open_timeout_s: float, stopping: threading.Event):
        self.busy, self.token, self.limiter = busy, token, limiter
        self.open_timeout_s = open_timeout_s
        self.stopping = stopping
        self.counts: Counter[str] = Counter()
        self._unlogged: Counter[str] = Counter()
        self._logged_at = -math.inf
        self._lock = threading.Lock()

    def wrap(self, server) -> None:
        """Put the gate in front of a ``websockets.sync.server.Server``'s connection handler."""
        inner = server.handler

        def handler(sock: socket.socket, addr) -> None:
            try:
                refused = self.refuse(sock)
            except Exception as exc:  # the gate must never leak a socket or kill the thread loudly
                log.warning("connection from %s: %s: %s", addr, type(exc).__name__, exc)
                refused = True
            if not refused:
                inner(sock, addr)  # websockets' handshake, then PolicyServer._handle
                return
            try:
                sock.close()
            finally:  # what websockets' own handler does on exit, so that shutdown() waits for no one
                lock, threads = getattr(server, "lock", None), getattr(server, "handler_threads", None)
                if lock is not None and threads is not None:
                    with lock:
                        threads.discard(threading.current_thread())

        server.handler = handler

    def refuse(self, sock: socket.socket) -> bool:
        """Deal with ``sock`` if it is not to reach websockets (True: answered, to be closed)."""
        wait = self.limiter.admit()
        if wait is None:
            self._drop(sock)
            self.note("rate")
            return True
        if wait > 0 and self.stopping.wait(wait):
            return True
        if not self.busy():
            return False
        head = read_head(sock, self.open_timeout_s)
        if head is None:
            self.note("stalled")
            return True
        path, headers = head
        if path == "/healthz":
            respond(sock, HTTPStatus.OK, "ok\n")
        elif self.token is not None and not token_matches(headers.get("authorization", ""), self.token):
            respond(sock, HTTPStatus.UNAUTHORIZED, TOKEN_BODY)
            self.note("token")
        else:
            respond(sock, HTTPStatus.SERVICE_UNAVAILABLE, BUSY_BODY, "Retry-After: 1\r\n")
            self.note("busy")
        return True

    @staticmethod
    def _drop(sock: socket.socket) -> None:
        """Over the rate: whatever request already arrived is discarded, a 503 goes out if the
        socket takes it at once, and the connection is closed; nothing waits."""
        try:
            sock.setblocking(False)
            try:
                sock.recv(MAX_HEAD)
            except OSError:
                pass
            sock.send(f"HTTP/1.1 503 Service Unavailable\r\nContent-Length: {len(RATE_BODY)}\r\n"
                      f"Retry-After: 1\r\nConnection: close\r\n\r\n{RATE_BODY}".encode())
        except OSError:
            pass

    def note(self, kind: str) -> None:
        """Count a refusal; log the counts at most once per ``LOG_EVERY_S`` (the first at once)."""
        with self._lock:
            self.counts[kind] += 1
            self._unlogged[kind] += 1
            now = time.monotonic()
            if now - self._logged_at < LOG_EVERY_S:
                return
            since = now - self._logged_at
            summary, self._logged_at = dict(self._unlogged), now
            self._unlogged.clear()
        self._log(summary, since)

    def flush(self) -> None:
        with self._lock:
            summary, since = dict(self._unlogged), time.monotonic() - self._logged_at
            self._unlogged.clear()
        if summary:
            self._log(summary, since)

    @staticmethod
    def _log(summary: dict, since: float) -> None:
        what = ", ".join(f"{v} {k} ({WHY[k]})" for k, v in sorted(summary.items()))
        window = "" if math.isinf(since) else f" in {since:.1f} s"
        log.warning("refused %d connection(s)%s: %s", sum(summary.values()), window, what)
